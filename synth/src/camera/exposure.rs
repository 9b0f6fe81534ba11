//! Stages 1–6 of a frame: the floor under the footprint, light, optics, the exposure
//! integral with rolling shutter and motion blur, Bayer sampling, electrons; noise and ADC
//! through [`super::noise`].

use std::time::Instant;

use super::noise::digitise;
use super::optics;
use super::pipeline::{Homography, Tables, apply, homography};
use super::sampler::{Sampler, Texels, ViewSampler, bayer_row_channels};
use super::{CameraConfig, FrameRequest, RawFrame, StageTimes};
use crate::floor::{RowRays, TexelAffine, TileCache};
use crate::pose::Motion;

/// Defocus radii below this many pixels are not sampled.
const DEFOCUS_MIN_RADIUS_PX: f64 = 0.05;
/// Most defocus samples per photosite.
const MAX_DEFOCUS_SAMPLES: usize = 64;
/// Extra margin around the sampled footprint when prefetching, texels (bilinear taps).
const PREFETCH_MARGIN_TEXELS: f64 = 3.0;
/// Photosite pairs (one even, one odd photosite) of a raw row integrated together: small
/// enough that the stretch's texels stay in L1 over all time samples.
const STRETCH_PAIRS: usize = 16;
/// The golden angle, radians: spreads defocus samples evenly over the blur disk.
const GOLDEN_ANGLE_RAD: f64 = 2.399_963_229_728_653;

/// Specular strength of the floor the glare uses: the configured override, else the floor's
/// own `recipe().gloss`.
fn floor_gloss(config: &CameraConfig, cache: &TileCache) -> f64 {
    config.optics.gloss_override.unwrap_or_else(|| f64::from(cache.floor().recipe().gloss))
}

/// The per-frame sampling plan: one homography per (raw row, sample), and the defocus offsets.
struct Plan {
    samples: usize,
    homographies: Vec<Homography>,
    offsets_m: Vec<[f64; 2]>,
    defocus_radius_m: f64,
    led_height_gain: f64,
}

impl Plan {
    fn new(config: &CameraConfig, tables: &Tables, motion: &dyn Motion, index: u64) -> Self {
        let g = &config.geometry;
        let timing = &config.timing;
        let effects = &config.effects;
        let t_mid = tables.centre_time_s(config, index);
        let centre_pose = motion.pose_at(t_mid);
        let min_px_m = g.m_per_px_x().min(g.m_per_px_y());

        // Temporal samples: follow the blur length of the footprint's corners.
        let n_time = if effects.motion_blur {
            let h0 = homography(config, &motion.pose_at(t_mid - 0.5 * timing.exposure_s));
            let h1 = homography(config, &motion.pose_at(t_mid + 0.5 * timing.exposure_s));
            let (xn, yn) = (tables.cx / tables.fx, tables.cy / tables.fy);
            let yaw = centre_pose.yaw_rad + g.robot_from_camera[2];
            let (sy, cy) = yaw.sin_cos();
            // Displacement of the footprint's corners and centre over the exposure, in pixels
            // along each image axis (the pixels are anisotropic).
            let blur_px = [[-xn, -yn], [xn, -yn], [-xn, yn], [xn, yn], [0.0, 0.0]]
                .iter()
                .map(|&q| {
                    let (a, b) = (apply(&h0, q), apply(&h1, q));
                    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
                    let along_cols = cy * dx + sy * dy;
                    let along_rows = -sy * dx + cy * dy;
                    (along_cols / g.m_per_px_x()).hypot(along_rows / g.m_per_px_y())
                })
                .fold(0.0, f64::max);
            (blur_px.ceil() as usize + 1).min(timing.max_time_samples as usize)
        } else {
            1
        };

        // Defocus: a blur disk on the floor, sampled on a golden-angle spiral.
        let distance_m = g.height_m + centre_pose.dz_m;
        let defocus_radius_m = if effects.defocus {
            0.5 * optics::defocus_diameter_on_floor_m(&config.optics, g.height_m, distance_m)
        } else {
            0.0
        };
        let radius_px = defocus_radius_m / min_px_m;
        let n_defocus = if radius_px >= DEFOCUS_MIN_RADIUS_PX {
            ((2.0 * radius_px).ceil() as usize + 2).pow(2).min(MAX_DEFOCUS_SAMPLES)
        } else {
            1
        };
        let samples = n_time.max(n_defocus);
        let offsets_m = (0..samples)
            .map(|k| {
                if n_defocus == 1 {
                    return [0.0, 0.0];
                }
                let r = defocus_radius_m * ((k as f64 + 0.5) / samples as f64).sqrt();
                let a = k as f64 * GOLDEN_ANGLE_RAD;
                [r * a.cos(), r * a.sin()]
            })
            .collect();

        let mut homographies = Vec::with_capacity(tables.raw_h * samples);
        for r in 0..tables.raw_h {
            let start = tables.row_start_s(config, index, r);
            for s in 0..samples {
                let frac = if effects.motion_blur { (s as f64 + 0.5) / samples as f64 } else { 0.5 };
                homographies.push(homography(config, &motion.pose_at(start + frac * timing.exposure_s)));
            }
        }

        // Irradiance scales with the LED ring's distance to the floor.
        let led_height_gain =
            if effects.led_falloff && centre_pose.dz_m != 0.0 && !tables.led_positions.is_empty() {
                let h_led = g.height_m + config.leds.height_offset_m;
                let e = |h: f64| optics::led_irradiance(&config.leds, &tables.led_positions, h, [0.0, 0.0]);
                e(h_led + centre_pose.dz_m) / e(h_led)
            } else {
                1.0
            };
        Self { samples, homographies, offsets_m, defocus_radius_m, led_height_gain }
    }

    /// World bounding box of everything the plan samples.
    fn footprint(&self, tables: &Tables) -> ([f64; 2], [f64; 2]) {
        let mut lo = [f64::INFINITY; 2];
        let mut hi = [f64::NEG_INFINITY; 2];
        for (r, b) in tables.row_bounds.iter().enumerate() {
            for hm in &self.homographies[r * self.samples..(r + 1) * self.samples] {
                for q in [[b[0], b[2]], [b[1], b[2]], [b[0], b[3]], [b[1], b[3]]] {
                    let p = apply(hm, q);
                    lo = [lo[0].min(p[0]), lo[1].min(p[1])];
                    hi = [hi[0].max(p[0]), hi[1].max(p[1])];
                }
            }
        }
        (lo, hi)
    }
}

/// Stages 1–6: floor, light, optics, exposure, Bayer sampling, electrons, noise and ADC.
pub(crate) fn expose(
    config: &CameraConfig,
    tables: &Tables,
    cache: &mut TileCache,
    motion: &dyn Motion,
    request: &FrameRequest,
    times: &mut StageTimes,
) -> RawFrame {
    let clock = Instant::now();
    let plan = Plan::new(config, tables, motion, request.index);
    let (lo, hi) = plan.footprint(tables);
    let margin = plan.defocus_radius_m + PREFETCH_MARGIN_TEXELS * cache.m_per_px();
    let (lo, hi) = ([lo[0] - margin, lo[1] - margin], [hi[0] + margin, hi[1] + margin]);
    cache.prefetch(lo, hi);
    times.floor_tiles += clock.elapsed();

    let clock = Instant::now();
    let glare_e = floor_gloss(config, cache) * config.optics.glare_gain;
    // The view holds every tile of the footprint whenever they fit in the cache (a property of
    // the frame alone); both paths give the same bits.
    let texels = Texels { m_per_px: cache.m_per_px(), frame: cache.view_frame(lo, hi) };
    let signal = match cache.view(lo, hi) {
        Some(view) => integrate(config, tables, &mut ViewSampler::new(view), &plan, &texels, glare_e),
        None => integrate(config, tables, cache, &plan, &texels, glare_e),
    };
    times.exposure += clock.elapsed();

    let clock = Instant::now();
    let dn = digitise(config, &signal, request.noise_seed);
    times.noise_adc += clock.elapsed();
    RawFrame {
        width_px: tables.raw_w as u32,
        height_px: tables.raw_h as u32,
        margin_x_px: tables.margin_x as u32,
        margin_y_px: tables.margin_y as u32,
        channels: if config.effects.bayer { 1 } else { 3 },
        dn,
    }
}

/// Photo-electrons per photosite (and channel, with Bayer off), before noise.
fn integrate<S: Sampler>(
    config: &CameraConfig,
    tables: &Tables,
    cache: &mut S,
    plan: &Plan,
    texels: &Texels,
    glare_e: f64,
) -> Vec<f32> {
    let (w, h) = (tables.raw_w, tables.raw_h);
    let s = &config.sensor;
    let signal_e = s.centre_white_e_per_ms * config.timing.exposure_s * 1e3;
    let inv_n = 1.0 / plan.samples as f32;
    let led_gain = plan.led_height_gain as f32;
    let resp = s.colour_response.map(|r| (r * signal_e) as f32);
    let bayer = config.effects.bayer;
    let channels = if bayer { 1 } else { 3 };
    let mut out = vec![0.0_f32; w * h * channels];
    let mut acc = vec![0.0_f32; w * channels];
    let half = w / 2;
    let (mut acc_even, mut acc_odd) = (vec![0.0_f32; half], vec![0.0_f32; half]);
    let mut hms: Vec<Homography> = Vec::with_capacity(plan.samples);
    let mut maps: Vec<TexelAffine> = Vec::with_capacity(plan.samples);
    for r in 0..h {
        acc.fill(0.0);
        let rays = &tables.rays[r * w..(r + 1) * w];
        let split = &tables.rays_split[r * 2 * w..(r + 1) * 2 * w];
        let (c_even, c_odd) = bayer_row_channels(r % 2 == 1);
        // Fold the defocus offset into the homography: p = (H₀·q + o·H₂·q) / H₂·q.
        hms.clear();
        hms.extend(
            plan.homographies[r * plan.samples..(r + 1) * plan.samples]
                .iter()
                .zip(&plan.offsets_m)
                .map(|(hm, &off)| fold_offset(hm, off)),
        );
        let affine = hms.iter().all(|hm| hm[2] == [0.0, 0.0, 1.0]);
        // Planar poses (the common case) run in single precision on texel coordinates, a stretch
        // of the row at a time with one pass per sample: a stretch's texels stay in L1 across
        // its samples, and each photosite still sums its samples in sample order. The even and
        // the odd photosites (two Bayer channels) run as separate lanes. Tilted poses go
        // through the exact homography.
        if bayer && affine {
            maps.clear();
            maps.extend(
                hms.iter().map(|hm| TexelAffine::new([hm[0], hm[1]], texels.m_per_px, texels.frame.0)),
            );
            acc_even.fill(0.0);
            acc_odd.fill(0.0);
            let lane = |k: usize| &split[k * half..(k + 1) * half];
            let (xe, ye, xo, yo) = (lane(0), lane(1), lane(2), lane(3));
            // The next row's middle sample, to prefetch its texels one stretch at a time.
            let next = (r + 1 < h).then(|| {
                let k = plan.samples / 2;
                let hm = fold_offset(&plan.homographies[(r + 1) * plan.samples + k], plan.offsets_m[k]);
                let split = &tables.rays_split[(r + 1) * 2 * w..(r + 2) * 2 * w];
                (
                    TexelAffine::new([hm[0], hm[1]], texels.m_per_px, texels.frame.0),
                    split,
                    hm[2] == [0.0, 0.0, 1.0],
                )
            });
            let mut start = 0;
            while start < half {
                let end = (start + STRETCH_PAIRS).min(half);
                let rays = RowRays {
                    even: [&xe[start..end], &ye[start..end]],
                    odd: [&xo[start..end], &yo[start..end]],
                };
                if let Some((map, split, true)) = next {
                    let lane = |k: usize| &split[k * half + start..k * half + end];
                    let rays = RowRays { even: [lane(0), lane(1)], odd: [lane(2), lane(3)] };
                    cache.prefetch_bayer_row_affine(rays, &map, r % 2 == 0);
                }
                for map in &maps {
                    cache.add_bayer_row_affine(
                        rays,
                        &mut acc_even[start..end],
                        &mut acc_odd[start..end],
                        map,
                        texels.frame,
                        r % 2 == 1,
                    );
                }
                start = end;
            }
            for ((a, &e), &o) in acc.chunks_exact_mut(2).zip(&acc_even).zip(&acc_odd) {
                a[0] = e;
                a[1] = o;
            }
        } else if bayer {
            for hm in &hms {
                for (q, a) in rays.chunks_exact(2).zip(acc.chunks_exact_mut(2)) {
                    a[0] += cache.channel(apply(hm, q[0]), c_even);
                    a[1] += cache.channel(apply(hm, q[1]), c_odd);
                }
            }
        } else {
            for hm in &hms {
                for (&q, a) in rays.iter().zip(acc.chunks_exact_mut(3)) {
                    let rgb = cache.rgb(apply(hm, q));
                    a[0] += rgb[0];
                    a[1] += rgb[1];
                    a[2] += rgb[2];
                }
            }
        }
        let row = r * w..(r + 1) * w;
        let gains =
            tables.lens[row.clone()].iter().zip(&tables.led[row.clone()]).zip(&tables.glare[row.clone()]);
        let glare_e = glare_e as f32;
        if bayer {
            let (r_even, r_odd) = (resp[c_even], resp[c_odd]);
            for (i, ((o, &a), ((&lens, &led), &glare))) in
                out[row].iter_mut().zip(&acc).zip(gains).enumerate()
            {
                let resp_c = if i % 2 == 0 { r_even } else { r_odd };
                *o = resp_c * lens * (a * inv_n * (led * led_gain) + glare * glare_e);
            }
        } else {
            let out_row = &mut out[r * w * 3..(r + 1) * w * 3];
            for ((o, a), ((&lens, &led), &glare)) in
                out_row.chunks_exact_mut(3).zip(acc.chunks_exact(3)).zip(gains)
            {
                let (led, glare) = (led * led_gain, glare * glare_e);
                for c in 0..3 {
                    o[c] = resp[c] * lens * (a[c] * inv_n * led + glare);
                }
            }
        }
    }
    out
}

/// A homography with a defocus offset folded in: p = (H₀·q + o·H₂·q) / H₂·q.
fn fold_offset(hm: &Homography, off: [f64; 2]) -> Homography {
    let last = hm[2];
    [[0, 1, 2].map(|k| hm[0][k] + off[0] * last[k]), [0, 1, 2].map(|k| hm[1][k] + off[1] * last[k]), last]
}

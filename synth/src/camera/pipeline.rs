//! The per-frame pipeline and the tables it precomputes once per camera.

use std::time::Instant;

use rand::Rng;
use rand_distr::StandardNormal;

use super::optics;
use super::sampler::{Sampler, Texels, ViewSampler, bayer_row_channels};
use super::{CameraConfig, Frame, FrameRequest, RawFrame, StageTimes};
use crate::floor::{TexelAffine, TileCache};
use crate::pose::{Motion, RobotPose};
use crate::rng::{ChaCha8Rng, stream_rng};

/// Border the demosaic and the bilinear remap need around the output area, photosites.
const RAW_BORDER_PX: usize = 4;
/// Entries of the linear → sRGB gamma table over [0, 1].
const GAMMA_LUT_SIZE: usize = 16384;
/// Below this mean (electrons) shot noise is drawn exactly from the Poisson law (inverse
/// transform); above it, from the normal approximation N(λ, λ), whose error in the variance is
/// nil and in the skewness below 1/√30.
const POISSON_EXACT_MAX_MEAN: f64 = 30.0;
/// Defocus radii below this many pixels are not sampled.
const DEFOCUS_MIN_RADIUS_PX: f64 = 0.05;
/// Most defocus samples per photosite.
const MAX_DEFOCUS_SAMPLES: usize = 64;
/// Extra margin around the sampled footprint when prefetching, texels (bilinear taps).
const PREFETCH_MARGIN_TEXELS: f64 = 3.0;
/// Photosites of a raw row integrated together (even, so that a stretch keeps the Bayer
/// parity; small enough that its texels stay in L1 over all time samples).
const STRETCH_PX: usize = 32;
/// The golden angle, radians: spreads defocus samples evenly over the blur disk.
const GOLDEN_ANGLE_RAD: f64 = 2.399_963_229_728_653;

/// A 3×3 homography from ideal normalised coordinates (x_n, y_n, 1) to world floor metres.
type Homography = [[f64; 3]; 3];

/// One output pixel's bilinear tap into the raw grid.
#[derive(Clone, Copy)]
struct Tap {
    /// Raw index of the top-left sample.
    index: u32,
    /// Horizontal weight of the right samples, in [0, 1].
    wx: f32,
    /// Vertical weight of the lower samples, in [0, 1].
    wy: f32,
}

/// Everything that depends only on the configuration.
pub(crate) struct Tables {
    pub(crate) fx: f64,
    pub(crate) fy: f64,
    pub(crate) cx: f64,
    pub(crate) cy: f64,
    pub(crate) raw_w: usize,
    pub(crate) raw_h: usize,
    pub(crate) margin_x: usize,
    pub(crate) margin_y: usize,
    /// Largest ratio of the raw grid to the output along a side.
    pub(crate) raw_scale: f64,
    /// Ideal normalised coordinates of each raw photosite's ray, row-major.
    rays: Vec<[f64; 2]>,
    /// The same rays in single precision (the affine inner loop's input).
    rays_f32: Vec<[f32; 2]>,
    /// Per raw row: [x_min, x_max, y_min, y_max] of its rays.
    row_bounds: Vec<[f64; 4]>,
    /// Lens relative illumination per photosite (1 with vignetting off).
    pub(crate) lens: Vec<f32>,
    /// `1 / lens` per photosite (the lens-shading correction).
    inv_lens: Vec<f32>,
    /// LED irradiance per photosite, normalised at the centre (1 with the falloff off).
    pub(crate) led: Vec<f32>,
    /// Unit specular lobe per photosite (0 with glare off).
    glare: Vec<f32>,
    /// Per output pixel: bilinear tap into the raw grid.
    remap: Vec<Tap>,
    /// Per output pixel: the raw row its content comes from (for the label time).
    label_row: Vec<u32>,
    /// Linear [0, 1] → 8-bit sRGB.
    gamma: Vec<u8>,
    led_positions: Vec<[f64; 2]>,
}

impl std::fmt::Debug for Tables {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Tables")
            .field("fx", &self.fx)
            .field("fy", &self.fy)
            .field("raw_w", &self.raw_w)
            .field("raw_h", &self.raw_h)
            .finish_non_exhaustive()
    }
}

fn srgb_encode(linear: f64) -> f64 {
    if linear <= 0.003_130_8 { 12.92 * linear } else { 1.055 * linear.powf(1.0 / 2.4) - 0.055 }
}

impl Tables {
    pub(crate) fn new(config: &CameraConfig) -> Self {
        let g = &config.geometry;
        let (w, h) = (g.width_px as usize, g.height_px as usize);
        let fx = g.height_m / g.m_per_px_x();
        let fy = g.height_m / g.m_per_px_y();
        let cx = w as f64 / 2.0;
        let cy = h as f64 / 2.0;
        let distortion = config.effects.distortion;
        let optics_cfg = &config.optics;
        let to_distorted_px = |p: [f64; 2]| -> [f64; 2] {
            if !distortion {
                return p;
            }
            let d = optics::distort(optics_cfg, [(p[0] - cx) / fx, (p[1] - cy) / fy]);
            [d[0] * fx + cx, d[1] * fy + cy]
        };

        // Margins: how far the output's border lands outside the output rectangle once distorted.
        let (mut excess_x, mut excess_y) = (0.0_f64, 0.0_f64);
        let border = (0..=w)
            .flat_map(|u| [[u as f64, 0.0], [u as f64, h as f64]])
            .chain((0..=h).flat_map(|v| [[0.0, v as f64], [w as f64, v as f64]]));
        for p in border {
            let d = to_distorted_px(p);
            excess_x = excess_x.max(-d[0]).max(d[0] - w as f64);
            excess_y = excess_y.max(-d[1]).max(d[1] - h as f64);
        }
        let even = |m: usize| m + (m % 2);
        let margin_x = even(excess_x.ceil() as usize + RAW_BORDER_PX);
        let margin_y = even(excess_y.ceil() as usize + RAW_BORDER_PX);
        let raw_w = w + 2 * margin_x;
        let raw_h = h + 2 * margin_y;
        let raw_scale = (raw_w as f64 / w as f64).max(raw_h as f64 / h as f64);

        // Per-photosite rays: the raw photosite centre is a distorted output position.
        let mut rays = Vec::with_capacity(raw_w * raw_h);
        let mut row_bounds = Vec::with_capacity(raw_h);
        for j in 0..raw_h {
            let mut b = [f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY];
            for i in 0..raw_w {
                let xd = (i as f64 + 0.5 - margin_x as f64 - cx) / fx;
                let yd = (j as f64 + 0.5 - margin_y as f64 - cy) / fy;
                let q = if distortion { optics::undistort(optics_cfg, [xd, yd]) } else { [xd, yd] };
                b = [b[0].min(q[0]), b[1].max(q[0]), b[2].min(q[1]), b[3].max(q[1])];
                rays.push(q);
            }
            row_bounds.push(b);
        }

        // Gain maps.
        let r_corner = (cx / fx).hypot(cy / fy);
        let h_led = g.height_m + config.leds.height_offset_m;
        let led_positions = optics::led_positions(&config.leds);
        let e_centre = optics::led_irradiance(&config.leds, &led_positions, h_led, [0.0, 0.0]);
        let mut lens = Vec::with_capacity(rays.len());
        let mut led = Vec::with_capacity(rays.len());
        let mut glare = Vec::with_capacity(rays.len());
        for q in &rays {
            let floor_p = [g.height_m * q[0], -g.height_m * q[1]];
            lens.push(if config.effects.vignetting {
                optics::vignetting(optics_cfg, *q, r_corner) as f32
            } else {
                1.0
            });
            led.push(if config.effects.led_falloff {
                (optics::led_irradiance(&config.leds, &led_positions, h_led, floor_p) / e_centre) as f32
            } else {
                1.0
            });
            glare.push(if config.effects.glare {
                optics::glare_lobe(&led_positions, g.height_m, h_led, optics_cfg.glare_lobe_sigma_m, floor_p)
                    as f32
            } else {
                0.0
            });
        }

        // Undistortion remap and label rows.
        let mut remap = Vec::with_capacity(w * h);
        let mut label_row = Vec::with_capacity(w * h);
        for v in 0..h {
            for u in 0..w {
                let d = to_distorted_px([u as f64 + 0.5, v as f64 + 0.5]);
                let xr = (d[0] - 0.5 + margin_x as f64).clamp(0.0, (raw_w - 1) as f64);
                let yr = (d[1] - 0.5 + margin_y as f64).clamp(0.0, (raw_h - 1) as f64);
                let x0 = (xr.floor() as usize).min(raw_w - 2);
                let y0 = (yr.floor() as usize).min(raw_h - 2);
                remap.push(Tap {
                    index: (y0 * raw_w + x0) as u32,
                    wx: (xr - x0 as f64) as f32,
                    wy: (yr - y0 as f64) as f32,
                });
                label_row.push(yr.round() as u32);
            }
        }

        let gamma = (0..GAMMA_LUT_SIZE)
            .map(|i| {
                let lin = i as f64 / (GAMMA_LUT_SIZE - 1) as f64;
                (srgb_encode(lin) * 255.0).round().clamp(0.0, 255.0) as u8
            })
            .collect();

        Self {
            fx,
            fy,
            cx,
            cy,
            raw_w,
            raw_h,
            margin_x,
            margin_y,
            raw_scale,
            rays_f32: rays.iter().map(|q| q.map(|v| v as f32)).collect(),
            rays,
            row_bounds,
            inv_lens: lens.iter().map(|&l| 1.0 / l).collect(),
            lens,
            led,
            glare,
            remap,
            label_row,
            gamma,
            led_positions,
        }
    }

    pub(crate) fn distort_px(&self, config: &CameraConfig, p: [f64; 2]) -> [f64; 2] {
        if !config.effects.distortion {
            return p;
        }
        let d = optics::distort(&config.optics, [(p[0] - self.cx) / self.fx, (p[1] - self.cy) / self.fy]);
        [d[0] * self.fx + self.cx, d[1] * self.fy + self.cy]
    }

    pub(crate) fn undistort_px(&self, config: &CameraConfig, p: [f64; 2]) -> [f64; 2] {
        if !config.effects.distortion {
            return p;
        }
        let q = optics::undistort(&config.optics, [(p[0] - self.cx) / self.fx, (p[1] - self.cy) / self.fy]);
        [q[0] * self.fx + self.cx, q[1] * self.fy + self.cy]
    }

    /// Start of exposure of raw row `r` of frame `index`, seconds.
    fn row_start_s(&self, config: &CameraConfig, index: u64, r: usize) -> f64 {
        let t_k = index as f64 / config.timing.fps;
        let line = config.timing.line_time_s;
        if config.effects.rolling_shutter {
            t_k + (r as f64 - self.margin_y as f64) * line
        } else {
            t_k + (self.cy - 0.5) * line
        }
    }

    /// Mid-exposure of the centre row (the row whose centre is the principal point).
    pub(crate) fn centre_time_s(&self, config: &CameraConfig, index: u64) -> f64 {
        index as f64 / config.timing.fps
            + (self.cy - 0.5) * config.timing.line_time_s
            + 0.5 * config.timing.exposure_s
    }
}

/// The exact ray–plane homography of a camera pose: ideal normalised coordinates to world
/// floor metres. The camera's orientation is `Rz(yaw) · Ry(pitch) · Rx(roll) · Rz(mount yaw)`
/// about the lens; its centre sits at the mounting offset at height `height_m + dz_m` (the small
/// horizontal shift a tilt gives the lens is neglected).
fn homography(config: &CameraConfig, pose: &RobotPose) -> Homography {
    let g = &config.geometry;
    let [mx, my, myaw] = g.robot_from_camera;
    let (sy, cy) = pose.yaw_rad.sin_cos();
    let pos = [pose.x_m + cy * mx - sy * my, pose.y_m + sy * mx + cy * my];
    let h_cam = g.height_m + pose.dz_m;
    let rz = |a: f64| {
        let (s, c) = a.sin_cos();
        [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    };
    let (sp, cp) = pose.pitch_rad.sin_cos();
    let (sr, cr) = pose.roll_rad.sin_cos();
    let ry = [[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]];
    let rx = [[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]];
    let r = mat_mul(&mat_mul(&mat_mul(&rz(pose.yaw_rad), &ry), &rx), &rz(myaw));
    // M = R · diag(1, −1, −1): the ray of (x_n, y_n) is (x_n, −y_n, −1) in the camera frame.
    let m = [[r[0][0], -r[0][1], -r[0][2]], [r[1][0], -r[1][1], -r[1][2]], [r[2][0], -r[2][1], -r[2][2]]];
    let mut hm = [[0.0; 3]; 3];
    for k in 0..3 {
        hm[0][k] = h_cam * m[0][k] - pos[0] * m[2][k];
        hm[1][k] = h_cam * m[1][k] - pos[1] * m[2][k];
        hm[2][k] = -m[2][k];
    }
    hm
}

fn mat_mul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut c = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            c[i][j] = a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j];
        }
    }
    c
}

#[inline(always)]
fn apply(hm: &Homography, q: [f64; 2]) -> [f64; 2] {
    let w = hm[2][0] * q[0] + hm[2][1] * q[1] + hm[2][2];
    let inv = 1.0 / w;
    [
        (hm[0][0] * q[0] + hm[0][1] * q[1] + hm[0][2]) * inv,
        (hm[1][0] * q[0] + hm[1][1] * q[1] + hm[1][2]) * inv,
    ]
}

/// The planar camera pose `world_from_camera` [x_m, y_m, yaw_rad] of a robot pose.
pub(crate) fn world_from_camera(config: &CameraConfig, pose: &RobotPose) -> [f64; 3] {
    let [mx, my, myaw] = config.geometry.robot_from_camera;
    let (s, c) = pose.yaw_rad.sin_cos();
    [pose.x_m + c * mx - s * my, pose.y_m + s * mx + c * my, pose.yaw_rad + myaw]
}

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
        let led_height_gain = if effects.led_falloff && centre_pose.dz_m != 0.0 {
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
    let mut hms: Vec<Homography> = Vec::with_capacity(plan.samples);
    let mut maps: Vec<TexelAffine> = Vec::with_capacity(plan.samples);
    for r in 0..h {
        acc.fill(0.0);
        let rays = &tables.rays[r * w..(r + 1) * w];
        let rays_f32 = &tables.rays_f32[r * w..(r + 1) * w];
        let (c_even, c_odd) = bayer_row_channels(r % 2 == 1);
        // Fold the defocus offset into the homography: p = (H₀·q + o·H₂·q) / H₂·q.
        hms.clear();
        hms.extend(
            plan.homographies[r * plan.samples..(r + 1) * plan.samples].iter().zip(&plan.offsets_m).map(
                |(hm, off)| {
                    let last = hm[2];
                    [
                        [0, 1, 2].map(|k| hm[0][k] + off[0] * last[k]),
                        [0, 1, 2].map(|k| hm[1][k] + off[1] * last[k]),
                        last,
                    ]
                },
            ),
        );
        let affine = hms.iter().all(|hm| hm[2] == [0.0, 0.0, 1.0]);
        // Planar poses (the common case) run in single precision on texel coordinates, a stretch
        // of the row at a time with one pass per sample: a stretch's texels stay in L1 across
        // its samples, and each photosite still sums its samples in sample order. Tilted poses
        // go through the exact homography.
        if bayer && affine {
            maps.clear();
            maps.extend(
                hms.iter().map(|hm| TexelAffine::new([hm[0], hm[1]], texels.m_per_px, texels.frame.0)),
            );
            for (q, a) in rays_f32.chunks(STRETCH_PX).zip(acc.chunks_mut(STRETCH_PX)) {
                for map in &maps {
                    cache.add_bayer_row_affine(q, a, map, texels.frame, r % 2 == 1);
                }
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

/// One Poisson draw: exact inverse transform for small means, N(λ, λ) above
/// [`POISSON_EXACT_MAX_MEAN`].
fn poisson(rng: &mut ChaCha8Rng, mean: f64) -> f64 {
    if mean <= 0.0 {
        return 0.0;
    }
    if mean > POISSON_EXACT_MAX_MEAN {
        let z: f64 = rng.sample(StandardNormal);
        return (mean + mean.sqrt() * z).max(0.0);
    }
    let u: f64 = rng.random();
    let mut p = (-mean).exp();
    let mut cdf = p;
    let mut k = 0.0;
    while u > cdf && p > 0.0 {
        k += 1.0;
        p *= mean / k;
        cdf += p;
    }
    k
}

/// `x.round()` (half away from zero), bit for bit, without the libm call the baseline x86-64
/// target makes for it: below 2⁵² the truncation is exact and so is `x - t`.
#[inline(always)]
fn round_half_away(x: f64) -> f64 {
    const EXACT: f64 = 4_503_599_627_370_496.0; // 2⁵²: from here on every f64 is an integer
    if x.is_nan() || x.abs() >= EXACT {
        return x;
    }
    let t = x as i64 as f64;
    let d = x - t;
    // Branch-free: the fractions are close to uniform, so a branch would mispredict half the time.
    // The sign of a zero result follows x, as with `round`.
    (t + f64::from(u8::from(d >= 0.5)) - f64::from(u8::from(d <= -0.5))).copysign(x)
}

/// Electrons to digital numbers: shot noise, full well, read noise, analog gain, ADC.
fn digitise(config: &CameraConfig, signal: &[f32], noise_seed: u64) -> Vec<f32> {
    let s = &config.sensor;
    let e = &config.effects;
    let a = s.analog_gain / s.e_per_dn;
    let mut shot_rng = stream_rng(noise_seed, "camera-shot-noise", &[]);
    let mut read_rng = stream_rng(noise_seed, "camera-read-noise", &[]);
    signal
        .iter()
        .map(|&mean| {
            let mut electrons =
                if e.shot_noise { poisson(&mut shot_rng, f64::from(mean)) } else { f64::from(mean) };
            if e.saturation {
                electrons = electrons.min(s.full_well_e);
            }
            if e.read_noise {
                let z: f64 = read_rng.sample(StandardNormal);
                electrons += s.read_noise_e * z;
            }
            let mut dn = electrons * a + s.black_level_dn;
            if e.quantisation {
                dn = round_half_away(dn);
            }
            if e.saturation {
                dn = dn.clamp(0.0, s.white_level_dn);
            }
            dn as f32
        })
        .collect()
}

/// Stages 7–9 and the labels: ISP, undistortion remap, masks.
pub(crate) fn develop(
    config: &CameraConfig,
    tables: &Tables,
    cache: &mut TileCache,
    motion: &dyn Motion,
    request: &FrameRequest,
    raw: &RawFrame,
    times: &mut StageTimes,
) -> Frame {
    let clock = Instant::now();
    let rgb_raw = isp(config, tables, raw);
    times.isp += clock.elapsed();

    let clock = Instant::now();
    let rgb = remap(tables, &rgb_raw);
    times.undistort += clock.elapsed();

    let clock = Instant::now();
    let (class_mask, id_mask) = if request.labels {
        let (c, i) = labels(config, tables, cache, motion, request.index);
        (Some(c), Some(i))
    } else {
        (None, None)
    };
    times.labels += clock.elapsed();

    let t_s = tables.centre_time_s(config, request.index);
    Frame {
        index: request.index,
        t_s,
        width_px: config.geometry.width_px,
        height_px: config.geometry.height_px,
        rgb,
        class_mask,
        id_mask,
        world_from_camera: world_from_camera(config, &motion.pose_at(t_s)),
    }
}

/// Black level, lens shading, white balance, demosaic, gamma: 8-bit sRGB on the raw grid.
fn isp(config: &CameraConfig, tables: &Tables, raw: &RawFrame) -> Vec<u8> {
    let (w, h) = (tables.raw_w, tables.raw_h);
    let s = &config.sensor;
    let a = s.analog_gain / s.e_per_dn;
    let signal_e = s.centre_white_e_per_ms * config.timing.exposure_s * 1e3;
    let norm = config.isp.digital_gain / (a * signal_e);
    let k = config.isp.white_balance.map(|wb| (wb * norm) as f32);
    let black = s.black_level_dn as f32;
    let lsc = config.isp.lens_shading_correction;
    let lut_scale = (GAMMA_LUT_SIZE - 1) as f32;
    let encode = |lin: f32| -> u8 {
        let idx = (lin.clamp(0.0, 1.0) * lut_scale + 0.5) as usize;
        tables.gamma[idx.min(GAMMA_LUT_SIZE - 1)]
    };
    let mut out = vec![0_u8; w * h * 3];
    if raw.channels == 3 {
        for (i, (px, o)) in raw.dn.chunks_exact(3).zip(out.chunks_exact_mut(3)).enumerate() {
            let shade = if lsc { tables.inv_lens[i] } else { 1.0 };
            for c in 0..3 {
                o[c] = encode((px[c] - black) * k[c] * shade);
            }
        }
        return out;
    }
    // Linear, white-balanced mosaic (row by row: the Bayer channel alternates along a row).
    let mut lin = vec![0.0_f32; w * h];
    for (y, (row, (dn, inv_lens))) in
        lin.chunks_exact_mut(w).zip(raw.dn.chunks_exact(w).zip(tables.inv_lens.chunks_exact(w))).enumerate()
    {
        let (k0, k1) = (k[bayer_channel(0, y)], k[bayer_channel(1, y)]);
        for (x, (o, (&dn, &inv))) in row.iter_mut().zip(dn.iter().zip(inv_lens)).enumerate() {
            let kc = if x % 2 == 0 { k0 } else { k1 };
            let shade = if lsc { inv } else { 1.0 };
            *o = (dn - black) * kc * shade;
        }
    }
    // Bilinear demosaic: each missing colour is the mean of the same-colour photosites in the
    // 3×3 neighbourhood (clamped at the border). The interior uses the closed forms of that mean.
    for (y, o_row) in out.chunks_exact_mut(w * 3).enumerate() {
        if y == 0 || y + 1 == h {
            for (x, o) in o_row.chunks_exact_mut(3).enumerate() {
                let rgb = demosaic_border(&lin, w, h, x, y);
                o.copy_from_slice(&rgb.map(encode));
            }
            continue;
        }
        let (first, last) = (demosaic_border(&lin, w, h, 0, y), demosaic_border(&lin, w, h, w - 1, y));
        o_row[..3].copy_from_slice(&first.map(encode));
        o_row[(w - 1) * 3..].copy_from_slice(&last.map(encode));
        let (up, mid, down) =
            (&lin[(y - 1) * w..y * w], &lin[y * w..(y + 1) * w], &lin[(y + 1) * w..(y + 2) * w]);
        let even_row = y % 2 == 0;
        for (x, o) in o_row.chunks_exact_mut(3).enumerate().take(w - 1).skip(1) {
            let c = mid[x];
            let (n, s, e, wst) = (up[x], down[x], mid[x + 1], mid[x - 1]);
            let rgb = match (even_row, x % 2 == 0) {
                (true, true) => {
                    [c, 0.25 * (n + s + e + wst), 0.25 * (up[x - 1] + up[x + 1] + down[x - 1] + down[x + 1])]
                }
                (true, false) => [0.5 * (e + wst), c, 0.5 * (n + s)],
                (false, true) => [0.5 * (n + s), c, 0.5 * (e + wst)],
                (false, false) => {
                    [0.25 * (up[x - 1] + up[x + 1] + down[x - 1] + down[x + 1]), 0.25 * (n + s + e + wst), c]
                }
            };
            o[0] = encode(rgb[0]);
            o[1] = encode(rgb[1]);
            o[2] = encode(rgb[2]);
        }
    }
    out
}

/// The bilinear demosaic at a border photosite: the mean of the same-colour photosites of the
/// 3×3 neighbourhood that exist.
fn demosaic_border(lin: &[f32], w: usize, h: usize, x: usize, y: usize) -> [f32; 3] {
    let own = bayer_channel(x, y);
    let mut sum = [0.0_f32; 3];
    let mut count = [0_u32; 3];
    for dy in -1_i64..=1 {
        for dx in -1_i64..=1 {
            let (xx, yy) = (x as i64 + dx, y as i64 + dy);
            if xx < 0 || yy < 0 || xx >= w as i64 || yy >= h as i64 {
                continue;
            }
            let c = bayer_channel(xx as usize, yy as usize);
            if c == own && (dx != 0 || dy != 0) {
                continue;
            }
            sum[c] += lin[yy as usize * w + xx as usize];
            count[c] += 1;
        }
    }
    [0, 1, 2].map(|c| if count[c] > 0 { sum[c] / count[c] as f32 } else { 0.0 })
}

/// RGGB: photosite (0, 0) is red, (1, 1) blue.
#[inline(always)]
fn bayer_channel(x: usize, y: usize) -> usize {
    match (y % 2, x % 2) {
        (0, 0) => 0,
        (1, 1) => 2,
        _ => 1,
    }
}

/// Bilinear undistortion remap from the raw grid to the output.
fn remap(tables: &Tables, rgb_raw: &[u8]) -> Vec<u8> {
    let w = tables.raw_w;
    let mut out = vec![0_u8; tables.remap.len() * 3];
    for (tap, o) in tables.remap.iter().zip(out.chunks_exact_mut(3)) {
        let i = tap.index as usize * 3;
        let (wx, wy) = (tap.wx, tap.wy);
        let (w00, w10, w01, w11) = ((1.0 - wx) * (1.0 - wy), wx * (1.0 - wy), (1.0 - wx) * wy, wx * wy);
        let (top, bottom) = (&rgb_raw[i..i + 6], &rgb_raw[i + w * 3..i + w * 3 + 6]);
        for c in 0..3 {
            let v = w00 * f32::from(top[c])
                + w10 * f32::from(top[c + 3])
                + w01 * f32::from(bottom[c])
                + w11 * f32::from(bottom[c + 3]);
            o[c] = (v + 0.5).min(255.0) as u8;
        }
    }
    out
}

/// Class and granule-id masks aligned with the output: each output pixel centre through the
/// ideal geometry at the mid-exposure pose of the raw row its content comes from.
fn labels(
    config: &CameraConfig,
    tables: &Tables,
    cache: &mut TileCache,
    motion: &dyn Motion,
    index: u64,
) -> (Vec<u8>, Vec<u64>) {
    let (w, h) = (config.geometry.width_px as usize, config.geometry.height_px as usize);
    let mids: Vec<Homography> = (0..tables.raw_h)
        .map(|r| {
            let t = tables.row_start_s(config, index, r) + 0.5 * config.timing.exposure_s;
            homography(config, &motion.pose_at(t))
        })
        .collect();
    let mut class = Vec::with_capacity(w * h);
    let mut ids = Vec::with_capacity(w * h);
    for v in 0..h {
        let yn = (v as f64 + 0.5 - tables.cy) / tables.fy;
        for u in 0..w {
            let xn = (u as f64 + 0.5 - tables.cx) / tables.fx;
            let row = tables.label_row[v * w + u] as usize;
            let p = apply(&mids[row], [xn, yn]);
            let (c, id) = cache.sample_label(p);
            class.push(c as u8);
            ids.push(id);
        }
    }
    (class, ids)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn homography_maps_pixels_into_the_camera_floor_frame() {
        let config = CameraConfig::default();
        let pose = RobotPose::planar(1.0, 2.0, 0.5);
        let hm = homography(&config, &pose);
        let h = config.geometry.height_m;
        let q = [0.2, 0.1];
        // Camera floor frame: x = h·x_n, y = −h·y_n, then rotate by yaw and translate.
        let (s, c) = 0.5_f64.sin_cos();
        let (x, y) = (h * q[0], -h * q[1]);
        let p = apply(&hm, q);
        assert!((p[0] - (1.0 + c * x - s * y)).abs() < 1e-12);
        assert!((p[1] - (2.0 + s * x + c * y)).abs() < 1e-12);
        // A height change scales the footprint about the centre.
        let far = homography(&config, &RobotPose { dz_m: 0.004, ..pose });
        let pf = apply(&far, q);
        let ratio = (pf[0] - 1.0).hypot(pf[1] - 2.0) / (p[0] - 1.0).hypot(p[1] - 2.0);
        assert!((ratio - 0.048 / 0.044).abs() < 1e-9);
        // Pitch tilts the view: the centre ray hits the floor off the nadir by h·tan(pitch).
        let tilted = homography(&config, &RobotPose { pitch_rad: 0.05, ..RobotPose::planar(0.0, 0.0, 0.0) });
        let pc = apply(&tilted, [0.0, 0.0]);
        assert!((pc[0].hypot(pc[1]) - h * 0.05_f64.tan()).abs() < 1e-9, "{pc:?}");
    }

    #[test]
    fn round_half_away_is_f64_round() {
        let mut rng = stream_rng(9, "test", &[]);
        let special =
            [0.5, -0.5, 1.5, -1.5, 2.5, 0.49999999999999994, -0.49999999999999994, 0.0, -0.0, 1e300];
        let random = (0..100_000).map(|_| (rng.random::<f64>() - 0.3) * 2500.0);
        for x in special.into_iter().chain(random).chain([f64::NAN, f64::INFINITY, 4503599627370497.0]) {
            let (got, want) = (round_half_away(x), x.round());
            assert!(
                got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()),
                "{x}: {got} vs {want}"
            );
        }
    }

    #[test]
    fn bayer_pattern_is_rggb() {
        assert_eq!(
            [bayer_channel(0, 0), bayer_channel(1, 0), bayer_channel(0, 1), bayer_channel(1, 1)],
            [0, 1, 1, 2]
        );
    }

    #[test]
    fn poisson_small_means_have_poisson_moments() {
        let mut rng = stream_rng(3, "test", &[]);
        for &mean in &[0.5, 4.0, 25.0, 200.0] {
            let n = 40_000;
            let xs: Vec<f64> = (0..n).map(|_| poisson(&mut rng, mean)).collect();
            let m = xs.iter().sum::<f64>() / n as f64;
            let v = xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1) as f64;
            assert!((m - mean).abs() < 0.05 * mean + 0.02, "mean {m} vs {mean}");
            assert!((v / mean - 1.0).abs() < 0.06, "var {v} vs {mean}");
        }
    }
}

//! Physics and contract tests of the camera model: each one measures an effect in rendered
//! images and compares it with the configured physics.

use std::sync::Arc;

use super::*;
use crate::floor::{Floor, FloorRecipe, TileCache};
use crate::pose::{ConstantVelocity, RobotPose};

const SPEED_M_S: f64 = 0.3;

fn floor(recipe: FloorRecipe) -> Arc<Floor> {
    Arc::new(Floor::new(11, recipe).expect("valid recipe"))
}

fn flat_recipe() -> FloorRecipe {
    FloorRecipe { coloured_fraction: 0.0, matrix_texture_contrast: 0.0, ..FloorRecipe::default() }
}

fn start() -> RobotPose {
    RobotPose::planar(1.25, -0.75, 0.0)
}

fn moving(speed_m_s: f64, yaw_rate: f64) -> ConstantVelocity {
    ConstantVelocity {
        start: start(),
        velocity_m_s: [speed_m_s, 0.0],
        yaw_rate_rad_s: yaw_rate,
        duration_s: 10.0,
    }
}

fn still(pose: RobotPose) -> ConstantVelocity {
    ConstantVelocity { start: pose, velocity_m_s: [0.0, 0.0], yaw_rate_rad_s: 0.0, duration_s: 10.0 }
}

fn request(index: u64) -> FrameRequest {
    FrameRequest { index, noise_seed: 1000 + index, labels: false }
}

fn srgb_to_linear(v: u8) -> f64 {
    let s = f64::from(v) / 255.0;
    if s <= 0.04045 { s / 12.92 } else { ((s + 0.055) / 1.055).powf(2.4) }
}

/// Linear green channel of an output frame, row-major.
fn green(frame: &Frame) -> Vec<f64> {
    frame.rgb.chunks_exact(3).map(|p| srgb_to_linear(p[1])).collect()
}

/// Linear interpolation of a row at a fractional position (clamped).
fn lerp_row(row: &[f64], x: f64) -> f64 {
    let x = x.clamp(0.0, (row.len() - 1) as f64);
    let i = (x.floor() as usize).min(row.len() - 2);
    let f = x - i as f64;
    row[i] * (1.0 - f) + row[i + 1] * f
}

/// The horizontal shift (pixels) that best maps `a` onto `b`: `b(x) ≈ a(x − shift)`, by least
/// squares over integer shifts in `±max_shift`, refined on a 0.02 px grid (linear interpolation).
fn horizontal_shift(a: &[Vec<f64>], b: &[Vec<f64>], max_shift: i64) -> f64 {
    let sse = |s: f64| -> f64 {
        let mut sum = 0.0;
        for (ra, rb) in a.iter().zip(b) {
            let n = ra.len() as i64;
            for x in (max_shift + 1)..(n - max_shift - 1) {
                sum += (lerp_row(ra, x as f64 - s) - rb[x as usize]).powi(2);
            }
        }
        sum
    };
    let argmin = |candidates: &mut dyn Iterator<Item = f64>| -> f64 {
        candidates
            .fold((0.0, f64::INFINITY), |acc, s| {
                let e = sse(s);
                if e < acc.1 { (s, e) } else { acc }
            })
            .0
    };
    let coarse = argmin(&mut (-max_shift..=max_shift).map(|s| s as f64));
    argmin(&mut (-50..=50).map(|k| coarse + k as f64 * 0.02))
}

fn rows(img: &[f64], w: usize, r0: usize, r1: usize) -> Vec<Vec<f64>> {
    (r0..r1).map(|r| img[r * w..(r + 1) * w].to_vec()).collect()
}

#[test]
fn motion_blur_length_matches_speed_times_exposure() {
    let mut config = CameraConfig::default().clean();
    config.effects.motion_blur = true;
    config.timing.exposure_s = 2.0e-3;
    let camera = Camera::new(config.clone()).expect("valid");
    let fl = floor(FloorRecipe::default());
    let motion = moving(SPEED_M_S, 0.0);
    let req = request(3);
    let t_s = camera.frame_time_s(3);
    let blurred = camera.render(&mut camera.tile_cache(fl.clone()), &motion, &req);
    let sharp = camera.render(&mut camera.tile_cache(fl), &still(motion.pose_at(t_s)), &req);
    let w = blurred.width_px as usize;
    let (a, b) = (green(&sharp), green(&blurred));
    let expected_px = SPEED_M_S * config.timing.exposure_s / config.geometry.m_per_px_x();
    // Best box length: blur the sharp rows with a box of length L and compare.
    let sse = |len: f64| -> f64 {
        const SUB: usize = 64;
        let mut sum = 0.0;
        for r in (40..440).step_by(4) {
            let (ra, rb) = (&a[r * w..(r + 1) * w], &b[r * w..(r + 1) * w]);
            for (x, &target) in rb.iter().enumerate().take(w - 20).skip(20) {
                let mean = (0..SUB)
                    .map(|k| lerp_row(ra, x as f64 + ((k as f64 + 0.5) / SUB as f64 - 0.5) * len))
                    .sum::<f64>()
                    / SUB as f64;
                sum += (mean - target).powi(2);
            }
        }
        sum
    };
    let candidates: Vec<f64> = (0..=64).map(|k| k as f64 * 0.25).collect();
    let best = candidates.iter().copied().fold((0.0, f64::INFINITY), |acc, l| {
        let e = sse(l);
        if e < acc.1 { (l, e) } else { acc }
    });
    assert!(expected_px > 7.0, "the test needs a long blur, got {expected_px}");
    assert!(
        (best.0 - expected_px).abs() < 0.08 * expected_px + 0.3,
        "blur {} px, expected {expected_px}",
        best.0
    );
    // And no blur at all when static-vs-static.
    assert!(sse(0.0) > 4.0 * best.1, "the blur must be visible: {} vs {}", sse(0.0), best.1);
}

#[test]
fn rolling_shutter_shear_matches_speed_times_readout() {
    let mut config = CameraConfig::default().clean();
    config.effects.rolling_shutter = true;
    let camera = Camera::new(config.clone()).expect("valid");
    let fl = floor(FloorRecipe::default());
    let motion = moving(SPEED_M_S, 0.0);
    let req = request(2);
    let t_s = camera.frame_time_s(2);
    let sheared = camera.render(&mut camera.tile_cache(fl.clone()), &motion, &req);
    let sharp = camera.render(&mut camera.tile_cache(fl), &still(motion.pose_at(t_s)), &req);
    let w = sheared.width_px as usize;
    let (a, b) = (green(&sharp), green(&sheared));
    // Shift of thin row bands against the static frame, then a line through them: its slope is
    // the shear per row, its value at the centre row should vanish (the timestamp's row).
    const BAND_ROWS: usize = 6;
    let bands: Vec<(f64, f64)> = (20..460)
        .step_by(40)
        .map(|r0| {
            let shift =
                horizontal_shift(&rows(&a, w, r0, r0 + BAND_ROWS), &rows(&b, w, r0, r0 + BAND_ROWS), 12);
            (r0 as f64 + 0.5 * BAND_ROWS as f64, shift)
        })
        .collect();
    let (slope, at_centre) = fit_line(&bands, 240.0);
    // A later row sees the camera further along +x: the floor appears shifted towards −u.
    let expected_slope = -SPEED_M_S * config.timing.line_time_s / config.geometry.m_per_px_x();
    let expected_total = expected_slope * 480.0;
    let measured_total = slope * 480.0;
    assert!(expected_total < -15.0);
    assert!(
        (measured_total - expected_total).abs() < 0.04 * expected_total.abs(),
        "shear over the frame {measured_total} px, expected {expected_total} px ({bands:?})"
    );
    assert!(at_centre.abs() < 0.25, "the centre row should not move: {at_centre} px ({bands:?})");
}

/// Least-squares line through `(x, y)` points: (slope, value at `x0`).
fn fit_line(points: &[(f64, f64)], x0: f64) -> (f64, f64) {
    let n = points.len() as f64;
    let (sx, sy) = points.iter().fold((0.0, 0.0), |acc, p| (acc.0 + p.0, acc.1 + p.1));
    let (mx, my) = (sx / n, sy / n);
    let sxx: f64 = points.iter().map(|p| (p.0 - mx).powi(2)).sum();
    let sxy: f64 = points.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let slope = sxy / sxx;
    (slope, my + slope * (x0 - mx))
}

#[test]
fn flat_field_noise_follows_the_poisson_gaussian_model() {
    let fl = floor(flat_recipe());
    let motion = still(start());
    let mut points: Vec<(f64, f64)> = Vec::new();
    let mut model = None;
    for &scale in &[1500.0, 6000.0, 20_000.0, 50_000.0] {
        let mut config = CameraConfig::default();
        config.sensor.centre_white_e_per_ms = scale;
        let camera = Camera::new(config.clone()).expect("valid");
        let mut noiseless_cfg = config.clone();
        noiseless_cfg.effects.shot_noise = false;
        noiseless_cfg.effects.read_noise = false;
        noiseless_cfg.effects.quantisation = false;
        let noiseless = Camera::new(noiseless_cfg).expect("valid");
        let mut cache = camera.tile_cache(fl.clone());
        let mean = noiseless.render_raw(&mut cache, &motion, &request(0)).dn;
        let f1 = camera.render_raw(&mut cache, &motion, &request(0)).dn;
        let f2 = camera.render_raw(&mut cache, &motion, &request(1)).dn;
        model = Some(camera.noise_model());
        let black = config.sensor.black_level_dn;
        // Bin photosites by their exact mean; the variance of a difference is twice the noise's.
        let mut bins: std::collections::BTreeMap<i64, (f64, f64, usize)> = Default::default();
        for ((&m, &x1), &x2) in mean.iter().zip(&f1).zip(&f2) {
            let level = f64::from(m) - black;
            if !(5.0..900.0).contains(&level) {
                continue;
            }
            let e = bins.entry((level / 4.0) as i64).or_default();
            e.0 += level;
            e.1 += 0.5 * (f64::from(x1) - f64::from(x2)).powi(2);
            e.2 += 1;
        }
        for (_, (sum_m, sum_v, n)) in bins {
            if n >= 2000 {
                points.push((sum_m / n as f64, sum_v / n as f64));
            }
        }
    }
    let model = model.expect("rendered");
    assert!(points.len() >= 8, "too few levels: {points:?}");
    let span =
        points.iter().map(|p| p.0).fold(0.0, f64::max) - points.iter().map(|p| p.0).fold(f64::MAX, f64::min);
    assert!(span > 300.0, "levels span only {span} DN");
    // Least-squares line var = a·mean + b.
    let (a, b) = fit_line(&points, 0.0);
    assert!((a / model.a_dn_per_e - 1.0).abs() < 0.04, "slope {a} vs {}", model.a_dn_per_e);
    assert!((b - model.b_dn2).abs() < 0.6, "intercept {b} vs {}", model.b_dn2);

    // The intercept alone, at (almost) zero signal: read noise plus quantisation.
    let mut config = CameraConfig::default();
    config.sensor.centre_white_e_per_ms = 1e-3;
    let camera = Camera::new(config.clone()).expect("valid");
    let mut cache = camera.tile_cache(fl);
    let f1 = camera.render_raw(&mut cache, &motion, &request(0)).dn;
    let f2 = camera.render_raw(&mut cache, &motion, &request(1)).dn;
    let var = f1.iter().zip(&f2).map(|(&x, &y)| 0.5 * (f64::from(x) - f64::from(y)).powi(2)).sum::<f64>()
        / f1.len() as f64;
    assert!((var / camera.noise_model().b_dn2 - 1.0).abs() < 0.05, "dark variance {var} vs {}", model.b_dn2);
}

#[test]
fn led_and_vignetting_profile_matches_the_model() {
    let mut config = CameraConfig::default();
    config.effects = Effects {
        distortion: false,
        shot_noise: false,
        read_noise: false,
        quantisation: false,
        ..config.effects
    };
    let camera = Camera::new(config.clone()).expect("valid");
    let fl = floor(flat_recipe());
    let raw = camera.render_raw(&mut camera.tile_cache(fl), &still(start()), &request(0));
    let (w, h) = (raw.width_px as usize, raw.height_px as usize);
    let (mx, my) = (raw.margin_x_px as f64, raw.margin_y_px as f64);
    let g = &config.geometry;
    let cal = camera.calibration();
    let black = config.sensor.black_level_dn;
    // Independent formula: cos⁴ · (1 − k (r/r_c)²) · Σ cosᵐθ cosφ / d² (normalised at the centre).
    let h_led = g.height_m + config.leds.height_offset_m;
    let leds: Vec<[f64; 2]> = (0..config.leds.count)
        .map(|i| {
            let a = std::f64::consts::TAU * f64::from(i) / f64::from(config.leds.count);
            [config.leds.radius_m * a.cos(), config.leds.radius_m * a.sin()]
        })
        .collect();
    let irradiance = |p: [f64; 2]| -> f64 {
        leds.iter()
            .map(|l| {
                let d = ((p[0] - l[0]).powi(2) + (p[1] - l[1]).powi(2) + h_led * h_led).sqrt();
                (h_led / d).powf(config.leds.beam_exponent) * (h_led / d) / (d * d)
            })
            .sum()
    };
    let r_c = ((cal.cx_px + 0.5) / cal.fx_px).hypot((cal.cy_px + 0.5) / cal.fy_px);
    let model = |x: usize, y: usize| -> f64 {
        let xn = (x as f64 + 0.5 - mx - (cal.cx_px + 0.5)) / cal.fx_px;
        let yn = (y as f64 + 0.5 - my - (cal.cy_px + 0.5)) / cal.fy_px;
        let r2 = xn * xn + yn * yn;
        let cos4 = 1.0 / (1.0 + r2).powi(2);
        let vign = cos4 * (1.0 - config.optics.extra_vignetting * r2 / (r_c * r_c));
        vign * irradiance([g.height_m * xn, -g.height_m * yn]) / irradiance([0.0, 0.0])
    };
    // Green photosites only (both green phases), relative to the model's scale at the centre.
    let green_at = |x: usize, y: usize| f64::from(raw.dn[y * w + x]) - black;
    let (xc, yc) = (w / 2 + 1, h / 2); // (odd, even): green
    let scale = green_at(xc, yc) / model(xc, yc);
    let mut worst: f64 = 0.0;
    let mut corner_ratio: f64 = 1.0;
    for y in (0..h).step_by(7) {
        for x in (0..w).step_by(5) {
            if (x + y) % 2 == 0 {
                continue;
            }
            let m = model(x, y) * scale;
            worst = worst.max((green_at(x, y) / m - 1.0).abs());
            corner_ratio = corner_ratio.min(model(x, y) / model(xc, yc));
        }
    }
    assert!(worst < 2e-3, "profile deviates by {worst}");
    assert!(corner_ratio < 0.6, "the profile must fall off towards the corners: {corner_ratio}");
}

#[test]
fn failed_leds_darken_the_side_they_lit() {
    let mut config = CameraConfig::default();
    config.effects = Effects { shot_noise: false, read_noise: false, quantisation: false, ..config.effects };
    let fl = floor(flat_recipe());
    let render = |failed: u32| {
        let mut c = config.clone();
        c.leds.failed = failed;
        let camera = Camera::new(c).expect("valid");
        let raw = camera.render_raw(&mut camera.tile_cache(fl.clone()), &still(start()), &request(0));
        let w = raw.width_px as usize;
        let black = config.sensor.black_level_dn;
        // Mean over a 20 × 20 block of green photosites around (x, y).
        let at = move |x: usize, y: usize| {
            let mut sum = 0.0;
            let mut n = 0.0;
            for yy in y - 10..y + 10 {
                for xx in x - 10..x + 10 {
                    if (xx + yy) % 2 == 1 {
                        sum += f64::from(raw.dn[yy * w + xx]) - black;
                        n += 1.0;
                    }
                }
            }
            sum / n
        };
        (at, raw.width_px as usize, raw.height_px as usize)
    };
    let (full, w, h) = render(0);
    let (half, _, _) = render(6);
    // LEDs 0..6 sit at 0°–150° from the image x axis, y against rows: the top right.
    let (top_right, bottom_left) = ((w * 3 / 4, h / 4), (w / 4, h * 3 / 4));
    let ratio = |p: (usize, usize)| half(p.0, p.1) / full(p.0, p.1);
    let centre = ratio((w / 2, h / 2));
    assert!((0.4..0.6).contains(&centre), "half the ring gives about half the light: {centre}");
    assert!(ratio(top_right) < ratio(bottom_left) - 0.1, "{} {}", ratio(top_right), ratio(bottom_left));
    let (dark, _, _) = render(12);
    assert!(dark(w / 2, h / 2) < 0.05 * full(w / 2, h / 2), "all failed: dark");
    let mut bad = config.clone();
    bad.leds.failed = 13;
    assert!(Camera::new(bad).unwrap_err().to_string().contains("camera.leds.failed"));
}

#[test]
fn frames_are_deterministic_and_order_independent() {
    let camera = Camera::new(CameraConfig::default()).expect("valid");
    let fl = floor(FloorRecipe::default());
    let motion = moving(SPEED_M_S, 0.4);
    let req = FrameRequest { index: 5, noise_seed: 77, labels: true };
    let alone = camera.render(&mut camera.tile_cache(fl.clone()), &motion, &req);
    let again = camera.render(&mut camera.tile_cache(fl.clone()), &motion, &req);
    assert_eq!(alone, again);
    let mut cache = camera.tile_cache(fl);
    for k in 0..5 {
        let _ = camera.render(&mut cache, &motion, &FrameRequest { index: k, noise_seed: k, labels: true });
    }
    let after = camera.render(&mut cache, &motion, &req);
    assert_eq!(alone, after);
    // The noise seed matters.
    let other = camera.render(&mut cache, &motion, &FrameRequest { noise_seed: 78, ..req });
    assert_ne!(alone.rgb, other.rgb);
    // Rendering on another thread gives the same bytes.
    let threaded = std::thread::scope(|s| {
        s.spawn(|| {
            let fl = floor(FloorRecipe::default());
            camera.render(&mut camera.tile_cache(fl), &motion, &req)
        })
        .join()
        .expect("thread")
    });
    assert_eq!(alone, threaded);
}

#[test]
fn every_effect_switch_changes_the_image() {
    let recipe = FloorRecipe { gloss: 0.5, ..FloorRecipe::default() };
    let fl = floor(recipe);
    // A scene that exercises everything: fast motion with rotation, a height change for
    // defocus, a high gain for saturation, a glossy floor for glare.
    let motion = ConstantVelocity {
        start: RobotPose { dz_m: 0.004, ..start() },
        velocity_m_s: [SPEED_M_S, 0.1],
        yaw_rate_rad_s: 0.5,
        duration_s: 10.0,
    };
    let mut base = CameraConfig::default();
    base.sensor.analog_gain = 4.0;
    let render = |config: &CameraConfig| -> (RawFrame, Frame) {
        let camera = Camera::new(config.clone()).expect("valid");
        let mut cache = camera.tile_cache(fl.clone());
        (camera.render_raw(&mut cache, &motion, &request(4)), camera.render(&mut cache, &motion, &request(4)))
    };
    let (raw_on, frame_on) = render(&base);
    for name in Effects::NAMES {
        let mut off = base.clone();
        *off.effects.switch_mut(name).expect("known switch") = false;
        let (raw_off, frame_off) = render(&off);
        assert_ne!(raw_on, raw_off, "switching `{name}` off left the raw image unchanged");
        assert_ne!(frame_on.rgb, frame_off.rgb, "switching `{name}` off left the output unchanged");
    }
    assert!(Effects::default().switch_mut("no_such_effect").is_none());

    // Glare follows the floor's gloss: a matte floor gets none, the override forces it.
    let matte = floor(FloorRecipe { gloss: 0.0, ..FloorRecipe::default() });
    let glare_of = |config: &CameraConfig, fl: &Arc<Floor>| {
        let camera = Camera::new(config.clone()).expect("valid");
        camera.render_raw(&mut camera.tile_cache(fl.clone()), &motion, &request(4))
    };
    let mut no_glare = base.clone();
    no_glare.effects.glare = false;
    assert_eq!(glare_of(&base, &matte), glare_of(&no_glare, &matte));
    let mut forced = base.clone();
    forced.optics.gloss_override = Some(0.5);
    assert_eq!(glare_of(&forced, &matte), raw_on);

    // clean(): no noise, no randomness at all.
    let clean = Camera::new(base.clean()).expect("valid");
    let mut cache = clean.tile_cache(fl);
    let a = clean.render(&mut cache, &motion, &FrameRequest { index: 4, noise_seed: 1, labels: false });
    let b = clean.render(&mut cache, &motion, &FrameRequest { index: 4, noise_seed: 2, labels: false });
    assert_eq!(a.rgb, b.rgb);
    assert!(base.clean().effects == Effects::all(false));
}

#[test]
fn clean_render_is_the_ideal_floor() {
    let camera = Camera::new(CameraConfig::default().clean()).expect("valid");
    let fl = floor(FloorRecipe::default());
    let pose = RobotPose::planar(0.4, 2.1, 0.3);
    let frame = camera.render(&mut camera.tile_cache(fl.clone()), &still(pose), &request(0));
    let cal = camera.calibration();
    let (s, c) = pose.yaw_rad.sin_cos();
    let mut diffs = Vec::new();
    for v in (0..cal.height_px as usize).step_by(9) {
        for u in (0..cal.width_px as usize).step_by(7) {
            let x = (u as f64 + 0.5 - (cal.cx_px + 0.5)) * cal.m_per_px_x;
            let y = -(v as f64 + 0.5 - (cal.cy_px + 0.5)) * cal.m_per_px_y;
            let p = [pose.x_m + c * x - s * y, pose.y_m + s * x + c * y];
            let truth = fl.sample(p).reflectance[1];
            // The ISP maps reflectance r at the centre to linear `digital_gain · r`.
            let gain = camera.config().isp.digital_gain;
            let got = srgb_to_linear(frame.rgb[(v * cal.width_px as usize + u) * 3 + 1]) / gain;
            diffs.push((got - f64::from(truth)).abs());
        }
    }
    diffs.sort_by(f64::total_cmp);
    let median = diffs[diffs.len() / 2];
    assert!(median < 0.004, "median |clean − floor| = {median}");
}

#[test]
fn granule_centroids_project_onto_their_label_ids() {
    let mut config = CameraConfig::default();
    config.geometry.robot_from_camera = [0.01, -0.005, 0.2];
    let camera = Camera::new(config).expect("valid");
    let fl = floor(FloorRecipe::default());
    let pose = RobotPose::planar(-3.2, 0.7, 0.7);
    let req = FrameRequest { index: 0, noise_seed: 0, labels: true };
    let frame = camera.render(&mut camera.tile_cache(fl.clone()), &still(pose), &req);
    let ids = frame.id_mask.as_ref().expect("labels");
    let classes = frame.class_mask.as_ref().expect("labels");
    let cal = camera.calibration();
    let [cx_w, cy_w, yaw] = frame.world_from_camera;
    let (s, c) = yaw.sin_cos();
    let r = 0.04;
    let granules = fl.granules_in([cx_w - r, cy_w - r], [cx_w + r, cy_w + r]);
    let (mut tested, mut hits) = (0, 0);
    for g in &granules {
        let (dx, dy) = (g.centroid_m[0] - cx_w, g.centroid_m[1] - cy_w);
        let (x, y) = (c * dx + s * dy, -s * dx + c * dy);
        let u = (cal.cx_px + 0.5) + x / cal.m_per_px_x;
        let v = (cal.cy_px + 0.5) - y / cal.m_per_px_y;
        if u < 3.0 || v < 3.0 || u > f64::from(cal.width_px) - 3.0 || v > f64::from(cal.height_px) - 3.0 {
            continue;
        }
        tested += 1;
        let k = v as usize * cal.width_px as usize + u as usize;
        if ids[k] == g.id && classes[k] == g.class as u8 {
            hits += 1;
        }
    }
    assert!(tested >= 10, "only {tested} granules in view");
    assert!(hits as f64 >= 0.9 * tested as f64, "{hits} of {tested} centroids land on their id");
    // The anisotropy is real: swapping the scales would put the footprint elsewhere.
    assert!((cal.m_per_px_x / cal.m_per_px_y - (4.95 / 632.0) / (2.80 / 480.0)).abs() < 1e-9);
    assert!((cal.fx_px - 0.044 / (0.0495 / 632.0)).abs() < 1e-6);
}

#[test]
fn distortion_round_trip_and_correction_align_with_the_ideal_image() {
    let camera = Camera::new(CameraConfig::default()).expect("valid");
    let cal = camera.calibration();
    for &p in &[[0.5, 0.5], [631.5, 0.5], [316.0, 240.0], [10.0, 470.0], [600.0, 400.0]] {
        let d = camera.distort_px(p);
        let back = camera.undistort_px(d);
        assert!((back[0] - p[0]).hypot(back[1] - p[1]) < 0.1, "{p:?} -> {d:?} -> {back:?}");
    }
    assert!((camera.distort_px([0.5, 0.5])[0] - 0.5).abs() > 1.0, "the default lens distorts the corners");
    assert_eq!(cal.distortion, CameraConfig::default().optics.plumb_bob());

    // The corrected image of a distorted lens lines up with the ideal pinhole image.
    let mut only_distortion = CameraConfig::default().clean();
    only_distortion.effects.distortion = true;
    let distorted = Camera::new(only_distortion).expect("valid");
    let ideal = Camera::new(CameraConfig::default().clean()).expect("valid");
    let fl = floor(FloorRecipe::default());
    let motion = still(start());
    let a = green(&ideal.render(&mut ideal.tile_cache(fl.clone()), &motion, &request(0)));
    let b = green(&distorted.render(&mut distorted.tile_cache(fl), &motion, &request(0)));
    let w = cal.width_px as usize;
    for (r0, r1) in [(10, 40), (220, 260), (440, 470)] {
        let shift = horizontal_shift(&rows(&a, w, r0, r1), &rows(&b, w, r0, r1), 5);
        // Bilinear resampling of sharp, point-sampled granule edges leaves a phase bias of
        // ~0.1–0.2 px; a convention error would show the lens' full displacement (> 1 px).
        assert!(shift.abs() < 0.3, "rows {r0}..{r1}: corrected image shifted by {shift} px");
    }
}

#[test]
fn validate_refuses_bad_ranges_naming_the_field() {
    let field_of = |config: CameraConfig| match config.validate() {
        Err(crate::SynthError::InvalidParameter { field, .. }) => field,
        other => panic!("expected InvalidParameter, got {other:?}"),
    };
    let mut c = CameraConfig::default();
    c.geometry.width_px = 631;
    assert_eq!(field_of(c), "camera.geometry.width_px");
    let mut c = CameraConfig::default();
    c.sensor.read_noise_e = -1.0;
    assert_eq!(field_of(c), "camera.sensor.read_noise_e");
    let mut c = CameraConfig::default();
    c.sensor.analog_gain = 11.0;
    assert_eq!(field_of(c), "camera.sensor.analog_gain");
    let mut c = CameraConfig::default();
    c.timing.exposure_s = 0.015;
    assert_eq!(field_of(c), "camera.timing.exposure_s");
    let mut c = CameraConfig::default();
    c.optics.k1 = f64::NAN;
    assert_eq!(field_of(c), "camera.optics.k1");
    let mut c = CameraConfig::default();
    c.sensor.colour_response[2] = 0.0;
    assert_eq!(field_of(c), "camera.sensor.colour_response[2]");
    assert!(CameraConfig::default().validate().is_ok());
    assert!(
        Camera::new(CameraConfig {
            leds: LedRingConfig { count: 0, ..Default::default() },
            ..Default::default()
        })
        .is_err()
    );
    // serde: unknown fields are refused, missing ones take defaults.
    let parsed: CameraConfig = serde_json::from_str(r#"{"timing": {"exposure_s": 0.002}}"#).expect("parses");
    assert_eq!(parsed.timing.exposure_s, 0.002);
    assert_eq!(parsed.geometry, GeometryConfig::default());
    assert!(serde_json::from_str::<CameraConfig>(r#"{"timing": {"exposure": 0.002}}"#).is_err());
}

#[test]
fn a_cache_too_small_for_a_view_gives_the_same_frame() {
    // With room for one tile the footprint never fits a TileView, so the exposure runs through
    // the cache's own sampling: the bits must not depend on which path ran.
    let camera = Camera::new(CameraConfig::default()).expect("valid");
    let fl = floor(FloorRecipe::default());
    let motion = moving(SPEED_M_S, 0.4);
    let req = FrameRequest { index: 3, noise_seed: 11, labels: true };
    let viewed = camera.render(&mut camera.tile_cache(fl.clone()), &motion, &req);
    let mut tiny = TileCache::new(fl, camera.texel_m(), super::TILE_PX, 1);
    let cached = camera.render(&mut tiny, &motion, &req);
    assert!(tiny.tiles_drawn() > 1, "the small cache redrew tiles");
    assert_eq!(viewed, cached);
}

//! Tests of patch geometry and cutting.

use super::*;

fn cal(width: u32, height: u32, sx: f64, sy: f64) -> PixelCalibration {
    PixelCalibration {
        width_px: width,
        height_px: height,
        cx_px: f64::from(width) / 2.0 - 0.5,
        cy_px: f64::from(height) / 2.0 - 0.5,
        m_per_px_x: sx,
        m_per_px_y: sy,
    }
}

fn kp(x: f32, y: f32, angle_deg: f32) -> Keypoint {
    Keypoint { x_px: x, y_px: y, size_px: 10.0, angle_deg, response: 1.0, octave: 0 }
}

fn close(a: [f64; 2], b: [f64; 2], tol: f64) -> bool {
    (a[0] - b[0]).abs() < tol && (a[1] - b[1]).abs() < tol
}

#[test]
fn angle_conversion_round_trips_and_is_exact_on_the_axes() {
    let c = PixelCalibration::paper();
    for a in [0.0f32, 12.5, 45.0, 90.0, 179.0, 200.0, 270.0, 359.5] {
        let d = metric_direction_of_angle(a, &c);
        assert!((d[0].hypot(d[1]) - 1.0).abs() < 1e-12);
        let back = angle_of_metric_direction(d, &c);
        assert!((back - a).abs() < 1e-3, "{a} -> {back}");
    }
    assert!(close(metric_direction_of_angle(90.0, &c), [0.0, 1.0], 1e-12));
    // 45° in pixels is steeper than 45° in metres on the paper's pixels (wider than tall).
    let d = metric_direction_of_angle(45.0, &c);
    assert!(d[1] < d[0]);
    assert_eq!(angle_of_metric_direction([1.0, -1e-18], &c), 0.0);
}

#[test]
fn frame_geometry_follows_the_keypoint_direction() {
    let c = cal(200, 100, 7e-5, 5e-5);
    let spec = PatchSpec { size: 8, radius_px: 4.0, ..PatchSpec::default() };
    // Unrotated: rows go down the image, columns right; spacing isotropic in metres.
    let f = PatchFrame::new(&kp(50.0, 40.0, -1.0), &c, &spec).unwrap();
    let (p00, p01, p10) = (f.sample_px(0, 0), f.sample_px(0, 1), f.sample_px(1, 0));
    let dm = |a: [f64; 2], b: [f64; 2]| ((a[0] - b[0]) * 7e-5).hypot((a[1] - b[1]) * 5e-5);
    assert!((dm(p00, p01) - f.spacing_m).abs() < 1e-15 && (dm(p00, p10) - f.spacing_m).abs() < 1e-15);
    assert!(p01[0] > p00[0] && p01[1] == p00[1] && p10[1] > p00[1] && p10[0] == p00[0]);
    assert!((f.spacing_m - 2.0 * 4.0 * (7e-5f64 * 5e-5).sqrt() / 8.0).abs() < 1e-18);
    // The patch is centred on the keypoint.
    let mid = [
        (f.sample_px(3, 3)[0] + f.sample_px(4, 4)[0]) / 2.0,
        (f.sample_px(3, 3)[1] + f.sample_px(4, 4)[1]) / 2.0,
    ];
    assert!(close(mid, [50.0, 40.0], 1e-9));
    // With an angle, the patch's +column axis points along the pixel direction
    // (cos a, sin a), as SIFT's descriptor grid; rows along it turned +90°.
    for a in [0.0f32, 30.0, 90.0, 200.0] {
        let f = PatchFrame::new(&kp(50.0, 40.0, a), &c, &spec).unwrap();
        let (p, q) = (f.sample_px(4, 4), f.sample_px(4, 7));
        let ang = (q[1] - p[1]).atan2(q[0] - p[0]).to_degrees().rem_euclid(360.0);
        assert!((ang - f64::from(a)).abs() < 1e-6, "{a}: {ang}");
        // Down is right turned by +90° in metres: perpendicular, and a proper rotation.
        let (r, d) = (f.right_m, f.down_m);
        assert!((r[0] * d[0] + r[1] * d[1]).abs() < 1e-12 && (r[0] * d[1] - r[1] * d[0] - 1.0).abs() < 1e-12);
    }
    // rotate = false ignores the angle.
    let spec_fixed = PatchSpec { rotate: false, ..spec.clone() };
    let f = PatchFrame::new(&kp(50.0, 40.0, 77.0), &c, &spec_fixed).unwrap();
    assert_eq!((f.right_m, f.down_m), ([1.0, 0.0], [0.0, 1.0]));
    // The disc: corners out, the middle in.
    assert!(!f.in_disc(0, 0) && f.in_disc(0, 3) && f.in_disc(4, 4) && !f.in_disc(8, 4));
}

/// The dispatched (AVX2 where the CPU has it) patch cutters give the baseline copies' bits,
/// for rotated and unrotated patches, inside, across and outside the frame's border.
#[test]
fn the_dispatched_patch_cutters_give_the_baseline_bits() {
    let (w, h) = (160u32, 120u32);
    let mut s = 3u64;
    let mut next = move || {
        s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        (s >> 33) as u32
    };
    let classes: Vec<u8> = (0..w * h).map(|_| (next() % 5) as u8).collect();
    let rgb: Vec<u8> = (0..w * h * 3).map(|_| next() as u8).collect();
    let c = cal(w, h, 7e-5, 5e-5);
    for (input, channels) in [(PatchInput::Mask, 4), (PatchInput::Rgb, 3)] {
        let spec = PatchSpec { input, size: 24, radius_px: 14.0, rotate: true };
        let columns = disc_columns(spec.size);
        for k in 0..40 {
            let (x, y) = ((k * 37 % 200) as f32 - 20.0 + 0.37, (k * 53 % 150) as f32 - 15.0 + 0.61);
            let angle = if k % 5 == 0 { -1.0 } else { k as f32 * 9.7 };
            let frame = PatchFrame::new(&kp(x, y, angle), &c, &spec).unwrap();
            let n = channels * spec.size * spec.size;
            let (mut base, mut best) = (vec![0f32; n], vec![0f32; n]);
            let size = (w as usize, h as usize);
            if input == PatchInput::Mask {
                cut_mask_patch(&frame, &columns, channels, &mut base, &classes, size);
                cut_mask_patch_best(&frame, &columns, channels, &mut best, &classes, size);
            } else {
                cut_rgb_patch(&frame, &columns, channels, &mut base, &rgb, size);
                cut_rgb_patch_best(&frame, &columns, channels, &mut best, &rgb, size);
            }
            assert!(
                base.iter().zip(&best).all(|(a, b)| a.to_bits() == b.to_bits()),
                "{input:?} keypoint {k}"
            );
        }
    }
}

#[test]
fn disc_columns_are_the_disc() {
    for size in [1, 2, 5, 8, 64] {
        for (a, &(lo, hi)) in disc_columns(size).iter().enumerate() {
            let inside: Vec<usize> = (0..size).filter(|&b| in_disc(size, a, b)).collect();
            assert_eq!((lo..hi).collect::<Vec<_>>(), inside, "size {size}, row {a}");
        }
    }
}

#[test]
fn mask_patch_of_a_uniform_map_is_the_disc() {
    let (w, h) = (300u32, 200u32);
    let map = ClassMap::new(w, h, vec![3; (w * h) as usize]).unwrap();
    let c = cal(w, h, 7e-5, 5e-5);
    let spec = PatchSpec::default();
    let p = cut_patches(PatchSource::Mask(&map), &c, &[kp(150.0, 100.0, 33.0)], &spec).unwrap();
    assert_eq!(p.shape(), [1, 4, 64, 64]);
    let f = PatchFrame::new(&kp(150.0, 100.0, 33.0), &c, &spec).unwrap();
    let patch = p.get(0);
    let mut inside = 0;
    for a in 0..64 {
        for b in 0..64 {
            let v: Vec<f32> = (0..4).map(|ch| patch[ch * 4096 + a * 64 + b]).collect();
            if f.in_disc(a, b) {
                inside += 1;
                let want = [0.0, 0.0, 1.0, 0.0];
                assert!(v.iter().zip(want).all(|(x, y)| (x - y).abs() < 1e-6), "({a}, {b}): {v:?}");
            } else {
                assert_eq!(v, [0.0; 4]);
            }
        }
    }
    // A disc of radius 32 samples holds about π·32² of them.
    assert!((inside as f64 - std::f64::consts::PI * 1024.0).abs() < 40.0, "{inside}");
}

#[test]
fn out_of_image_samples_are_zero_and_values_interpolate() {
    // A map whose left half is red, right half white; a keypoint at the top-left corner.
    let (w, h) = (200u32, 150u32);
    let classes = (0..w * h).map(|i| if i % w < 100 { 1 } else { 4 }).collect();
    let map = ClassMap::new(w, h, classes).unwrap();
    let c = cal(w, h, 6e-5, 6e-5);
    let spec = PatchSpec { size: 16, radius_px: 8.0, ..PatchSpec::default() };
    let p = cut_patches(PatchSource::Mask(&map), &c, &[kp(0.0, 0.0, -1.0)], &spec).unwrap();
    // Square pixels, unrotated, one pixel per sample: sample (a, b) reads pixel
    // (b + 0.5 − 8, a + 0.5 − 8).
    let red = |a: usize, b: usize| p.get(0)[a * 16 + b];
    assert_eq!(red(12, 12), 1.0); // (4.5, 4.5): all four neighbours inside
    assert_eq!(red(8, 8), 1.0); // (0.5, 0.5)
    assert!((red(12, 7) - 0.5).abs() < 1e-6); // (−0.5, 4.5): the left pair is outside
    assert!((red(7, 7) - 0.25).abs() < 1e-6); // (−0.5, −0.5): only pixel (0, 0) inside
    assert_eq!(red(2, 2), 0.0); // (−5.5, −5.5)
    // The red/white boundary at x = 99.5 interpolates: a keypoint at (99.25, 75) samples
    // x = 99.25 + (b + 0.5 − 8) · 1 at b = 8: x = 99.75 → 0.25 red, 0.75 white.
    let p = cut_patches(PatchSource::Mask(&map), &c, &[kp(99.25, 75.0, -1.0)], &spec).unwrap();
    let q = p.get(0);
    assert!((q[8 * 16 + 8] - 0.25).abs() < 1e-6 && (q[3 * 256 + 8 * 16 + 8] - 0.75).abs() < 1e-6);
    // Far outside the image: all zeros, no panic.
    let p = cut_patches(PatchSource::Mask(&map), &c, &[kp(-1e30, 1e30, 10.0)], &spec).unwrap();
    assert!(p.data.iter().all(|&v| v == 0.0));
}

#[test]
fn rgb_patches_and_bytes() {
    let (w, h) = (120u32, 90u32);
    let rgb: Vec<u8> = (0..w * h).flat_map(|_| [200u8, 100, 51]).collect();
    let view = RgbImageView::new(w, h, &rgb).unwrap();
    let c = cal(w, h, 7e-5, 5e-5);
    let spec = PatchSpec { input: PatchInput::Rgb, size: 32, radius_px: 20.0, rotate: true };
    let kps = [kp(60.0, 45.0, 0.0), kp(30.0, 40.0, 123.0)];
    let p = cut_patches(PatchSource::Rgb(view), &c, &kps, &spec).unwrap();
    assert_eq!(p.shape(), [2, 3, 32, 32]);
    let centre = 16 * 32 + 16;
    let v: Vec<f32> = (0..3).map(|ch| p.get(1)[ch * 1024 + centre]).collect();
    assert!(
        (v[0] - 200.0 / 255.0).abs() < 1e-6
            && (v[1] - 100.0 / 255.0).abs() < 1e-6
            && (v[2] - 0.2).abs() < 1e-6
    );
    assert_eq!(p.get(0)[0], 0.0);
    let b = cut_patches_u8(PatchSource::Rgb(view), &c, &kps, &spec).unwrap();
    assert_eq!(b.shape(), p.shape());
    assert_eq!((b.get(1)[centre], b.get(1)[1024 + centre], b.get(1)[2048 + centre]), (200, 100, 51));
    for (&u, &f) in b.data.iter().zip(&p.data) {
        assert_eq!(u, (f * 255.0).round() as u8);
    }
}

#[test]
fn bad_inputs_are_errors() {
    let map = ClassMap::new(20, 10, vec![0; 200]).unwrap();
    let c = cal(20, 10, 1e-4, 1e-4);
    let spec = PatchSpec::default();
    let ok = [kp(5.0, 5.0, 0.0)];
    let e = cut_patches(PatchSource::Mask(&map), &cal(20, 11, 1e-4, 1e-4), &ok, &spec).unwrap_err();
    assert_eq!(e, LocalizeError::shape("class_map.height", 11, 10));
    let rgb_spec = PatchSpec { input: PatchInput::Rgb, ..spec.clone() };
    let e = cut_patches(PatchSource::Mask(&map), &c, &ok, &rgb_spec).unwrap_err();
    assert!(e.to_string().contains("patch.input"), "{e}");
    let bad = [kp(5.0, 5.0, 0.0), kp(f32::NAN, 5.0, 0.0)];
    let e = cut_patches(PatchSource::Mask(&map), &c, &bad, &spec).unwrap_err();
    assert!(e.to_string().contains("keypoints[1].x_px"), "{e}");
    let bad = [kp(5.0, 5.0, f32::INFINITY)];
    let e = cut_patches(PatchSource::Mask(&map), &c, &bad, &spec).unwrap_err();
    assert!(e.to_string().contains("keypoints[0].angle_deg"), "{e}");
    for s in [PatchSpec { size: 0, ..spec.clone() }, PatchSpec { radius_px: -1.0, ..spec.clone() }] {
        assert!(cut_patches(PatchSource::Mask(&map), &c, &ok, &s).is_err());
    }
    let rgb = vec![0u8; 599];
    let view = RgbImageView { width: 20, height: 10, data: &rgb };
    let e = cut_patches(PatchSource::Rgb(view), &c, &ok, &rgb_spec).unwrap_err();
    assert_eq!(e, LocalizeError::shape("image.data.len", 600, 599));
    let e = cut_patches(PatchSource::Mask(&map), &cal(20, 10, 1e-4, f64::NAN), &ok, &spec).unwrap_err();
    assert!(e.to_string().contains("calibration.m_per_px_y"), "{e}");
    // No keypoints: an empty batch.
    let p = cut_patches(PatchSource::Mask(&map), &c, &[], &spec).unwrap();
    assert_eq!((p.shape(), p.data.len()), ([0, 4, 64, 64], 0));
}

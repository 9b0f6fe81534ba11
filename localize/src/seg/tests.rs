//! Scene-level tests of SEG and SIM patches on synthetic floors drawn in metric space with the
//! paper's anisotropic calibration: orientation accuracy, the 180° rule and rotation
//! normalisation of patches under a rotated camera. (SEG's speed is measured by `koala bench`,
//! not here.)

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::calibration::PixelCalibration;
use crate::types::Keypoint;

/// A filled polygon on the floor, metres in the scene frame (u right, v down at rotation 0).
struct Shape {
    class: u8,
    poly: Vec<[f64; 2]>,
    centre: [f64; 2],
    reach: f64,
}

impl Shape {
    /// A star-shaped polygon: vertex k at angle `rot + 360° k / n` and radius `radii_mm[k]`.
    fn star(class: u8, centre_mm: [f64; 2], radii_mm: &[f64], rot_deg: f64) -> Self {
        let n = radii_mm.len() as f64;
        let centre = [centre_mm[0] * 1e-3, centre_mm[1] * 1e-3];
        let poly = radii_mm
            .iter()
            .enumerate()
            .map(|(k, r)| {
                let a = (rot_deg + 360.0 * k as f64 / n).to_radians();
                [centre[0] + r * 1e-3 * a.cos(), centre[1] + r * 1e-3 * a.sin()]
            })
            .collect();
        let reach = radii_mm.iter().cloned().fold(0.0, f64::max) * 1e-3;
        Self { class, poly, centre, reach }
    }

    /// An ellipse with semi-axes `a_mm`, `b_mm`, its major axis at `angle_deg`, as a 720-gon.
    fn ellipse(class: u8, centre_mm: [f64; 2], a_mm: f64, b_mm: f64, angle_deg: f64) -> Self {
        let (c, s) = (angle_deg.to_radians().cos(), angle_deg.to_radians().sin());
        let centre = [centre_mm[0] * 1e-3, centre_mm[1] * 1e-3];
        let poly = (0..720)
            .map(|k| {
                let t = (k as f64 / 2.0).to_radians();
                let (x, y) = (a_mm * 1e-3 * t.cos(), b_mm * 1e-3 * t.sin());
                [centre[0] + c * x - s * y, centre[1] + s * x + c * y]
            })
            .collect();
        Self { class, poly, centre, reach: a_mm.max(b_mm) * 1e-3 }
    }

    /// Even-odd point in polygon.
    fn contains(&self, p: [f64; 2]) -> bool {
        if (p[0] - self.centre[0]).hypot(p[1] - self.centre[1]) > self.reach {
            return false;
        }
        let mut inside = false;
        let n = self.poly.len();
        for i in 0..n {
            let (a, b) = (self.poly[i], self.poly[(i + 1) % n]);
            if (a[1] > p[1]) != (b[1] > p[1]) && p[0] < a[0] + (p[1] - a[1]) / (b[1] - a[1]) * (b[0] - a[0]) {
                inside = !inside;
            }
        }
        inside
    }
}

/// Renders `shapes` as a camera at the frame centre rotated by `rot_deg` sees them: pixel `q`
/// (metres from the frame centre, image-aligned) shows the floor at `R(rot) q`.
fn render(shapes: &[Shape], cal: &PixelCalibration, rot_deg: f64) -> ClassMap {
    let (w, h) = (cal.width_px as usize, cal.height_px as usize);
    let (c, s) = (rot_deg.to_radians().cos(), rot_deg.to_radians().sin());
    let mut classes = vec![0u8; w * h];
    for y in 0..h {
        for x in 0..w {
            let q = [(x as f64 - cal.cx_px) * cal.m_per_px_x, (y as f64 - cal.cy_px) * cal.m_per_px_y];
            let p = [c * q[0] - s * q[1], s * q[0] + c * q[1]];
            if let Some(shape) = shapes.iter().find(|sh| sh.contains(p)) {
                classes[y * w + x] = shape.class;
            }
        }
    }
    ClassMap::new(w as u32, h as u32, classes).unwrap()
}

/// The detection of class `class` nearest the frame centre (the granule under test).
fn central(found: &SegDetections, cal: &PixelCalibration, class: u8) -> (Keypoint, Blob) {
    let d = |b: &Blob| (b.centroid_px[0] - cal.cx_px).hypot(b.centroid_px[1] - cal.cy_px);
    let i = (0..found.blobs.len())
        .filter(|&i| found.blobs[i].class == class)
        .min_by(|&i, &j| d(&found.blobs[i]).total_cmp(&d(&found.blobs[j])))
        .expect("the central granule is detected");
    assert!(d(&found.blobs[i]) < 15.0, "{:?}", found.blobs[i]);
    (found.keypoints[i], found.blobs[i])
}

fn mean_abs_diff(a: &[f32], b: &[f32]) -> f64 {
    a.iter().zip(b).map(|(x, y)| f64::from((x - y).abs())).sum::<f64>() / a.len() as f64
}

/// Signed difference of two angles, degrees in (−180, 180].
fn angle_diff_deg(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(360.0);
    if d > 180.0 { d - 360.0 } else { d }
}

/// Granule A: an irregular red granule elongated along ~20°, its neighbours mostly on the +u
/// side of its major axis.
fn scene_a() -> Vec<Shape> {
    vec![
        Shape::star(1, [0.0, 0.0], &[1.9, 0.9, 0.7, 0.8, 1.4, 0.8, 0.6, 1.0], 20.0),
        Shape::star(2, [3.0, 0.9], &[0.7, 0.6, 0.8, 0.5, 0.6, 0.7], 10.0),
        Shape::star(3, [2.2, -2.4], &[0.6, 0.5, 0.7, 0.6, 0.5], 0.0),
        Shape::star(4, [-2.6, 2.2], &[0.5, 0.6, 0.4, 0.6, 0.5], 30.0),
        Shape::star(2, [0.4, 3.0], &[0.8, 0.5, 0.6, 0.7, 0.4, 0.6], 0.0),
        Shape::star(1, [3.9, -1.2], &[0.5, 0.4, 0.6, 0.5], 45.0),
        Shape::star(4, [-1.2, -3.3], &[0.6, 0.7, 0.5, 0.6, 0.7], 12.0),
        Shape::star(3, [5.5, 3.5], &[1.0, 0.8, 1.1, 0.9], 0.0),
    ]
}

/// Granule B: a blue granule of another shape with other neighbours.
fn scene_b() -> Vec<Shape> {
    vec![
        Shape::star(3, [0.0, 0.0], &[1.5, 1.1, 1.3, 0.7, 1.6, 0.6, 0.9], -35.0),
        Shape::star(1, [-2.8, -1.5], &[0.9, 0.7, 0.8, 0.6, 0.9], 0.0),
        Shape::star(4, [1.0, 2.9], &[0.6, 0.8, 0.7, 0.5], 20.0),
        Shape::star(2, [2.9, -2.0], &[0.7, 0.5, 0.8, 0.6, 0.7, 0.5], 5.0),
        Shape::star(4, [-3.4, 1.8], &[0.5, 0.4, 0.6, 0.5], 0.0),
        Shape::star(1, [3.6, 1.0], &[0.4, 0.6, 0.5, 0.5, 0.4], 0.0),
    ]
}

#[test]
fn ellipse_orientation_is_metric_within_a_degree() {
    let cal = PixelCalibration::paper();
    for alpha in [0.0, 15.0, 37.0, 45.0, 60.0, 90.0, 110.0, 135.0, 163.0] {
        let map = render(&[Shape::ellipse(2, [0.0, 0.0], 1.6, 0.6, alpha)], &cal, 0.0);
        let config = SegConfig { min_coloured_in_radius: 0, ..SegConfig::default() };
        let found = detect_blobs(&map, &cal, &config).unwrap();
        assert_eq!(found.blobs.len(), 1);
        let b = found.blobs[0];
        // The axis is undirected: compare modulo 180°.
        let err = angle_diff_deg(2.0 * b.up_angle_deg, 2.0 * alpha) / 2.0;
        assert!(err.abs() < 1.0, "alpha {alpha}: {b:?}");
        assert!(
            (b.major_axis_m / 3.2e-3 - 1.0).abs() < 0.03 && (b.minor_axis_m / 1.2e-3 - 1.0).abs() < 0.05,
            "{b:?}"
        );
        // The keypoint angle is the patch's +column axis: "up" turned by +90°, in pixels.
        let right = metric_direction_of_angle(found.keypoints[0].angle_deg, &cal);
        let right_deg = right[1].atan2(right[0]).to_degrees();
        assert!(angle_diff_deg(right_deg, b.up_angle_deg + 90.0).abs() < 1e-3);
        if alpha == 45.0 {
            // Pixel-space moments would be off by about 8° here: the test can tell.
            let c = label_components(&map).components[0];
            let px_deg = 0.5 * (2.0 * c.mu11_px2).atan2(c.mu20_px2 - c.mu02_px2).to_degrees();
            assert!((px_deg - 45.0).abs() > 5.0, "{px_deg}");
        }
    }
}

#[test]
fn the_more_coloured_half_ends_up_on_top() {
    let cal = PixelCalibration::paper();
    let spec = PatchSpec::default();
    let mut ups = Vec::new();
    for side in [-1.0, 1.0] {
        // A horizontal ellipse (metric) with all its neighbours on one side along the axis.
        let shapes = vec![
            Shape::ellipse(1, [0.0, 0.0], 1.5, 0.6, 0.0),
            Shape::star(3, [side * 2.8, 0.6], &[0.7, 0.6, 0.8, 0.5, 0.6], 0.0),
            Shape::star(4, [side * 3.2, -1.4], &[0.6, 0.5, 0.7, 0.6], 10.0),
            Shape::star(2, [side * 2.5, 2.4], &[0.5, 0.6, 0.5, 0.7], 0.0),
        ];
        let map = render(&shapes, &cal, 0.0);
        let found = detect_blobs(&map, &cal, &SegConfig::default()).unwrap();
        let (kp, blob) = central(&found, &cal, 1);
        assert!(blob.coloured_upper > blob.coloured_lower + 500, "{blob:?}");
        // The moment angle is in (−90°, 90°], i.e. pointing right: neighbours on the left
        // need the flip.
        assert_eq!(blob.flipped, side < 0.0, "{blob:?}");
        ups.push(blob.up_angle_deg);
        let p = cut_patches(PatchSource::Mask(&map), &cal, &[kp], &spec).unwrap();
        let (mut upper, mut lower) = (0.0, 0.0);
        for plane in p.get(0).chunks_exact(64 * 64) {
            upper += plane[..32 * 64].iter().sum::<f32>();
            lower += plane[32 * 64..].iter().sum::<f32>();
        }
        assert!(upper > 1.5 * lower, "side {side}: upper {upper}, lower {lower}");
    }
    assert!(angle_diff_deg(ups[0], 180.0).abs() < 1.0 && angle_diff_deg(ups[1], 0.0).abs() < 1.0, "{ups:?}");
}

#[test]
fn normalised_patches_do_not_depend_on_the_camera_rotation() {
    let cal = PixelCalibration::paper();
    let spec = PatchSpec::default();
    let fixed = PatchSpec { rotate: false, ..spec.clone() };
    let mut patches = Vec::new();
    for (scene, class) in [(scene_a(), 1), (scene_b(), 3)] {
        let mut per_rotation = Vec::new();
        for rot in [0.0, 90.0, 37.0, 200.0] {
            let map = render(&scene, &cal, rot);
            let found = detect_blobs(&map, &cal, &SegConfig::default()).unwrap();
            let (kp, blob) = central(&found, &cal, class);
            per_rotation.push((rot, blob.up_angle_deg, kp));
            let cut = |s: &PatchSpec| cut_patches(PatchSource::Mask(&map), &cal, &[kp], s).unwrap().data;
            patches.push((class, rot, cut(&spec), cut(&fixed)));
        }
        // The floor's direction f shows in the image at f − rot: "up" turns with the camera.
        let up0 = per_rotation[0].1;
        for &(rot, up, _) in &per_rotation[1..] {
            assert!(angle_diff_deg(up, up0 - rot).abs() < 1.5, "rotation {rot}: up {up}, at 0: {up0}");
        }
    }
    let (a0, b0) = (&patches[0], &patches[4]);
    let mut worst_same = 0f64;
    for (class, rot, normalised, unrotated) in &patches {
        let reference = if *class == 1 { a0 } else { b0 };
        let same = mean_abs_diff(normalised, &reference.2);
        worst_same = worst_same.max(same);
        assert!(same < 0.05, "class {class} at {rot}°: mean abs diff {same}");
        if *rot == 90.0 {
            // Without normalisation the same granule's patches differ much more.
            let raw = mean_abs_diff(unrotated, &reference.3);
            assert!(raw > 4.0 * same.max(0.005), "class {class}: unrotated {raw}, normalised {same}");
        }
    }
    let mut best_other = f64::INFINITY;
    for pa in &patches[..4] {
        for pb in &patches[4..] {
            best_other = best_other.min(mean_abs_diff(&pa.2, &pb.2));
        }
    }
    assert!(best_other > 4.0 * worst_same, "different granules {best_other}, same {worst_same}");
    println!("rotation normalisation: same granule ≤ {worst_same:.4}, different granules ≥ {best_other:.4}");
}

/// A paper-sized frame of random granules covering about a third of the floor.
fn random_floor(seed: u64) -> ClassMap {
    let cal = PixelCalibration::paper();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut shapes = Vec::new();
    for _ in 0..260 {
        let centre = [rng.random_range(-26.0..26.0), rng.random_range(-15.0..15.0)];
        let n = rng.random_range(5..9);
        let scale = rng.random_range(0.4..1.3);
        let radii: Vec<f64> = (0..n).map(|_| scale * rng.random_range(0.6..1.4)).collect();
        shapes.push(Shape::star(rng.random_range(1..=4), centre, &radii, rng.random_range(0.0..360.0)));
    }
    render(&shapes, &cal, 0.0)
}

#[test]
fn detection_is_deterministic_on_a_random_floor() {
    let cal = PixelCalibration::paper();
    let map = random_floor(3);
    let a = detect_blobs(&map, &cal, &SegConfig::default()).unwrap();
    let b = detect_blobs(&map.clone(), &cal, &SegConfig::default()).unwrap();
    assert_eq!(a, b);
    assert!(a.keypoints.len() > 20, "{}", a.keypoints.len());
    // Raster order of first pixels, every angle in [0, 360).
    assert!(
        a.blobs
            .windows(2)
            .all(|w| (w[0].first_px[1], w[0].first_px[0]) < (w[1].first_px[1], w[1].first_px[0]))
    );
    assert!(a.keypoints.iter().all(|k| (0.0..360.0).contains(&k.angle_deg)));
}

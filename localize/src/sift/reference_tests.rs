//! Cross-check against OpenCV 4.14 `cv2.SIFT_create(nfeatures=70, contrastThreshold=0.03)` on
//! the committed frames. The reference CSVs come from `scripts/opencv_sift_reference.py`.

use super::*;

/// One reference keypoint with its descriptor.
struct RefKeypoint {
    kp: Keypoint,
    desc: Vec<f32>,
}

fn data_path(name: &str) -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests").join("data").join(name)
}

fn load_reference(name: &str) -> Vec<RefKeypoint> {
    let text = std::fs::read_to_string(data_path(name)).unwrap();
    text.lines()
        .filter(|l| !l.starts_with('#'))
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            assert_eq!(f.len(), 6 + DESCR_LEN, "{name}: bad line");
            let num = |i: usize| f[i].parse::<f32>().unwrap();
            RefKeypoint {
                kp: Keypoint {
                    x_px: num(0),
                    y_px: num(1),
                    size_px: num(2),
                    angle_deg: num(3),
                    response: num(4),
                    octave: f[5].parse().unwrap(),
                },
                desc: (6..6 + DESCR_LEN).map(num).collect(),
            }
        })
        .collect()
}

fn load_frame(name: &str) -> (u32, u32, Vec<u8>) {
    let img = image::open(data_path(name)).unwrap().to_rgb8();
    (img.width(), img.height(), img.into_raw())
}

/// Agreement of one run with the reference.
#[derive(Debug)]
struct Agreement {
    /// Reference keypoints.
    n_ref: usize,
    /// Our keypoints.
    n_ours: usize,
    /// Reference keypoints with one of ours within `POSITION_TOL_PX` (and the same angle
    /// within `ANGLE_TOL_DEG`, so that multi-orientation keypoints pair up one to one).
    matched: usize,
    /// Largest |Δsize| / size over matched pairs.
    max_rel_size_err: f32,
    /// Largest angle difference over matched pairs, degrees.
    max_angle_err_deg: f32,
    /// Median descriptor L2 distance over matched pairs (norms are ≈ 512).
    median_desc_dist: f32,
    /// Largest descriptor L2 distance over matched pairs.
    max_desc_dist: f32,
}

/// Position tolerance for pairing, pixels.
const POSITION_TOL_PX: f32 = 0.5;
/// Angle tolerance for pairing, degrees.
const ANGLE_TOL_DEG: f32 = 5.0;

fn angle_diff_deg(a: f32, b: f32) -> f32 {
    let d = (a - b).rem_euclid(360.0);
    d.min(360.0 - d)
}

fn compare(reference: &[RefKeypoint], kps: &[Keypoint], desc: &DescriptorSet) -> Agreement {
    let mut used = vec![false; kps.len()];
    let mut matched = 0;
    let (mut max_size, mut max_angle, mut dists) = (0f32, 0f32, Vec::new());
    for r in reference {
        let best = kps
            .iter()
            .enumerate()
            .filter(|(i, k)| {
                !used[*i]
                    && (k.x_px - r.kp.x_px).hypot(k.y_px - r.kp.y_px) <= POSITION_TOL_PX
                    && angle_diff_deg(k.angle_deg, r.kp.angle_deg) <= ANGLE_TOL_DEG
            })
            .min_by(|(_, a), (_, b)| {
                let da = (a.x_px - r.kp.x_px).hypot(a.y_px - r.kp.y_px);
                let db = (b.x_px - r.kp.x_px).hypot(b.y_px - r.kp.y_px);
                da.total_cmp(&db)
            });
        let Some((i, k)) = best else { continue };
        used[i] = true;
        matched += 1;
        max_size = max_size.max((k.size_px - r.kp.size_px).abs() / r.kp.size_px);
        max_angle = max_angle.max(angle_diff_deg(k.angle_deg, r.kp.angle_deg));
        let d: f32 = desc.get(i).iter().zip(&r.desc).map(|(a, b)| (a - b) * (a - b)).sum::<f32>().sqrt();
        dists.push(d);
    }
    dists.sort_by(f32::total_cmp);
    Agreement {
        n_ref: reference.len(),
        n_ours: kps.len(),
        matched,
        max_rel_size_err: max_size,
        max_angle_err_deg: max_angle,
        median_desc_dist: dists.get(dists.len() / 2).copied().unwrap_or(f32::INFINITY),
        max_desc_dist: dists.last().copied().unwrap_or(f32::INFINITY),
    }
}

fn run_frame(frame: &str, config: SiftConfig) -> Agreement {
    let (w, h, rgb) = load_frame(&format!("frame-{frame}.png"));
    let reference = load_reference(&format!("sift-frame-{frame}.csv"));
    let sift = Sift::new(config).unwrap();
    let (kps, desc) = sift.detect_and_describe(RgbImageView::new(w, h, &rgb).unwrap());
    compare(&reference, &kps, &desc)
}

#[test]
fn matches_opencv_on_frame_a() {
    let a = run_frame("a", SiftConfig::default());
    eprintln!("frame-a: {a:?}");
    assert!(a.n_ref >= 60 && a.n_ours.abs_diff(a.n_ref) <= 5, "{a:?}");
    assert!(a.matched as f32 >= 0.9 * a.n_ref as f32, "{a:?}");
    assert!(a.max_rel_size_err < 0.01 && a.max_angle_err_deg < 1.0, "{a:?}");
    assert!(a.median_desc_dist < 5.0 && a.max_desc_dist < 50.0, "{a:?}");
}

#[test]
fn matches_opencv_on_frame_b() {
    let b = run_frame("b", SiftConfig::default());
    eprintln!("frame-b: {b:?}");
    assert!(b.n_ref >= 60 && b.n_ours.abs_diff(b.n_ref) <= 5, "{b:?}");
    assert!(b.matched as f32 >= 0.9 * b.n_ref as f32, "{b:?}");
    assert!(b.max_rel_size_err < 0.01 && b.max_angle_err_deg < 1.0, "{b:?}");
    assert!(b.median_desc_dist < 5.0 && b.max_desc_dist < 50.0, "{b:?}");
}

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

/// Runs `config` on frame `frame` and compares with reference file `{prefix}-frame-{frame}.csv`
/// (`sift`: nfeatures = 70; `sift-all`: nfeatures = 0).
fn run_frame(prefix: &str, frame: &str, config: SiftConfig) -> Agreement {
    let (w, h, rgb) = load_frame(&format!("frame-{frame}.png"));
    let reference = load_reference(&format!("{prefix}-frame-{frame}.csv"));
    let sift = Sift::new(config).unwrap();
    let (kps, desc) = sift.detect_and_describe(RgbImageView::new(w, h, &rgb).unwrap());
    compare(&reference, &kps, &desc)
}

/// Fraction of reference keypoints that must be matched. Both frames reach 100 % (70 of 70,
/// and 220 of 220 and 237 of 237 uncapped);
/// the bar leaves room for one or two keypoints flipping at the `nfeatures` boundary or at a
/// threshold when float rounding in the blurs differs on another machine.
const MIN_MATCHED_FRACTION: f32 = 0.95;
/// Largest relative size error of a matched pair (reached: 1e-3 on the capped sets; 2.7 % for
/// one of the 237 uncapped keypoints of frame b, a refinement that ends a hair differently).
const MAX_REL_SIZE_ERR: f32 = 0.05;
/// Largest angle error of a matched pair, degrees (reached: 0.1°).
const MAX_ANGLE_ERR_DEG: f32 = 1.0;
/// Median descriptor distance over matched pairs (reached: 0; norms are ≈ 512).
const MAX_MEDIAN_DESC_DIST: f32 = 3.0;
/// Largest descriptor distance over matched pairs (reached: 2.6 on the capped sets, i.e. a few
/// elements off by 1; 16.3 for the same uncapped keypoint of frame b).
const MAX_DESC_DIST: f32 = 40.0;

/// The agreement criteria; `Err` says which failed.
fn check(a: &Agreement) -> Result<(), String> {
    if a.n_ref < 60 || a.n_ours.abs_diff(a.n_ref) > (a.n_ref / 20).max(3) {
        return Err(format!("counts: {a:?}"));
    }
    if (a.matched as f32) < MIN_MATCHED_FRACTION * a.n_ref as f32 {
        return Err(format!("matched fraction: {a:?}"));
    }
    if a.max_rel_size_err >= MAX_REL_SIZE_ERR || a.max_angle_err_deg >= MAX_ANGLE_ERR_DEG {
        return Err(format!("size or angle: {a:?}"));
    }
    if a.median_desc_dist >= MAX_MEDIAN_DESC_DIST || a.max_desc_dist >= MAX_DESC_DIST {
        return Err(format!("descriptors: {a:?}"));
    }
    Ok(())
}

#[test]
fn matches_opencv_on_frame_a() {
    let a = run_frame("sift", "a", SiftConfig::default());
    eprintln!("frame-a: {a:?}");
    check(&a).unwrap();
}

#[test]
fn matches_opencv_on_frame_b() {
    let b = run_frame("sift", "b", SiftConfig::default());
    eprintln!("frame-b: {b:?}");
    check(&b).unwrap();
}

fn uncapped() -> SiftConfig {
    SiftConfig { n_features: 0, ..SiftConfig::default() }
}

#[test]
fn matches_opencv_without_feature_cap() {
    for frame in ["a", "b"] {
        let a = run_frame("sift-all", frame, uncapped());
        eprintln!("all, frame-{frame}: {a:?}");
        check(&a).unwrap();
    }
}

/// The criteria can fail: each wrong parameter alone is caught (on the uncapped reference, as
/// the 70 strongest keypoints of frame a are all far above even twice the contrast threshold).
#[test]
fn wrong_parameters_fail_the_cross_check() {
    let wrong = [
        SiftConfig { contrast_threshold: 0.06, ..uncapped() },
        SiftConfig { contrast_threshold: 0.033, ..uncapped() },
        SiftConfig { edge_threshold: 8.0, ..uncapped() },
        SiftConfig { sigma: 1.7, ..uncapped() },
        SiftConfig { n_octave_layers: 4, ..uncapped() },
    ];
    for config in wrong {
        let a = run_frame("sift-all", "a", config.clone());
        eprintln!("{config:?}: {a:?}");
        assert!(check(&a).is_err(), "{config:?} passed: {a:?}");
    }
}

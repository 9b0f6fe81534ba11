use std::sync::OnceLock;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::calibration::PixelCalibration;
use crate::geometry::pose_errors;
use crate::map::test_floor::{TestFloor, zigzag_poses};
use crate::map::{MapBuilder, MapConfig, MapFrame};
use crate::method::Method;

/// Pixel noise of the rendered frames, ± grey levels.
const NOISE: u8 = 3;
/// Neighbours per keypoint on the test's 14 × 10 cm floor. The mapped area is hardly larger
/// than the mode radius (5.7 cm), so the mode filter cannot drop the k − 1 wrong
/// neighbours of each keypoint as it does on the paper's 144 m²: with k = 20 about 95 % of
/// the kept candidates are wrong and 100 RANSAC trials of 3 rarely draw 3 right ones.
const SMALL_MAP_K: usize = 2;
/// Inliers that the test calls a confident prediction (frames on the map get 50 or more).
const CONFIDENT_INLIERS: usize = 15;
/// Success: within 1 cm and 2°.
const MAX_POSITION_ERROR_M: f64 = 0.01;
const MAX_ANGLE_ERROR_DEG: f64 = 2.0;

fn floor() -> &'static TestFloor {
    static FLOOR: OnceLock<TestFloor> = OnceLock::new();
    FLOOR.get_or_init(|| TestFloor::new(11, 0.14, 0.10))
}

fn build_map(method: Method) -> Map {
    let cal = PixelCalibration::paper();
    let poses = zigzag_poses([0.03, 0.11], [0.03, 0.07], 0.01, 0.007, 5);
    let images: Vec<Vec<u8>> =
        poses.iter().enumerate().map(|(i, p)| floor().render(&cal, p, NOISE, 1000 + i as u64)).collect();
    let frames: Vec<MapFrame<'_>> = images
        .iter()
        .zip(&poses)
        .enumerate()
        .map(|(i, (img, p))| MapFrame {
            image: RgbImageView::new(cal.width_px, cal.height_px, img).unwrap(),
            world_from_camera: *p,
            frame_id: i as u64,
        })
        .collect();
    let mut b = MapBuilder::new(method, cal, MapConfig::default()).unwrap();
    b.add_frames(&frames).unwrap();
    b.finish().unwrap()
}

fn localizer(method: Method) -> &'static Localizer {
    static SIFT: OnceLock<Localizer> = OnceLock::new();
    static CENSURE: OnceLock<Localizer> = OnceLock::new();
    let cell = match method {
        Method::SiftSift => &SIFT,
        Method::CensureSift => &CENSURE,
        other => panic!("no test localizer for {other}"),
    };
    cell.get_or_init(|| {
        Localizer::new(build_map(method), EstimateConfig { k: SMALL_MAP_K, ..Default::default() }).unwrap()
    })
}

/// Localizes `n` held-out frames at seeded poses in the mapped area; returns the successes
/// (within 1 cm / 2°) and the number of predictions.
fn held_out(method: Method, n: usize, any_yaw: bool, seed: u64) -> (usize, usize) {
    held_out_with(localizer(method), n, any_yaw, seed)
}

/// [`held_out`] against any localizer.
fn held_out_with(loc: &Localizer, n: usize, any_yaw: bool, seed: u64) -> (usize, usize) {
    let cal = PixelCalibration::paper();
    let method = loc.method();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut ok, mut predicted) = (0, 0);
    for i in 0..n {
        let x = 0.04 + rng.random::<f64>() * 0.06;
        let y = 0.035 + rng.random::<f64>() * 0.03;
        let yaw = if any_yaw {
            rng.random::<f64>() * std::f64::consts::TAU
        } else {
            (rng.random_range(0..2) as f64) * std::f64::consts::PI + (rng.random::<f64>() - 0.5) * 0.1
        };
        let truth = Pose2::new(nalgebra::Vector2::new(x, y), yaw);
        let img = floor().render(&cal, &truth, NOISE, 50_000 + i as u64);
        let p = loc.localize(RgbImageView::new(cal.width_px, cal.height_px, &img).unwrap(), i as u64);
        if let Some(pose) = p.world_from_camera {
            predicted += 1;
            let (dp, da) = pose_errors(&pose, &truth);
            eprintln!(
                "{method} {i}: err {:.2} mm {:.2}° ({} kps, {} matches, {} inliers)",
                dp * 1e3,
                da,
                p.keypoints,
                p.matches,
                p.inliers
            );
            if dp <= MAX_POSITION_ERROR_M && da <= MAX_ANGLE_ERROR_DEG {
                ok += 1;
            }
        } else {
            eprintln!("{method} {i}: {:?} ({} kps)", p.failure, p.keypoints);
        }
    }
    (ok, predicted)
}

#[test]
fn k_is_bounded() {
    for (k, ok) in [(0, false), (1, true), (MAX_K, true), (MAX_K + 1, false), (100_000_000, false)] {
        let config = EstimateConfig { k, ..EstimateConfig::default() };
        assert_eq!(config.validate().is_ok(), ok, "k = {k}");
    }
}

#[test]
fn sift_sift_localizes_held_out_frames_at_the_mapping_yaw() {
    let map = localizer(Method::SiftSift).map().unwrap();
    eprintln!("map: {:?}, {} keypoints", map.stats, map.keypoints.len());
    let (ok, predicted) = held_out(Method::SiftSift, 12, false, 77);
    eprintln!("sift-sift: {ok}/12 within 1 cm / 2°, {predicted} predictions");
    assert!(ok >= 10, "{ok}/12");
}

#[test]
fn censure_sift_localizes_held_out_frames_at_the_mapping_yaw() {
    let map = localizer(Method::CensureSift).map().unwrap();
    eprintln!("map: {:?}", map.stats);
    let (ok, predicted) = held_out(Method::CensureSift, 12, false, 78);
    eprintln!("censure-sift: {ok}/12 within 1 cm / 2°, {predicted} predictions");
    assert!(ok >= 10, "{ok}/12");
}

#[test]
fn frames_off_the_map_give_few_inliers_or_fail() {
    // Another floor entirely: nothing of it is in the map.
    let other = TestFloor::new(99, 0.14, 0.10);
    let cal = PixelCalibration::paper();
    let loc = localizer(Method::SiftSift);
    let mut inliers = Vec::new();
    for i in 0..8u64 {
        let truth = Pose2::new(nalgebra::Vector2::new(0.04 + 0.008 * i as f64, 0.05), 0.0);
        let img = other.render(&cal, &truth, NOISE, 70_000 + i);
        let p = loc.localize(RgbImageView::new(cal.width_px, cal.height_px, &img).unwrap(), i);
        eprintln!(
            "off-map {i}: {:?} {:?} ({} matches, {} inliers)",
            p.world_from_camera.map(|w| w.translation.vector),
            p.failure,
            p.matches,
            p.inliers
        );
        assert_eq!(p.failure.is_none(), p.world_from_camera.is_some());
        inliers.push(p.inliers);
    }
    let (ok, _) = held_out(Method::SiftSift, 4, false, 79);
    assert_eq!(ok, 4);
    let max_off = *inliers.iter().max().unwrap();
    eprintln!("off-map inliers: {inliers:?}");
    assert!(max_off < CONFIDENT_INLIERS, "an off-map frame got {max_off} inliers");
}

#[test]
fn an_empty_map_fails_every_frame_without_panicking() {
    let empty = MapBuilder::new(Method::SiftSift, PixelCalibration::paper(), MapConfig::default())
        .unwrap()
        .finish()
        .unwrap();
    let loc = Localizer::new(empty, EstimateConfig::default()).unwrap();
    let cal = PixelCalibration::paper();
    let img = floor().render(&cal, &Pose2::new(nalgebra::Vector2::new(0.05, 0.05), 0.3), NOISE, 1);
    let p = loc.localize(RgbImageView::new(cal.width_px, cal.height_px, &img).unwrap(), 0);
    assert_eq!(p.failure, Some(FailureReason::TooFewMatches { required: 3, actual: 0 }));
    assert!(p.keypoints > 0 && p.world_from_camera.is_none());
    let black = vec![0u8; img.len()];
    let p = loc.localize(RgbImageView::new(cal.width_px, cal.height_px, &black).unwrap(), 0);
    assert_eq!(p.failure, Some(FailureReason::NoKeypoints));
    assert!(Localizer::new(build_empty_with_bad_shape(), EstimateConfig::default()).is_err());
    assert!(EstimateConfig { k: 0, ..Default::default() }.validate().is_err());
}

/// Renders a frame of `floor` at `truth` (seeded noise) and localizes it with both.
fn both(
    a: &Localizer,
    b: &Localizer,
    floor: &TestFloor,
    truth: &Pose2,
    seed: u64,
) -> (Prediction, Prediction) {
    let cal = PixelCalibration::paper();
    let img = floor.render(&cal, truth, NOISE, seed);
    let view = RgbImageView::new(cal.width_px, cal.height_px, &img).unwrap();
    (a.localize(view, seed), b.localize(view, seed))
}

fn on_map_pose(i: u64) -> Pose2 {
    Pose2::new(nalgebra::Vector2::new(0.045 + 0.006 * i as f64, 0.04 + 0.003 * i as f64), 0.02 * i as f64)
}

#[test]
fn min_inliers_turns_low_inlier_poses_into_failures() {
    let base = localizer(Method::SiftSift);
    let config = EstimateConfig { k: SMALL_MAP_K, min_inliers: CONFIDENT_INLIERS, ..Default::default() };
    let strict = Localizer::new(base.map().unwrap().clone(), config).unwrap();
    // Off the map: every pose the paper's rule makes from few inliers becomes a failure.
    let other = TestFloor::new(99, 0.14, 0.10);
    let mut refused = 0;
    for i in 0..8u64 {
        let truth = Pose2::new(nalgebra::Vector2::new(0.04 + 0.008 * i as f64, 0.05), 0.0);
        let (p, q) = both(base, &strict, &other, &truth, 70_000 + i);
        if p.world_from_camera.is_some() && p.inliers < CONFIDENT_INLIERS {
            assert_eq!(
                q.failure,
                Some(FailureReason::TooFewInliers { required: CONFIDENT_INLIERS, actual: p.inliers })
            );
            assert!(q.world_from_camera.is_none());
            assert_eq!((q.inliers, q.matches, q.keypoints), (p.inliers, p.matches, p.keypoints));
            refused += 1;
        } else {
            assert_eq!(q.failure, p.failure);
        }
    }
    assert!(refused > 0, "no off-map frame got a low-inlier pose: the test checks nothing");
    // On the map: confident poses are kept unchanged, and the threshold is inclusive.
    for i in 0..4u64 {
        let (p, q) = both(base, &strict, floor(), &on_map_pose(i), 60_000 + i);
        assert!(p.inliers >= CONFIDENT_INLIERS, "frame {i}: {} inliers", p.inliers);
        assert_eq!(q.world_from_camera, p.world_from_camera);
        let at = |min_inliers| {
            let c = EstimateConfig { k: SMALL_MAP_K, min_inliers, ..Default::default() };
            Localizer::new(base.map().unwrap().clone(), c).unwrap()
        };
        if i == 0 {
            let (_, q) = both(base, &at(p.inliers), floor(), &on_map_pose(i), 60_000 + i);
            assert_eq!(q.world_from_camera, p.world_from_camera);
            let (_, q) = both(base, &at(p.inliers + 1), floor(), &on_map_pose(i), 60_000 + i);
            let want = FailureReason::TooFewInliers { required: p.inliers + 1, actual: p.inliers };
            assert_eq!(q.failure, Some(want));
        }
    }
}

#[test]
fn the_default_index_is_exact_on_small_maps_and_ivf_probing_every_list_agrees() {
    let base = localizer(Method::SiftSift);
    let n = base.map().unwrap().keypoints.len();
    assert!(n > 64 && n <= crate::geometry::AUTO_EXACT_MAX_ROWS, "{n}");
    assert_eq!(base.index_config(), IndexConfig::Exact);
    let ivf_config = IndexConfig::Ivf(crate::geometry::IvfParams::new(64, 64));
    let config = EstimateConfig { k: SMALL_MAP_K, index: ivf_config, ..Default::default() };
    let ivf = Localizer::new(base.map().unwrap().clone(), config).unwrap();
    assert_eq!(ivf.index_config(), ivf_config);
    for i in 0..3u64 {
        let (p, q) = both(base, &ivf, floor(), &on_map_pose(i), 61_000 + i);
        assert!(p.world_from_camera.is_some());
        assert_eq!(q.world_from_camera, p.world_from_camera);
        assert_eq!(
            (q.matches, q.inliers, &q.matched_in_world_m),
            (p.matches, p.inliers, &p.matched_in_world_m)
        );
    }
}

#[test]
fn config_serde_keeps_old_files_working_and_validates_the_index() {
    // A config written before `index` and `min_inliers` existed.
    let old: EstimateConfig = serde_json::from_str(r#"{"k": 1}"#).unwrap();
    assert_eq!(old, EstimateConfig { k: 1, ..Default::default() });
    assert_eq!(old.index, IndexConfig::Auto);
    assert_eq!(old.min_inliers, 0);
    let c = EstimateConfig {
        index: IndexConfig::Ivf(crate::geometry::IvfParams::new(100, 10)),
        min_inliers: 12,
        ..Default::default()
    };
    let text = serde_json::to_string(&c).unwrap();
    assert!(text.contains(r#""index":{"kind":"ivf","nlist":100,"nprobe":10"#), "{text}");
    assert_eq!(serde_json::from_str::<EstimateConfig>(&text).unwrap(), c);
    let bad = EstimateConfig {
        index: IndexConfig::Ivf(crate::geometry::IvfParams::new(10, 20)),
        ..Default::default()
    };
    match bad.validate() {
        Err(LocalizeError::InvalidParameter { field, .. }) => assert_eq!(field, "index.nprobe"),
        other => panic!("{other:?}"),
    }
    let map = localizer(Method::SiftSift).map().unwrap().clone();
    assert!(Localizer::new(map, bad).is_err());
}

fn build_empty_with_bad_shape() -> Map {
    let mut m = MapBuilder::new(Method::SiftSift, PixelCalibration::paper(), MapConfig::default())
        .unwrap()
        .finish()
        .unwrap();
    m.descriptors.data = vec![0.0; 5];
    m
}

#[test]
fn a_compact_map_localizes_the_held_out_frames_as_the_full_map() {
    use crate::geometry::IvfParams;
    use crate::map::CompactMap;
    let base = localizer(Method::SiftSift);
    let map = base.map().unwrap();
    let compact = |p: IvfParams| CompactMap::from_map(map, p).unwrap();
    let config = base.config().clone();
    // Every list probed: only the i8 codes differ from the full map's exact search.
    let loc =
        Localizer::with_compact(compact(IvfParams::new(8, 8)), config.clone(), base.extractor().clone())
            .unwrap();
    assert!(loc.map().is_none() && loc.compact_map().is_some());
    assert_eq!((loc.map_len(), loc.method()), (map.len(), Method::SiftSift));
    assert_eq!(
        loc.index_config(),
        IndexConfig::Ivf(IvfParams::new(8, 8).with_codes(crate::geometry::Codes::I8))
    );
    let (ok, predicted) = held_out_with(&loc, 12, false, 77);
    let (ok_full, _) = held_out(Method::SiftSift, 12, false, 77);
    eprintln!("compact sift-sift: {ok}/12 within 1 cm / 2° ({predicted} predictions), full map {ok_full}/12");
    assert!(ok + 1 >= ok_full, "{ok} against {ok_full}");
    // `[estimate] index` may change the probes only.
    let with = |index: IndexConfig| {
        let c = EstimateConfig { index, ..config.clone() };
        Localizer::with_compact(compact(IvfParams::new(8, 2)), c, base.extractor().clone())
    };
    assert_eq!(
        with(IndexConfig::Auto).unwrap().index_config(),
        IndexConfig::Ivf(IvfParams::new(8, 2).with_codes(crate::geometry::Codes::I8))
    );
    assert_eq!(
        with(IndexConfig::Exact).unwrap().index_config(),
        IndexConfig::Ivf(IvfParams::new(8, 8).with_codes(crate::geometry::Codes::I8))
    );
    assert_eq!(
        with(IndexConfig::Ivf(IvfParams::new(8, 5))).unwrap().index_config(),
        IndexConfig::Ivf(IvfParams::new(8, 5).with_codes(crate::geometry::Codes::I8))
    );
    match with(IndexConfig::Ivf(IvfParams::new(9, 5))) {
        Err(LocalizeError::InvalidParameter { field, reason }) => {
            assert_eq!(field, "index.nlist");
            assert!(reason.contains("nlist 8"), "{reason}");
        }
        other => panic!("{:?}", other.err()),
    }
    // Another method's extractor is refused, as for a full map.
    let censure = localizer(Method::CensureSift).extractor().clone();
    assert!(Localizer::with_compact(compact(IvfParams::new(8, 8)), config, censure).is_err());
}

#[test]
fn pose_voting_localizes_with_the_papers_k_where_the_mode_filter_needs_k_2() {
    // On this 14 × 10 cm floor the mode filter keeps all 20 neighbours of every keypoint (the
    // map is hardly larger than its radius), so the tests above use k = 2. Voting asks the
    // matches to agree on the camera's pose, which the wrong neighbours do not.
    let map = localizer(Method::SiftSift).map().unwrap().clone();
    let vote = EstimateConfig { filter: MatchFilter::Vote, ..Default::default() };
    assert_eq!(vote.k, PAPER_KNN_K);
    let loc = Localizer::new(map.clone(), vote).unwrap();
    let (ok, predicted) = held_out_with(&loc, 12, false, 77);
    eprintln!("sift-sift, vote, k = 20: {ok}/12 within 1 cm / 2°, {predicted} predictions");
    assert!(ok >= 10, "{ok}/12");
    let mode = Localizer::new(map, EstimateConfig::default()).unwrap();
    let (mode_ok, _) = held_out_with(&mode, 12, false, 77);
    eprintln!("sift-sift, mode, k = 20: {mode_ok}/12");
    assert!(ok > mode_ok, "voting {ok} against the mode filter's {mode_ok}");
}

#[test]
fn the_filter_is_named_in_files_only_when_it_is_not_the_papers() {
    let text = serde_json::to_string(&EstimateConfig::default()).unwrap();
    assert!(!text.contains("filter") && !text.contains("vote"), "{text}");
    let c = EstimateConfig { filter: MatchFilter::Vote, ..Default::default() };
    let text = serde_json::to_string(&c).unwrap();
    assert!(text.contains(r#""filter":"vote""#), "{text}");
    assert_eq!(serde_json::from_str::<EstimateConfig>(&text).unwrap(), c);
    let e = serde_json::from_str::<EstimateConfig>(r#"{"filter": "median"}"#).unwrap_err().to_string();
    assert!(e.contains("median") && e.contains("vote"), "{e}");
    let bad = EstimateConfig { vote: crate::geometry::VoteConfig { yaw_bins: 0, ..Default::default() }, ..c };
    match bad.validate() {
        Err(LocalizeError::InvalidParameter { field, .. }) => assert_eq!(field, "vote.yaw_bins"),
        other => panic!("{other:?}"),
    }
}

/// The rolling-shutter refit (not in the paper) is named in files only when on, checked, and
/// on frames without a shutter (these test frames are still) its two more unknowns cost little:
/// the pose stays within 0.02 mm and 0.2° of the rigid fit's error.
#[test]
fn the_rolling_shutter_refit_keeps_still_frames_where_they_are() {
    let text = serde_json::to_string(&EstimateConfig::default()).unwrap();
    assert!(!text.contains("rolling_shutter"), "{text}");
    let c = EstimateConfig { k: SMALL_MAP_K, rolling_shutter_line_s: 9.45e-6, ..Default::default() };
    let text = serde_json::to_string(&c).unwrap();
    assert!(text.contains(r#""rolling_shutter_line_s":9.45e-6"#), "{text}");
    assert_eq!(serde_json::from_str::<EstimateConfig>(&text).unwrap(), c);
    for bad in [-1e-6, 0.01, f64::NAN] {
        match (EstimateConfig { rolling_shutter_line_s: bad, ..Default::default() }).validate() {
            Err(LocalizeError::InvalidParameter { field, .. }) => assert_eq!(field, "rolling_shutter_line_s"),
            other => panic!("{bad}: {other:?}"),
        }
    }
    let base = localizer(Method::SiftSift);
    let refit = Localizer::new(base.map().unwrap().clone(), c).unwrap();
    let mut compared = 0;
    for i in 0..4u64 {
        let (p, q) = both(base, &refit, floor(), &on_map_pose(i), 80_000 + i);
        let (Some(a), Some(b)) = (p.world_from_camera, q.world_from_camera) else { continue };
        let truth = on_map_pose(i);
        let ((pa, aa), (pb, ab)) = (pose_errors(&a, &truth), pose_errors(&b, &truth));
        eprintln!(
            "frame {i}: rigid {:.4} mm {aa:.3}°, refit {:.4} mm {ab:.3}° ({} inliers)",
            pa * 1e3,
            pb * 1e3,
            p.inliers
        );
        assert!(pb < pa + 2e-5 && ab < aa + 0.2, "frame {i}: rigid {pa} m {aa}°, refit {pb} m {ab}°");
        assert_eq!((q.inliers, q.matches), (p.inliers, p.matches));
        compared += 1;
    }
    assert!(compared >= 3, "only {compared} frames localized");
}

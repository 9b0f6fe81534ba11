//! Position estimation (the paper): detect and describe the frame, k = 20 nearest map
//! descriptors per keypoint, the mode of the match positions, RANSAC Euclidean, refit.
//!
//! Every (frame keypoint, one of its k map neighbours) pair is a candidate match, so a frame
//! keypoint can match several map points: the mode filter keeps the candidates whose map
//! position lies near the densest map location, and RANSAC's consensus picks, among those,
//! the ones that agree on one rigid transform (a wrong neighbour of a keypoint whose right
//! neighbour is also kept is an outlier to that transform). Nothing forces one match per
//! keypoint, as in the paper.
//!
//! Two named options leave the paper's behaviour by default: [`EstimateConfig::index`] picks
//! the kNN index (exact on maps up to [`AUTO_EXACT_MAX_ROWS`](crate::geometry::AUTO_EXACT_MAX_ROWS)
//! rows, IVF above; the paper's own search is approximate too), and
//! [`EstimateConfig::min_inliers`] (off by default) refuses a refit with too few RANSAC inliers,
//! which is how off-map frames get their wrong poses.

use std::time::{Duration, Instant};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::calibration::Pose2;
use crate::error::{LocalizeError, Result};
pub use crate::failure::FailureReason;
use crate::geometry::{
    IndexConfig, KnnIndex, MapIndex, ModeConfig, PAPER_KNN_K, RansacConfig, mode_of_matches, ransac_euclidean,
};
use crate::map::Map;
use crate::method::Extractor;
use crate::types::{DescriptorSet, Keypoint, RgbImageView};

/// The largest `k` [`EstimateConfig::validate`] accepts: 50 times the paper's 20, and small
/// enough that the per-frame match buffers (keypoints × k) stay in megabytes.
pub const MAX_K: usize = 1000;

/// Position-estimation tunables (paper defaults).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimateConfig {
    /// Nearest map descriptors per frame keypoint, in [1, [`MAX_K`]]. Default 20.
    pub k: usize,
    /// Mode filter. Default [`ModeConfig::default`] (radius: the footprint diagonal).
    pub mode: ModeConfig,
    /// RANSAC. Default [`RansacConfig::default`] (3 samples, 0.002 m, 100 trials).
    pub ransac: RansacConfig,
    /// The kNN index over the map's descriptors. Default [`IndexConfig::Auto`]: exact up to
    /// [`AUTO_EXACT_MAX_ROWS`](crate::geometry::AUTO_EXACT_MAX_ROWS) map keypoints (so small
    /// maps give exactly the results of exact search), IVF above.
    pub index: IndexConfig,
    /// The fewest RANSAC inliers a prediction needs; a refit on fewer fails with
    /// [`FailureReason::TooFewInliers`]. Default 0: off, the paper's behaviour (RANSAC's best
    /// model can have fewer inliers than its 3-point sample). Not in the paper: frames off the
    /// map still get a pose from a handful of chance inliers, and a threshold above that count
    /// turns those wrong poses into failures (the tests use 15; frames on a map get 50 or more).
    pub min_inliers: usize,
}

impl Default for EstimateConfig {
    fn default() -> Self {
        Self {
            k: PAPER_KNN_K,
            mode: ModeConfig::default(),
            ransac: RansacConfig::default(),
            index: IndexConfig::default(),
            min_inliers: 0,
        }
    }
}

impl EstimateConfig {
    /// Checks the ranges; errors name `k`, `mode.<field>`, `ransac.<field>` or
    /// `index.<field>`.
    pub fn validate(&self) -> Result<()> {
        if self.k == 0 {
            return Err(LocalizeError::invalid("k", "must be at least 1"));
        }
        if self.k > MAX_K {
            return Err(LocalizeError::invalid("k", format!("{} is above the largest k, {MAX_K}", self.k)));
        }
        self.mode.validate()?;
        self.ransac.validate()?;
        self.index.validate()
    }
}

/// Time spent per stage on one frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageTiming {
    /// Detection and description.
    pub extract: Duration,
    /// k-nearest-neighbour search.
    pub knn: Duration,
    /// Mode filter and RANSAC.
    pub ransac: Duration,
}

impl StageTiming {
    /// All stages together.
    pub fn total(&self) -> Duration {
        self.extract + self.knn + self.ransac
    }
}

/// The result of localizing one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Prediction {
    /// `world_from_camera`, when a prediction is made.
    pub world_from_camera: Option<Pose2>,
    /// Keypoints found in the frame.
    pub keypoints: usize,
    /// Matches kept by the mode filter.
    pub matches: usize,
    /// RANSAC inliers.
    pub inliers: usize,
    /// Why there is no prediction.
    pub failure: Option<FailureReason>,
    /// Per-stage time.
    pub timing: StageTiming,
    /// World positions of the map keypoints of the matches kept by the mode filter (the
    /// "queried matches" of the paper's Figure 7).
    pub matched_in_world_m: Vec<[f64; 2]>,
}

impl Prediction {
    fn failed(keypoints: usize, matches: usize, failure: FailureReason, timing: StageTiming) -> Self {
        Self {
            world_from_camera: None,
            keypoints,
            matches,
            inliers: 0,
            failure: Some(failure),
            timing,
            matched_in_world_m: Vec::new(),
        }
    }
}

/// Localizes single frames against a map, with no prior.
pub struct Localizer {
    map: Map,
    config: EstimateConfig,
    extractor: Extractor,
    index: MapIndex,
}

impl Localizer {
    /// A localizer over `map` (builds the kNN index that `config.index` chooses for the map's
    /// size; see [`IndexConfig::resolve`]). Errors: an invalid `config`, a map whose
    /// descriptors do not match its keypoints or its method's descriptor kind, or an invalid
    /// calibration. An empty map is accepted: every frame then fails with
    /// [`FailureReason::TooFewMatches`] (or [`FailureReason::NoKeypoints`]).
    pub fn new(map: Map, config: EstimateConfig) -> Result<Self> {
        let extractor = map.method.extractor(&map.calibration)?;
        Self::with_extractor(map, config, extractor)
    }

    /// [`Localizer::new`] with an extractor whose models are already loaded (e.g. with
    /// [`crate::ExtractorOptions`] of one's own). Errors as [`Localizer::new`], and: the
    /// extractor's method is not the map's, or its model files differ from those the map was
    /// built with (their SHA-256s are compared: a retrained model needs a new map).
    pub fn with_extractor(map: Map, config: EstimateConfig, extractor: Extractor) -> Result<Self> {
        if extractor.method() != map.method {
            return Err(LocalizeError::invalid(
                "extractor.method",
                format!("the map was built with `{}`, the extractor is `{}`", map.method, extractor.method()),
            ));
        }
        let models = extractor.models();
        if models != map.models {
            let list = |m: &[crate::method::ModelStamp]| {
                m.iter()
                    .map(|s| format!("{} {}", s.name, &s.sha256[..s.sha256.len().min(12)]))
                    .collect::<Vec<_>>()
                    .join(", ")
            };
            return Err(LocalizeError::invalid(
                "map.models",
                format!(
                    "the map was built with the models [{}], these are [{}]: rebuild the map with these models",
                    list(&map.models),
                    list(&models)
                ),
            ));
        }
        config.validate()?;
        map.calibration.validate()?;
        let kind = map.method.descriptor_kind();
        if map.descriptors.kind != kind {
            return Err(LocalizeError::invalid(
                "map.descriptors.kind",
                format!("{:?} does not belong to method `{}`", map.descriptors.kind, map.method),
            ));
        }
        let n = map.keypoints.len();
        if map.descriptors.data.len() != n * kind.dim() {
            return Err(LocalizeError::shape(
                "map.descriptors.data.len",
                n * kind.dim(),
                map.descriptors.data.len(),
            ));
        }
        let index = config.index.build(&map.descriptors.data, kind.dim())?;
        Ok(Self { extractor, map, config, index })
    }

    /// The map.
    pub fn map(&self) -> &Map {
        &self.map
    }

    /// The extractor (its models loaded), e.g. for [`crate::Extractor::extract_many`].
    pub fn extractor(&self) -> &Extractor {
        &self.extractor
    }

    /// The settings.
    pub fn config(&self) -> &EstimateConfig {
        &self.config
    }

    /// The kNN index over the map's descriptors ([`MapIndex::config`] tells which was built).
    pub fn index(&self) -> &MapIndex {
        &self.index
    }

    /// Localizes one corrected frame. `seed` seeds this frame's RANSAC stream
    /// (`ChaCha8Rng::seed_from_u64(seed)`), so any frame can be reproduced alone.
    ///
    /// Steps: extract; k nearest map descriptors of every frame keypoint; every (keypoint,
    /// neighbour) pair is a candidate match from the keypoint's camera-frame position (the
    /// map's calibration) to the neighbour's world position; keep the candidates near the mode
    /// of the world positions; RANSAC Euclidean on them and a least-squares refit on the
    /// inliers; with [`EstimateConfig::min_inliers`] set, a refit on fewer inliers fails. The
    /// frame should have the map calibration's size; it is not checked.
    ///
    /// A frame whose extraction fails (a model that fails to run) gets no prediction, with
    /// [`FailureReason::ExtractionFailed`]; [`Localizer::try_localize`] returns the error
    /// instead.
    pub fn localize(&self, image: RgbImageView<'_>, seed: u64) -> Prediction {
        let t0 = Instant::now();
        self.try_localize(image, seed).unwrap_or_else(|e| {
            let timing = StageTiming { extract: t0.elapsed(), ..StageTiming::default() };
            Prediction::failed(0, 0, FailureReason::ExtractionFailed { reason: e.to_string() }, timing)
        })
    }

    /// [`Localizer::localize`], with extraction errors returned.
    pub fn try_localize(&self, image: RgbImageView<'_>, seed: u64) -> Result<Prediction> {
        let t0 = Instant::now();
        let (kps, desc) = self.extractor.extract(image)?;
        Ok(self.localize_features(&kps, &desc, t0.elapsed(), seed))
    }

    /// The estimation steps of [`Localizer::localize`] on a frame's keypoints and descriptors
    /// already extracted by this localizer's method and models (e.g. by
    /// [`crate::Extractor::extract_many`], which serves several maps from one pass);
    /// `extract_time` is recorded as the extraction stage. Descriptors of another kind or
    /// length than the map's give no prediction ([`FailureReason::TooFewMatches`]).
    pub fn localize_features(
        &self,
        kps: &[Keypoint],
        desc: &DescriptorSet,
        extract_time: Duration,
        seed: u64,
    ) -> Prediction {
        let mut timing = StageTiming { extract: extract_time, ..StageTiming::default() };
        if kps.is_empty() {
            return Prediction::failed(0, 0, FailureReason::NoKeypoints, timing);
        }
        let required = self.config.ransac.min_samples;
        let t1 = Instant::now();
        // Descriptors of another kind than the map's match nothing (the search refuses a
        // length that is not a multiple of the map's dimension).
        let neighbours = if desc.kind == self.map.descriptors.kind {
            self.index.search(&desc.data, self.config.k).unwrap_or_default()
        } else {
            Vec::new()
        };
        timing.knn = t1.elapsed();
        let t2 = Instant::now();
        let cal = &self.map.calibration;
        let mut in_camera = Vec::with_capacity(kps.len() * self.config.k);
        let mut in_world = Vec::with_capacity(kps.len() * self.config.k);
        for (kp, list) in kps.iter().zip(&neighbours) {
            let c = cal.pixel_to_camera([kp.x_px as f64, kp.y_px as f64]);
            for &(j, _) in list {
                in_camera.push(c);
                in_world.push(self.map.keypoints[j as usize].position_in_world_m);
            }
        }
        let kept = match mode_of_matches(&in_world, &self.config.mode) {
            Ok(Some(m)) => m.kept,
            _ => Vec::new(),
        };
        if kept.len() < required {
            timing.ransac = t2.elapsed();
            let failure = FailureReason::TooFewMatches { required, actual: kept.len() };
            return Prediction::failed(kps.len(), kept.len(), failure, timing);
        }
        let src: Vec<[f64; 2]> = kept.iter().map(|&i| in_camera[i]).collect();
        let dst: Vec<[f64; 2]> = kept.iter().map(|&i| in_world[i]).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let fit = ransac_euclidean(&src, &dst, &self.config.ransac, &mut rng);
        timing.ransac = t2.elapsed();
        match fit {
            Ok(Some(fit)) if fit.inlier_count < self.config.min_inliers => {
                let failure = FailureReason::TooFewInliers {
                    required: self.config.min_inliers,
                    actual: fit.inlier_count,
                };
                Prediction {
                    inliers: fit.inlier_count,
                    matched_in_world_m: dst,
                    ..Prediction::failed(kps.len(), kept.len(), failure, timing)
                }
            }
            Ok(Some(fit)) => Prediction {
                world_from_camera: Some(fit.world_from_camera),
                keypoints: kps.len(),
                matches: kept.len(),
                inliers: fit.inlier_count,
                failure: None,
                timing,
                matched_in_world_m: dst,
            },
            // The config was validated and the count checked, so an error cannot occur here;
            // treat it as a failed RANSAC rather than panic.
            Ok(None) | Err(_) => Prediction {
                matched_in_world_m: dst,
                ..Prediction::failed(kps.len(), kept.len(), FailureReason::RansacFailed, timing)
            },
        }
    }
}

#[cfg(test)]
mod tests {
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
            Localizer::new(build_map(method), EstimateConfig { k: SMALL_MAP_K, ..Default::default() })
                .unwrap()
        })
    }

    /// Localizes `n` held-out frames at seeded poses in the mapped area; returns the successes
    /// (within 1 cm / 2°) and the number of predictions.
    fn held_out(method: Method, n: usize, any_yaw: bool, seed: u64) -> (usize, usize) {
        let cal = PixelCalibration::paper();
        let loc = localizer(method);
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
        let map = localizer(Method::SiftSift).map();
        eprintln!("map: {:?}, {} keypoints", map.stats, map.keypoints.len());
        let (ok, predicted) = held_out(Method::SiftSift, 12, false, 77);
        eprintln!("sift-sift: {ok}/12 within 1 cm / 2°, {predicted} predictions");
        assert!(ok >= 10, "{ok}/12");
    }

    #[test]
    fn censure_sift_localizes_held_out_frames_at_the_mapping_yaw() {
        let map = localizer(Method::CensureSift).map();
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
        let strict = Localizer::new(base.map().clone(), config).unwrap();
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
                Localizer::new(base.map().clone(), c).unwrap()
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
        let n = base.map().keypoints.len();
        assert!(n > 64 && n <= crate::geometry::AUTO_EXACT_MAX_ROWS, "{n}");
        assert_eq!(base.index().config(), IndexConfig::Exact);
        let ivf_config = IndexConfig::Ivf(crate::geometry::IvfParams::new(64, 64));
        let config = EstimateConfig { k: SMALL_MAP_K, index: ivf_config, ..Default::default() };
        let ivf = Localizer::new(base.map().clone(), config).unwrap();
        assert_eq!(ivf.index().config(), ivf_config);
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
        let map = localizer(Method::SiftSift).map().clone();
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
}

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
//! Three named options leave the paper's behaviour by default: [`EstimateConfig::index`] picks
//! the kNN index (exact on maps up to [`AUTO_EXACT_MAX_ROWS`](crate::geometry::AUTO_EXACT_MAX_ROWS)
//! rows, IVF above; the paper's own search is approximate too),
//! [`EstimateConfig::min_inliers`] (off by default) refuses a refit with too few RANSAC inliers,
//! which is how off-map frames get their wrong poses, and [`EstimateConfig::filter`] (`mode`
//! by default) can replace the mode filter by pose voting ([`crate::geometry::vote_matches`]):
//! the matches that agree on one camera pose, not merely on one map neighbourhood.

use std::time::{Duration, Instant};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

mod store;

use crate::calibration::{PixelCalibration, Pose2};
use crate::error::{LocalizeError, Result};
pub use crate::failure::FailureReason;
use crate::geometry::{
    IndexConfig, ModeConfig, PAPER_KNN_K, RansacConfig, VoteConfig, mode_of_matches, ransac_euclidean,
    refit_rolling_shutter, vote_matches,
};
use crate::map::{AnyMap, CompactMap, Map};
use crate::method::{Extractor, Method, ModelStamp};
use crate::types::{DescriptorSet, Keypoint, RgbImageView};
use store::MapStore;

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
    /// Which matches go to RANSAC: `"mode"` (the default, the paper's mode filter) or
    /// `"vote"` (pose voting, [`crate::geometry::vote_matches`]; not in the paper).
    #[serde(skip_serializing_if = "MatchFilter::is_mode")]
    pub filter: MatchFilter,
    /// Pose-voting settings, with `filter = "vote"`. Default [`VoteConfig::default`] (72 yaw
    /// bins, 2 mm cells).
    #[serde(skip_serializing_if = "VoteConfig::is_default")]
    pub vote: VoteConfig,
    /// The camera's rolling-shutter line time, seconds (row `r` is read `r · line` after row 0).
    /// Default 0: the paper's rigid fit. Above 0, RANSAC's inliers are refitted with the robot's
    /// velocity over the readout ([`crate::geometry::refit_rolling_shutter`]; not in the paper),
    /// and the pose is that of the principal point's row: the rigid fit takes the readout's
    /// shear for about 0.6° of yaw at 0.3 m/s. koala's simulated camera has 9.45 µs.
    #[serde(skip_serializing_if = "is_zero")]
    pub rolling_shutter_line_s: f64,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

/// The largest rolling-shutter line time [`EstimateConfig::validate`] accepts, seconds.
pub const MAX_ROLLING_SHUTTER_LINE_S: f64 = 1e-3;

/// How the candidate matches are filtered before RANSAC.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum MatchFilter {
    /// The paper's: the matches whose map points lie around the densest map location.
    #[default]
    Mode,
    /// The matches that vote for the most-voted camera pose.
    Vote,
}

impl MatchFilter {
    fn is_mode(&self) -> bool {
        *self == Self::Mode
    }

    /// `"mode"` or `"vote"`.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Mode => "mode",
            Self::Vote => "vote",
        }
    }
}

impl Default for EstimateConfig {
    fn default() -> Self {
        Self {
            k: PAPER_KNN_K,
            mode: ModeConfig::default(),
            ransac: RansacConfig::default(),
            index: IndexConfig::default(),
            min_inliers: 0,
            filter: MatchFilter::Mode,
            vote: VoteConfig::default(),
            rolling_shutter_line_s: 0.0,
        }
    }
}

impl EstimateConfig {
    /// Checks the ranges; errors name `k`, `rolling_shutter_line_s`, `mode.<field>`,
    /// `vote.<field>`, `ransac.<field>` or `index.<field>`.
    pub fn validate(&self) -> Result<()> {
        let line = self.rolling_shutter_line_s;
        if !(line.is_finite() && (0.0..=MAX_ROLLING_SHUTTER_LINE_S).contains(&line)) {
            return Err(LocalizeError::invalid(
                "rolling_shutter_line_s",
                format!("{line} s is outside [0, {MAX_ROLLING_SHUTTER_LINE_S}] (0: the paper's rigid fit)"),
            ));
        }
        if self.k == 0 {
            return Err(LocalizeError::invalid("k", "must be at least 1"));
        }
        if self.k > MAX_K {
            return Err(LocalizeError::invalid("k", format!("{} is above the largest k, {MAX_K}", self.k)));
        }
        self.mode.validate()?;
        self.vote.validate()?;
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
    /// Which of [`Self::matched_in_world_m`] RANSAC kept as inliers (empty when RANSAC did not
    /// run or found no fit).
    pub inlier_mask: Vec<bool>,
    /// The frame's keypoints in the camera floor frame, metres (place them in the world with
    /// [`Self::world_from_camera`] or a true pose).
    pub keypoints_in_camera_m: Vec<[f64; 2]>,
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
            inlier_mask: Vec::new(),
            keypoints_in_camera_m: Vec::new(),
        }
    }
}

/// Localizes single frames against a map, with no prior.
pub struct Localizer {
    store: MapStore,
    config: EstimateConfig,
    extractor: Extractor,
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
        check_extractor(map.method, &map.models, &extractor)?;
        config.validate()?;
        map.calibration.validate()?;
        let store = MapStore::full(map, &config.index)?;
        Ok(Self { store, config, extractor })
    }

    /// A localizer over a compact map, searching the index stored in it (`config.index` may
    /// change only its probes; see [`CompactMap`]). Errors as [`Localizer::with_extractor`],
    /// and `index.nlist` for an `ivf` setting with another `nlist` than the stored one.
    pub fn with_compact(map: CompactMap, config: EstimateConfig, extractor: Extractor) -> Result<Self> {
        check_extractor(map.method, &map.models, &extractor)?;
        config.validate()?;
        map.calibration.validate()?;
        let store = MapStore::compact(map, &config.index)?;
        Ok(Self { store, config, extractor })
    }

    /// [`Localizer::with_extractor`] or [`Localizer::with_compact`], by the map's format.
    pub fn with_any(map: AnyMap, config: EstimateConfig, extractor: Extractor) -> Result<Self> {
        match map {
            AnyMap::Full(m) => Self::with_extractor(*m, config, extractor),
            AnyMap::Compact(m) => Self::with_compact(*m, config, extractor),
        }
    }

    /// The full map, `None` for a compact one ([`Localizer::compact_map`]).
    pub fn map(&self) -> Option<&Map> {
        match &self.store {
            MapStore::Full { map, .. } => Some(map),
            MapStore::Compact { .. } => None,
        }
    }

    /// The compact map, `None` for a full one ([`Localizer::map`]).
    pub fn compact_map(&self) -> Option<&CompactMap> {
        match &self.store {
            MapStore::Compact { map, .. } => Some(map),
            MapStore::Full { .. } => None,
        }
    }

    /// The map's method.
    pub fn method(&self) -> Method {
        self.store.method()
    }

    /// The calibration of the map's images.
    pub fn calibration(&self) -> &PixelCalibration {
        self.store.calibration()
    }

    /// Map keypoints.
    pub fn map_len(&self) -> usize {
        self.store.len()
    }

    /// The extractor (its models loaded), e.g. for [`crate::Extractor::extract_many`].
    pub fn extractor(&self) -> &Extractor {
        &self.extractor
    }

    /// The settings.
    pub fn config(&self) -> &EstimateConfig {
        &self.config
    }

    /// The kNN index searched: `Exact`, or `Ivf` with the lists probed (for a compact map,
    /// its stored index with the probes used).
    pub fn index_config(&self) -> IndexConfig {
        self.store.index_config()
    }

    /// Localizes one corrected frame. `seed` seeds this frame's RANSAC stream
    /// (`ChaCha8Rng::seed_from_u64(seed)`), so any frame can be reproduced alone.
    ///
    /// Steps: extract; k nearest map descriptors of every frame keypoint; every (keypoint,
    /// neighbour) pair is a candidate match from the keypoint's camera-frame position (the
    /// map's calibration) to the neighbour's world position; keep the candidates near the mode
    /// of the world positions (or, with `filter = "vote"`, those voting for the most-voted
    /// pose); RANSAC Euclidean on them and a least-squares refit on the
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
        let neighbours = if desc.kind == self.store.descriptor_kind() {
            self.store.search(&desc.data, self.config.k).unwrap_or_default()
        } else {
            Vec::new()
        };
        timing.knn = t1.elapsed();
        let t2 = Instant::now();
        let cal = self.store.calibration();
        let kp_cam: Vec<[f64; 2]> =
            kps.iter().map(|kp| cal.pixel_to_camera([kp.x_px as f64, kp.y_px as f64])).collect();
        let mut in_camera = Vec::with_capacity(kps.len() * self.config.k);
        let mut in_world = Vec::with_capacity(kps.len() * self.config.k);
        for (&c, list) in kp_cam.iter().zip(&neighbours) {
            for &(j, _) in list {
                in_camera.push(c);
                in_world.push(self.store.position(j as usize));
            }
        }
        let kept = match self.config.filter {
            MatchFilter::Mode => match mode_of_matches(&in_world, &self.config.mode) {
                Ok(Some(m)) => m.kept,
                _ => Vec::new(),
            },
            MatchFilter::Vote => match vote_matches(&in_camera, &in_world, &self.config.vote) {
                Ok(Some(v)) => v.kept,
                _ => Vec::new(),
            },
        };
        if kept.len() < required {
            timing.ransac = t2.elapsed();
            let failure = FailureReason::TooFewMatches { required, actual: kept.len() };
            return Prediction {
                keypoints_in_camera_m: kp_cam,
                ..Prediction::failed(kps.len(), kept.len(), failure, timing)
            };
        }
        let src: Vec<[f64; 2]> = kept.iter().map(|&i| in_camera[i]).collect();
        let dst: Vec<[f64; 2]> = kept.iter().map(|&i| in_world[i]).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut fit = ransac_euclidean(&src, &dst, &self.config.ransac, &mut rng);
        let line_s = self.config.rolling_shutter_line_s;
        if let (true, Ok(Some(f))) = (line_s > 0.0, fit.as_mut()) {
            // The inliers refitted with the velocity over the readout; the rigid pose stays
            // where the rows cannot tell the velocity apart. A point's read time is its row's,
            // relative to the principal point's row.
            let (cam, world): (Vec<_>, Vec<_>) = src
                .iter()
                .zip(&dst)
                .zip(&f.inliers)
                .filter(|(_, inl)| **inl)
                .map(|(p, _)| (*p.0, *p.1))
                .unzip();
            let rows: Vec<f64> =
                cam.iter().map(|&c| (cal.camera_to_pixel(c)[1] - cal.cy_px) * line_s).collect();
            if let Some((pose, _)) = refit_rolling_shutter(&cam, &world, &rows, &f.world_from_camera) {
                f.world_from_camera = pose;
            }
        }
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
                    inlier_mask: fit.inliers,
                    keypoints_in_camera_m: kp_cam,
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
                inlier_mask: fit.inliers,
                keypoints_in_camera_m: kp_cam,
            },
            // The config was validated and the count checked, so an error cannot occur here;
            // treat it as a failed RANSAC rather than panic.
            Ok(None) | Err(_) => Prediction {
                matched_in_world_m: dst,
                keypoints_in_camera_m: kp_cam,
                ..Prediction::failed(kps.len(), kept.len(), FailureReason::RansacFailed, timing)
            },
        }
    }
}

/// The extractor must run the map's method with the map's models (SHA-256s compared).
fn check_extractor(method: Method, map_models: &[ModelStamp], extractor: &Extractor) -> Result<()> {
    if extractor.method() != method {
        return Err(LocalizeError::invalid(
            "extractor.method",
            format!("the map was built with `{method}`, the extractor is `{}`", extractor.method()),
        ));
    }
    let models = extractor.models();
    if models != map_models {
        let list = |m: &[ModelStamp]| {
            m.iter()
                .map(|s| format!("{} {}", s.name, &s.sha256[..s.sha256.len().min(12)]))
                .collect::<Vec<_>>()
                .join(", ")
        };
        return Err(LocalizeError::invalid(
            "map.models",
            format!(
                "the map was built with the models [{}], these are [{}]: rebuild the map with these models",
                list(map_models),
                list(&models)
            ),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests;

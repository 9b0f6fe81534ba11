//! Position estimation (the paper): detect and describe the frame, k = 20 nearest map
//! descriptors per keypoint, the mode of the match positions, RANSAC Euclidean, refit.
//!
//! CONTRACT (lead's skeleton; the map engineer fills in the bodies and may add items).

use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::calibration::Pose2;
use crate::error::Result;
use crate::geometry::{ModeConfig, RansacConfig};
use crate::map::Map;
use crate::types::RgbImageView;

/// Position-estimation tunables (paper defaults).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimateConfig {
    /// Nearest map descriptors per frame keypoint. Default 20.
    pub k: usize,
    /// Mode filter.
    pub mode: ModeConfig,
    /// RANSAC.
    pub ransac: RansacConfig,
}

impl Default for EstimateConfig {
    fn default() -> Self {
        Self { k: 20, mode: ModeConfig::default(), ransac: RansacConfig::default() }
    }
}

/// Why a frame got no prediction.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FailureReason {
    /// The detector found no keypoints.
    NoKeypoints,
    /// Fewer filtered matches than RANSAC's minimal sample.
    TooFewMatches {
        /// Needed.
        required: usize,
        /// Found.
        actual: usize,
    },
    /// RANSAC found no model.
    RansacFailed,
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
}

/// Localizes single frames against a map, with no prior.
pub struct Localizer {}

impl Localizer {
    /// A localizer over `map` (builds its kNN index).
    pub fn new(_map: Map, _config: EstimateConfig) -> Result<Self> {
        unimplemented!()
    }

    /// The map.
    pub fn map(&self) -> &Map {
        unimplemented!()
    }

    /// Localizes one corrected frame. `seed` seeds this frame's RANSAC stream, so any frame
    /// can be reproduced alone.
    pub fn localize(&self, _image: RgbImageView<'_>, _seed: u64) -> Prediction {
        unimplemented!()
    }
}

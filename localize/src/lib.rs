//! koala-localize: the KOALA localization framework.
//!
//! This crate works on images, calibrations and poses only. It never depends on the simulator,
//! so that it runs on a robot with real images. Its main types are [`Pose2`] and
//! [`PixelCalibration`].
//!
//! ```
//! use koala_localize::PixelCalibration;
//!
//! let cal = PixelCalibration::paper();
//! let p = cal.pixel_to_camera([cal.cx_px, cal.cy_px]);
//! assert!(p[0].abs() < 1e-12 && p[1].abs() < 1e-12);
//! ```
#![deny(missing_docs)]

mod calibration;
mod error;
mod estimate;
mod failure;
mod gray;
mod learned;
mod map;
mod mapped;
mod method;
mod simd;
mod types;

pub mod censure;
pub mod geometry;
pub mod model;
pub mod seg;
pub mod sift;

pub use calibration::{PixelCalibration, Pose2};
pub use error::LocalizeError;
pub use estimate::{EstimateConfig, FailureReason, Localizer, MAX_K, MatchFilter, Prediction, StageTiming};
pub use learned::{SIM_DIM, SegDetector, SimDescriber};
pub use map::{
    AnyMap, BatchFn, COMPACT_MAP_FILE_VERSION, COMPACT_MIN_NPROBE, COMPACT_NPROBE_DIVISOR, CompactMap,
    KeypointBatches, MAP_FILE_MAGIC, MAP_FILE_VERSION, Map, MapBuilder, MapConfig, MapFrame, MapInfo,
    MapKeypoint, MapPart, MapSource, MapStats, StreamedMap, compact_ivf_params, compact_nprobe,
    write_streamed,
};
pub use method::{Extraction, Extractor, ExtractorOptions, Features, MODELS_DIR_ENV, Method, ModelStamp};
pub use simd::{
    BASELINE_ENV as NATIVE_SIMD_ENV, baseline_requested as baseline_simd_requested,
    force_baseline as force_baseline_simd,
};
pub use types::{Describer, DescriptorKind, DescriptorSet, Detector, Keypoint, RgbImageView};

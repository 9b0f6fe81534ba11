//! The localization half of the runner: build a map from mapping frames, localize evaluation
//! frames against it, and evaluate the predictions with the paper's metrics.
//!
//! Two front ends share one code path: datasets on disk (MCAP or folder, koala's or imported:
//! `koala map`, `koala localize`, `koala eval`), and a scenario streamed from the simulator in
//! memory with no dataset on disk (`koala run`). Both are a `RunSource` (`source.rs`), and
//! there is one loop for building maps (`mapping.rs`) and one for localizing
//! (`localizing.rs`); `run.rs` joins them into whole experiments, `report.rs` evaluates, and
//! `plots.rs` draws. Frames are processed in batches in parallel; every result is a pure
//! function of its frame and seed, so reports do not depend on the thread count.

use std::path::Path;

use koala_localize::{LocalizeError, PixelCalibration};
use koala_synth::Calibration;

use crate::error::ScenarioError;

pub mod checkpoint;
mod localizing;
mod mapping;
mod plots;
mod report;
mod run;
mod shards;
mod source;
#[cfg(test)]
mod tests;

pub use localizing::{
    TruthRow, localize_datasets, localize_datasets_many, stored_estimate, truth_from_datasets,
};
pub(crate) use mapping::recorded_poses;
pub use mapping::{MapOptions, build_map_from_datasets, build_maps_from_datasets};
pub use plots::{footprint, plot_run};
pub use report::{MapSummary, MetricsRow, Report, evaluate};
pub use run::{
    FrameSource, RunOutput, evaluate_scenario, run_scenario, run_scenario_many, scenario_localizers,
};
pub use shards::{ShardSummary, build_shard, merge_shards, part_path};

pub use crate::predictions::{PREDICTIONS_HEADER, PredictionRow, read_predictions, write_predictions};

/// Frames decoded, rendered or localized at once (bounds memory).
const BATCH_FRAMES: usize = 48;

/// The localizer's calibration of a dataset's images.
pub fn pixel_calibration(cal: &Calibration) -> PixelCalibration {
    PixelCalibration {
        width_px: cal.width_px,
        height_px: cal.height_px,
        cx_px: cal.cx_px,
        cy_px: cal.cy_px,
        m_per_px_x: cal.m_per_px_x,
        m_per_px_y: cal.m_per_px_y,
    }
}

pub(crate) fn localize_err(context: &str, e: LocalizeError) -> ScenarioError {
    ScenarioError::Localize { context: context.to_owned(), source: e }
}

/// An error about a run's frames, naming where they come from (a dataset, or a scenario's run).
fn run_error(origin: &Path, reason: &str) -> ScenarioError {
    ScenarioError::Run { origin: origin.to_owned(), reason: reason.to_owned() }
}

/// Progress of the localization pipeline, for progress bars.
#[derive(Clone, Copy, Debug)]
pub enum Stage<'a> {
    /// A stage over `total` frames of `run` starts.
    Started {
        /// What is being done: `map`, `localize`.
        what: &'a str,
        /// The run.
        run: &'a str,
        /// Frames in it.
        total: u64,
    },
    /// `done` frames of the current stage are finished.
    Advanced {
        /// Frames done.
        done: u64,
    },
    /// Frames of a mapping run have no recorded pose, so they cannot be placed in the map and
    /// are left out.
    Unposed {
        /// The run.
        run: &'a str,
        /// How many frames are left out.
        frames: u64,
    },
    /// Outlier removal on a mapping run's recorded poses is done: of its posed `frames`,
    /// `position` and `heading` are left out of the map as outliers.
    Outliers {
        /// The run.
        run: &'a str,
        /// The test used.
        method: koala_localize::geometry::OutlierMethod,
        /// Frames with a recorded pose.
        frames: u64,
        /// Left out for their position (off the local motion, or far from their window's mean).
        position: u64,
        /// Left out for their heading (off the local motion).
        heading: u64,
    },
    /// What a whole run (`koala run`) holds, before any work: its runs, how many of them are
    /// read back from checkpoints, and about how many frames are left to extract.
    Plan {
        /// Mapping and evaluation runs.
        runs: u64,
        /// Of them, checkpointed already.
        resumed: u64,
        /// Frames left to extract in the others (mapping frames before outlier removal).
        frames: u64,
    },
    /// A run's work is read back from its checkpoint instead of computed.
    Resumed {
        /// What was done: `map`, `localize`.
        what: &'a str,
        /// The run.
        run: &'a str,
        /// Frames it holds.
        frames: u64,
    },
    /// The map is clustered and indexed.
    Clustering,
}

//! The arguments of `koala train`.

use std::path::PathBuf;

use clap::{Args, Subcommand, ValueEnum};

use super::parsers::SimFrom;
use super::parsers::job_count;

/// `koala train …`.
#[derive(Debug, Subcommand)]
pub enum TrainCommand {
    /// Train the SEG segmentation network on frames and their exact class masks.
    Seg(TrainSegArgs),
    /// Train a SIM descriptor on clustered (or oracle-labelled) keypoint patches.
    Sim(TrainSimArgs),
    /// Export training data only (for a trainer of your own): `koala train export seg|sim`.
    #[command(subcommand)]
    Export(TrainExportCommand),
}

/// Where training frames come from, and where the work goes.
#[derive(Debug, Args)]
pub struct TrainSource {
    /// Scenario to synthesise the training frames from (built-in name or TOML path); its
    /// datasets are written once under the work folder and reused.
    #[arg(long, default_value = "train-small")]
    pub scenario: String,
    /// Use these datasets (MCAP files or folders, with class masks) instead of a scenario.
    #[arg(long, num_args = 1..)]
    pub dataset: Vec<PathBuf>,
    /// Work folder for datasets and exports (default: `out/train/<scenario>`).
    #[arg(long)]
    pub work: Option<PathBuf>,
    /// Worker threads for synthesis and export (default: all cores).
    #[arg(long, value_parser = job_count)]
    pub jobs: Option<usize>,
}

/// Trainer settings shared by `train seg` and `train sim`.
#[derive(Debug, Args)]
pub struct TrainerArgs {
    /// Python interpreter with the trainer's requirements (default: `$KOALA_PYTHON`, else
    /// `.venv/bin/python` in the workspace, else `python3`).
    #[arg(long)]
    pub python: Option<PathBuf>,
    /// Training steps (default: the trainer's).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Training seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Extra arguments passed to the trainer as they are (after `--`).
    #[arg(last = true)]
    pub extra: Vec<String>,
}

/// `koala train seg`.
#[derive(Debug, Args)]
pub struct TrainSegArgs {
    #[command(flatten)]
    pub source: TrainSource,
    #[command(flatten)]
    pub trainer: TrainerArgs,
    /// The paper's route: 20 frames (16 training, 4 validation) with the paper's augmentation
    /// (flips, crops, free rotation, shear, translation: the trainer's `--augment paper`),
    /// instead of many frames with exact masks (crops, quarter turns and flips).
    #[arg(long)]
    pub paper_set: bool,
    /// Take every n-th frame (default 20; every 5th taken frame is for validation).
    #[arg(long)]
    pub every: Option<usize>,
    /// Output model.
    #[arg(long, default_value = "models/seg.onnx")]
    pub out: PathBuf,
}

/// Labels of SIM training patches.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum LabelsArg {
    /// The paper's: clusters of the source descriptor (>= 4 members, 4 patches each).
    Clusters,
    /// The simulator's exact granule ids (measures what clustering noise costs).
    Oracle,
}

/// Patch input of a SIM model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum PatchInputArg {
    /// One-hot R/G/B/W planes of the segmentation (the paper's SIM).
    Mask,
    /// The RGB frame (ablation).
    Rgb,
}

/// Patch rotation of a SIM model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum RotationArg {
    /// Rotated to the blob ellipse's major axis (the paper's SIM).
    Ellipse,
    /// Unrotated; the net learns rotation invariance from random rotations (ablation).
    Learned,
}

/// `koala train sim`.
#[derive(Debug, Args)]
pub struct TrainSimArgs {
    #[command(flatten)]
    pub source: TrainSource,
    #[command(flatten)]
    pub trainer: TrainerArgs,
    /// The descriptor whose clusters label the patches: sift (gives SIM-1), sim-1 (SIM-2),
    /// sim-2 (SIM-3).
    #[arg(long, value_enum)]
    pub from: SimFrom,
    /// Cluster labels (the paper) or the simulator's granule ids.
    #[arg(long, value_enum, default_value = "clusters")]
    pub labels: LabelsArg,
    /// Patch input.
    #[arg(long, value_enum, default_value = "mask")]
    pub input: PatchInputArg,
    /// Patch rotation.
    #[arg(long, value_enum, default_value = "ellipse")]
    pub rotation: RotationArg,
    /// Patch side in samples, a multiple of 4. The patch always covers the paper's 64 px
    /// radius, so 128 samples it at about the frame's resolution, 64 at half.
    #[arg(long, default_value_t = koala_localize::seg::DEFAULT_PATCH_SIZE)]
    pub patch_size: usize,
    /// Model name (default from --from, --input, --rotation and --labels: sim-1, sim-2, sim-3,
    /// sim-3-rgb, sim-3-learned-rotation, sim-3-rgb-learned-rotation, with `-oracle` for oracle
    /// labels).
    #[arg(long)]
    pub name: Option<String>,
    /// Folder of the models used to make the data (seg.onnx and the --from model).
    #[arg(long, default_value = "models")]
    pub models: PathBuf,
    /// Output model (default: `<models>/<name>.onnx`).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// `koala train export …`.
#[derive(Debug, Subcommand)]
pub enum TrainExportCommand {
    /// SEG data: frames and class masks.
    Seg {
        #[command(flatten)]
        source: TrainSource,
        /// The paper's 20-frame set.
        #[arg(long)]
        paper_set: bool,
        /// Take every n-th frame (default 20; every 5th taken frame is for validation).
        #[arg(long)]
        every: Option<usize>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// SIM data: labelled patches.
    Sim {
        #[command(flatten)]
        source: TrainSource,
        /// The descriptor whose clusters label the patches: sift, sim-1, sim-2.
        #[arg(long, value_enum)]
        from: SimFrom,
        /// Cluster labels or the simulator's granule ids.
        #[arg(long, value_enum, default_value = "clusters")]
        labels: LabelsArg,
        /// Patch input.
        #[arg(long, value_enum, default_value = "mask")]
        input: PatchInputArg,
        /// Patch rotation.
        #[arg(long, value_enum, default_value = "ellipse")]
        rotation: RotationArg,
        /// Patch side in samples, a multiple of 4.
        #[arg(long, default_value_t = koala_localize::seg::DEFAULT_PATCH_SIZE)]
        patch_size: usize,
        /// Folder of the models used to make the data.
        #[arg(long, default_value = "models")]
        models: PathBuf,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
}

//! Command-line arguments (clap derive). Doc comments here are the `--help` text; the
//! commands themselves live in `commands/`.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};

/// koala: a floor-camera simulator and the KOALA kidnapped-robot localization framework.
#[derive(Debug, Parser)]
#[command(name = "koala", version, about, long_about = None)]
pub struct Cli {
    /// Print machine-readable JSON instead of tables and progress bars.
    #[arg(long, global = true)]
    pub json: bool,

    /// The command to run.
    #[command(subcommand)]
    pub command: Command,
}

/// The koala commands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// Generate a synthetic dataset (one MCAP file or folder per run) from a scenario.
    Synth(SynthArgs),
    /// Render one frame (or its masks, or the ideal floor) at a pose, for pictures and debugging.
    Render(RenderArgs),
    /// List and show scenarios.
    #[command(subcommand)]
    Scenario(ScenarioCommand),
    /// Build a KOALA map from mapping datasets (MCAP files or folders with recorded poses).
    Map(MapArgs),
    /// Localize every frame of datasets against a map, with no prior: one prediction per frame.
    Localize(LocalizeArgs),
    /// Evaluate predictions against the datasets' ground truth with the paper's metrics.
    Eval(EvalArgs),
    /// Synthesise, map, localize and evaluate a scenario in one go, in memory.
    Run(RunArgs),
}

/// `koala map`.
#[derive(Debug, Args)]
pub struct MapArgs {
    /// Mapping datasets: MCAP files or folders.
    #[arg(long, num_args = 1.., required = true)]
    pub dataset: Vec<PathBuf>,
    /// Detector-descriptor method: sift-sift or censure-sift.
    #[arg(long, default_value = "sift-sift")]
    pub method: String,
    /// Output map file.
    #[arg(long)]
    pub out: PathBuf,
    /// Use every n-th mapping frame.
    #[arg(long, default_value_t = 1)]
    pub frame_step: usize,
}

/// `koala localize`.
#[derive(Debug, Args)]
pub struct LocalizeArgs {
    /// A map written by `koala map`.
    #[arg(long)]
    pub map: PathBuf,
    /// Datasets to localize: MCAP files or folders.
    #[arg(long, num_args = 1.., required = true)]
    pub dataset: Vec<PathBuf>,
    /// Output predictions CSV.
    #[arg(long)]
    pub out: PathBuf,
    /// Refuse a map built with another method than this one.
    #[arg(long)]
    pub method: Option<String>,
    /// Nearest map descriptors per frame keypoint (the paper's k).
    #[arg(long, default_value_t = 20)]
    pub k: usize,
}

/// `koala eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Predictions written by `koala localize`.
    #[arg(long)]
    pub predictions: PathBuf,
    /// The datasets the predictions were made on (for the ground truth).
    #[arg(long, num_args = 1.., required = true)]
    pub dataset: Vec<PathBuf>,
    /// Also write the report as JSON here, and as markdown beside it (`.md`).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// `koala run`.
#[derive(Debug, Args)]
pub struct RunArgs {
    /// A built-in scenario name or a path to a scenario TOML file.
    #[arg(long)]
    pub scenario: String,
    /// Detector-descriptor method: sift-sift or censure-sift.
    #[arg(long, default_value = "sift-sift")]
    pub method: String,
    /// Output folder for the report (JSON and markdown), the predictions and the map.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Use every n-th mapping frame (after the scenario's own stride).
    #[arg(long, default_value_t = 1)]
    pub frame_step: usize,
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Nearest map descriptors per frame keypoint, overriding the scenario's `estimate.k`
    /// (the paper's 20).
    #[arg(long)]
    pub k: Option<usize>,
}

/// Dataset container format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum FormatArg {
    /// One MCAP file per run (Foxglove protobuf schemas).
    Mcap,
    /// One folder per run: PNG frames, TUM/CSV poses, JSON calibration.
    Folder,
}

/// `koala synth`.
#[derive(Debug, Args)]
pub struct SynthArgs {
    /// A built-in scenario name (see `koala scenario list`) or a path to a scenario TOML file.
    #[arg(long)]
    pub scenario: String,
    /// Output folder; one dataset per run is written inside it.
    #[arg(long)]
    pub out: PathBuf,
    /// Container format; defaults to the scenario's `dataset.format`.
    #[arg(long, value_enum)]
    pub format: Option<FormatArg>,
    /// Only these runs (comma-separated names, as listed by `koala scenario show`).
    #[arg(long, value_delimiter = ',')]
    pub runs: Vec<String>,
    /// Write only shard I of N (runs are dealt round-robin): `--shard 0/4`. The union of all
    /// shards is byte-identical to an unsharded run.
    #[arg(long)]
    pub shard: Option<String>,
    /// Worker threads (default: all cores). Output bytes do not depend on it.
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Regenerate runs whose output already exists (by default finished runs are skipped, so
    /// an interrupted `koala synth` resumes where it stopped).
    #[arg(long)]
    pub overwrite: bool,
}

/// `koala render`.
#[derive(Debug, Args)]
pub struct RenderArgs {
    /// A built-in scenario name or a path to a scenario TOML file.
    #[arg(long)]
    pub scenario: String,
    /// Camera pose on the floor: `x,y,yaw` in metres and degrees (the robot is at rest).
    #[arg(long, allow_hyphen_values = true)]
    pub pose: String,
    /// Output PNG.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write the class mask (colour-coded) and the granule-id mask next to the frame, as
    /// `NAME.class.png` and `NAME.ids.png`.
    #[arg(long)]
    pub labels: bool,
    /// Render the ideal floor: every camera effect switched off.
    #[arg(long)]
    pub clean: bool,
    /// Draw the floor "weeks later", with the scenario's wear layer (or the default one).
    #[arg(long)]
    pub worn: bool,
    /// Frame index: selects the noise stream.
    #[arg(long, default_value_t = 0)]
    pub frame: u64,
}

/// `koala scenario …`.
#[derive(Debug, Subcommand)]
pub enum ScenarioCommand {
    /// List the built-in scenarios.
    List,
    /// Print a scenario fully resolved, every default filled in: ready to copy and edit.
    Show {
        /// A built-in scenario name or a path to a scenario TOML file.
        name: String,
    },
}

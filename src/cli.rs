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

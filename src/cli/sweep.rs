//! `koala sweep`'s arguments.

use std::path::PathBuf;

use clap::Args;

use super::parsers::{job_count, method_list};
use super::{EstimateArgs, MethodList, ModelArgs};

/// `koala sweep`.
#[derive(Debug, Args)]
pub struct SweepArgs {
    /// A built-in scenario name or a path to a scenario TOML file.
    #[arg(long)]
    pub scenario: String,
    /// A field of the resolved scenario (`koala scenario show`) and its values, `FIELD=v1,v2,…`
    /// (TOML values). A field inside `[[evaluation]]` or `[[mapping]]` is set in every run.
    /// Several `--set`s vary together, value by value; the first is the x axis.
    #[arg(long = "set", value_name = "FIELD=V1,V2,…")]
    pub set: Vec<String>,
    /// A named sweep instead of `--set`: speed (0.1–1.0 m/s), exposure, read-noise, wear, leds
    /// (k of 12 failed), height (camera height change), mocap-noise (in the map).
    #[arg(long, conflicts_with = "set")]
    pub sweep: Option<String>,
    /// Detector-descriptor methods, comma-separated, or `all`: each runs at every value.
    #[arg(long, default_value = "sift-sift,seg-sim-3", value_parser = method_list)]
    pub method: MethodList,
    #[command(flatten)]
    pub models: ModelArgs,
    /// Output folder: `sweep.md`, `sweep.json`, the plot `sweep.png` and `sweep.svg`, and every
    /// value's reports in `values/` (default `out/sweep-SCENARIO-FIELD`). The same command after
    /// an interruption goes on where it stopped.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(long, value_parser = job_count)]
    pub jobs: Option<usize>,
    #[command(flatten)]
    pub estimate: EstimateArgs,
}

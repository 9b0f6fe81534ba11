//! Whole experiments: a scenario's mapping runs into maps, its evaluation runs localized against
//! them and evaluated, from frames rendered in memory or from the scenario's datasets on disk.

use std::path::{Path, PathBuf};

use koala_localize::{EstimateConfig, Localizer, Method};
use koala_synth::SynthError;
use koala_synth::dataset::{DatasetFormat, RunKind, read_meta};

use super::localizing::{TruthRow, localize_runs};
use super::mapping::{MapOptions, build_maps};
use super::report::{MapSummary, Report, evaluate};
use super::source::{DatasetRun, RenderedRun, RunSource};
use super::{Stage, localize_err};
use crate::error::{Result, ScenarioError};
use crate::predictions::PredictionRow;
use crate::scenario::{RunPlan, Scenario};
use crate::synth::{World, run_path};

/// What [`run_scenario`] produces.
pub struct RunOutput {
    /// The metrics.
    pub report: Report,
    /// The localizer, holding the map.
    pub localizer: Localizer,
    /// Every evaluation frame's prediction.
    pub predictions: Vec<PredictionRow>,
    /// Every evaluation frame's exact pose.
    pub truth: Vec<TruthRow>,
}

/// The whole experiment in memory: synthesise the scenario's mapping runs, build the map,
/// synthesise and localize its evaluation runs, and evaluate against the exact truth. No
/// dataset is written.
pub fn run_scenario(
    scenario: &Scenario,
    method: Method,
    options: &MapOptions,
    estimate: &EstimateConfig,
    progress: &(dyn Fn(Stage<'_>) + Sync),
) -> Result<RunOutput> {
    let mut out =
        run_scenario_many(scenario, &[method], options, estimate, FrameSource::Synthesize, progress)?;
    out.pop().ok_or_else(|| ScenarioError::option("--method", "no method was given"))
}

/// Where [`run_scenario_many`] gets its frames.
#[derive(Clone, Copy, Debug)]
pub enum FrameSource<'a> {
    /// Render every frame in memory; nothing is written.
    Synthesize,
    /// Read the datasets `koala synth` wrote for this scenario into this folder (one per run,
    /// as [`crate::synth::run_path`] names them, MCAP or folder). Each must be the scenario's own
    /// run: its run name and seed are checked.
    Datasets(&'a Path),
}

/// [`run_scenario`] for several methods in one pass over the frames, in their order: every
/// frame is rendered (or decoded) once, and methods that run the same SEG model share its
/// output, so each method's output equals its run alone, while SEG runs once per frame.
/// Per-frame extraction times charge shared work to the first method that needs it.
///
/// Both sources go through the same loops, so the maps, predictions and reports are the same
/// whether the frames are rendered here or read from the datasets `koala synth` wrote.
pub fn run_scenario_many(
    scenario: &Scenario,
    methods: &[Method],
    options: &MapOptions,
    estimate: &EstimateConfig,
    source: FrameSource<'_>,
    progress: &(dyn Fn(Stage<'_>) + Sync),
) -> Result<Vec<RunOutput>> {
    let plans = scenario.runs()?;
    let of_kind = |kind: RunKind| plans.iter().filter(move |p| p.kind == kind);
    let (localizers, rows, truth) = match source {
        FrameSource::Synthesize => {
            let world = World::new(scenario)?;
            let open = |plan: &RunPlan| {
                Ok(Box::new(RenderedRun::new(scenario, &world, plan)?) as Box<dyn RunSource>)
            };
            let localizers = localizers(
                build_maps(of_kind(RunKind::Mapping).map(open), methods, options, progress)?,
                estimate,
            )?;
            let (rows, truth) = localize_runs(&localizers, of_kind(RunKind::Evaluation).map(open), progress)?;
            (localizers, rows, truth)
        }
        FrameSource::Datasets(dir) => {
            let (mapping, evaluation) = scenario_datasets(scenario, &plans, dir)?;
            let open = |path: &PathBuf| Ok(Box::new(DatasetRun::open(path)?) as Box<dyn RunSource>);
            let localizers =
                localizers(build_maps(mapping.iter().map(open), methods, options, progress)?, estimate)?;
            let (rows, truth) = localize_runs(&localizers, evaluation.iter().map(open), progress)?;
            (localizers, rows, truth)
        }
    };
    localizers
        .into_iter()
        .zip(rows)
        .map(|(localizer, predictions)| {
            let map = localizer.map();
            let summary = MapSummary {
                method: map.method.name().to_owned(),
                frames: map.stats.frames,
                keypoints: map.stats.keypoints,
                clusters: map.stats.clusters,
                bytes: map.bytes(),
            };
            let report = evaluate(&scenario.name, map.method.name(), Some(summary), &predictions, &truth)?;
            Ok(RunOutput { report, localizer, predictions, truth: truth.clone() })
        })
        .collect()
}

/// A localizer per built map, with the extractor (models loaded) that built it.
fn localizers(
    maps: Vec<(koala_localize::Map, koala_localize::Extractor)>,
    estimate: &EstimateConfig,
) -> Result<Vec<Localizer>> {
    maps.into_iter()
        .map(|(map, extractor)| {
            Localizer::with_extractor(map, estimate.clone(), extractor)
                .map_err(|e| localize_err("localize", e))
        })
        .collect()
}

/// The mapping and the evaluation datasets of `scenario` in `dir`, in the scenario's order.
fn scenario_datasets(
    scenario: &Scenario,
    plans: &[RunPlan],
    dir: &Path,
) -> Result<(Vec<PathBuf>, Vec<PathBuf>)> {
    let mut mapping = Vec::new();
    let mut evaluation = Vec::new();
    for plan in plans {
        let path = [DatasetFormat::Mcap, DatasetFormat::Folder]
            .into_iter()
            .map(|f| run_path(dir, &plan.name, f))
            .find(|p| p.exists())
            .ok_or_else(|| {
                ScenarioError::option(
                    "--data",
                    format!(
                        "{}: no dataset of run `{}` (neither {}.mcap nor a folder {0}/{1}); write them with \
                     `koala synth --scenario {} --out {0}`",
                        dir.display(),
                        plan.name,
                        plan.name,
                        scenario.name
                    ),
                )
            })?;
        // The metadata alone: the full check comes when the dataset is read.
        let meta = read_meta(&path)?;
        if meta.run_name != plan.name || meta.seed != plan.seed {
            return Err(SynthError::dataset(
                &path,
                format!(
                    "holds run `{}` with seed {}, but scenario `{}` has run `{}` with seed {}: it was \
                     written for another scenario",
                    meta.run_name, meta.seed, scenario.name, plan.name, plan.seed
                ),
            )
            .into());
        }
        if plan.kind == RunKind::Mapping { mapping.push(path) } else { evaluation.push(path) }
    }
    Ok((mapping, evaluation))
}

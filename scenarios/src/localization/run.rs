//! Whole experiments: a scenario's mapping runs into maps, its evaluation runs localized against
//! them and evaluated, from frames rendered in memory or from the scenario's datasets on disk.

use std::path::{Path, PathBuf};

use koala_localize::{EstimateConfig, Localizer, MatchFilter, Method};
use koala_synth::SynthError;
use koala_synth::dataset::{DatasetFormat, RunKind, read_meta};

use super::checkpoint::{CheckpointKey, Checkpoints};
use super::localizing::{TruthRow, localize_runs};
use super::mapping::{MapOptions, build_maps, extractors_for, mapping_frames};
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

impl RunOutput {
    /// The map the run built (the runner builds full maps, never compact ones).
    pub fn map(&self) -> &koala_localize::Map {
        self.localizer.map().expect("the scenario runner builds full maps")
    }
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
        run_scenario_many(scenario, &[method], options, estimate, FrameSource::Synthesize, None, progress)?;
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
///
/// With `checkpoints`, a folder (see [`super::checkpoint`]), every finished mapping run and
/// evaluation run is kept there, and a run already kept is read back instead of computed: the
/// same call after an interruption goes on where it stopped, with the same results as an
/// uninterrupted one. A folder made by a run with another key (scenario, seeds, methods,
/// models, settings) is refused.
pub fn run_scenario_many(
    scenario: &Scenario,
    methods: &[Method],
    options: &MapOptions,
    estimate: &EstimateConfig,
    source: FrameSource<'_>,
    checkpoints: Option<&Path>,
    progress: &(dyn Fn(Stage<'_>) + Sync),
) -> Result<Vec<RunOutput>> {
    let plans = scenario.runs()?;
    // Declared before the runs that borrow it, so that it outlives them.
    let world: World;
    let mut mapping: Vec<Box<dyn RunSource>> = Vec::new();
    let mut evaluation: Vec<Box<dyn RunSource>> = Vec::new();
    match source {
        FrameSource::Datasets(dir) => {
            let (m, e) = scenario_datasets(scenario, &plans, dir)?;
            for (paths, out) in [(m, &mut mapping), (e, &mut evaluation)] {
                for path in paths {
                    out.push(Box::new(DatasetRun::open(&path)?));
                }
            }
        }
        FrameSource::Synthesize => {
            world = World::new(scenario)?;
            for plan in &plans {
                let run: Box<dyn RunSource> = Box::new(RenderedRun::new(scenario, &world, plan)?);
                if plan.kind == RunKind::Mapping { mapping.push(run) } else { evaluation.push(run) }
            }
        }
    }
    let extractors = extractors_for(methods, options, &mapping)?;
    let checkpoints = match checkpoints {
        Some(dir) => {
            let rendered = matches!(source, FrameSource::Synthesize);
            let key = CheckpointKey::new(scenario, rendered, &extractors, options, estimate);
            Some(Checkpoints::open(dir, &key, methods)?)
        }
        None => None,
    };
    progress(plan(&mapping, &evaluation, options, checkpoints.as_ref()));
    let maps = build_maps(&mapping, &extractors, options, checkpoints.as_ref(), progress)?;
    let localizers = localizers(maps.into_iter().zip(extractors).collect(), estimate)?;
    let (rows, truth) = localize_runs(&localizers, &evaluation, checkpoints.as_ref(), progress)?;
    localizers
        .into_iter()
        .zip(rows)
        .map(|(localizer, predictions)| {
            let report = report_of(&scenario.name, &localizer, &predictions, &truth)?;
            Ok(RunOutput { report, localizer, predictions, truth: truth.clone() })
        })
        .collect()
}

/// What the whole run holds and what of it is checkpointed already, for progress.
fn plan(
    mapping: &[Box<dyn RunSource + '_>],
    evaluation: &[Box<dyn RunSource + '_>],
    options: &MapOptions,
    checkpoints: Option<&Checkpoints>,
) -> Stage<'static> {
    let (mut resumed, mut frames) = (0u64, 0u64);
    for m in mapping {
        if checkpoints.is_some_and(|c| c.has_parts(m.name())) {
            resumed += 1;
        } else {
            frames += mapping_frames(m.as_ref(), options);
        }
    }
    for e in evaluation {
        if checkpoints.is_some_and(|c| c.has_rows(e.name())) {
            resumed += 1;
        } else {
            frames += e.frames().len() as u64;
        }
    }
    Stage::Plan { runs: (mapping.len() + evaluation.len()) as u64, resumed, frames }
}

/// The report of one localizer's predictions: its map's summary, and the match filter when it
/// is not the paper's.
fn report_of(
    scenario: &str,
    localizer: &Localizer,
    predictions: &[PredictionRow],
    truth: &[TruthRow],
) -> Result<Report> {
    let map = localizer.map().expect("the runner's localizers hold the full maps it built");
    let mut report = evaluate(scenario, map.method.name(), Some(MapSummary::of(map)), predictions, truth)?;
    let filter = localizer.config().filter;
    if filter != MatchFilter::Mode {
        report.filter = Some(filter.name().to_owned());
    }
    Ok(report)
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

/// The mapping half of [`run_scenario_many`], rendered in memory: a localizer per method, each
/// holding the map of `scenario`'s mapping runs. A sweep builds them once and evaluates several
/// scenarios against them ([`evaluate_scenario`]).
pub fn scenario_localizers(
    scenario: &Scenario,
    methods: &[Method],
    options: &MapOptions,
    estimate: &EstimateConfig,
    progress: &(dyn Fn(Stage<'_>) + Sync),
) -> Result<Vec<Localizer>> {
    let world = World::new(scenario)?;
    let mut mapping: Vec<Box<dyn RunSource>> = Vec::new();
    for plan in scenario.runs()?.iter().filter(|p| p.kind == RunKind::Mapping) {
        mapping.push(Box::new(RenderedRun::new(scenario, &world, plan)?));
    }
    let extractors = extractors_for(methods, options, &mapping)?;
    progress(plan(&mapping, &[], options, None));
    let maps = build_maps(&mapping, &extractors, options, None, progress)?;
    localizers(maps.into_iter().zip(extractors).collect(), estimate)
}

/// The evaluation half of [`run_scenario_many`], rendered in memory: `scenario`'s evaluation
/// runs localized against `localizers` (built from this or another scenario's mapping runs)
/// and evaluated, a report and the predictions per localizer, in order.
pub fn evaluate_scenario(
    scenario: &Scenario,
    localizers: &[Localizer],
    progress: &(dyn Fn(Stage<'_>) + Sync),
) -> Result<Vec<(Report, Vec<PredictionRow>)>> {
    let world = World::new(scenario)?;
    let mut evaluation: Vec<Box<dyn RunSource>> = Vec::new();
    for plan in scenario.runs()?.iter().filter(|p| p.kind == RunKind::Evaluation) {
        evaluation.push(Box::new(RenderedRun::new(scenario, &world, plan)?));
    }
    progress(plan(&[], &evaluation, &MapOptions::default(), None));
    let (rows, truth) = localize_runs(localizers, &evaluation, None, progress)?;
    localizers
        .iter()
        .zip(rows)
        .map(|(localizer, predictions)| {
            Ok((report_of(&scenario.name, localizer, &predictions, &truth)?, predictions))
        })
        .collect()
}

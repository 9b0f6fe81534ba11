//! Localizing: the one loop over evaluation runs, whatever their [`RunSource`], against one or
//! several maps at once, and the ground truth of those runs.

use std::path::PathBuf;

use koala_localize::{EstimateConfig, Extractor, Localizer, PixelCalibration, Pose2, RgbImageView};
use koala_synth::dataset::read_meta;
use koala_synth::rng::derive_seed;
use rayon::prelude::*;

use super::checkpoint::Checkpoints;
use super::source::{DatasetRun, FrameInfo, RunSource};
use super::{Stage, localize_err, run_error};
use crate::error::{Result, ScenarioError};
use crate::predictions::PredictionRow;
use crate::scenario::Scenario;

/// Ground truth of one evaluation frame.
#[derive(Clone, Debug, PartialEq)]
pub struct TruthRow {
    /// Run name.
    pub run: String,
    /// Area group of the run.
    pub group: String,
    /// Frame index.
    pub index: u64,
    /// Exact `world_from_camera`.
    pub truth: Pose2,
}

/// Localizes every frame of evaluation datasets on disk.
pub fn localize_datasets(
    localizer: &Localizer,
    paths: &[PathBuf],
    progress: &(dyn Fn(Stage<'_>) + Sync),
) -> Result<Vec<PredictionRow>> {
    let mut rows = localize_datasets_many(std::slice::from_ref(localizer), paths, progress)?;
    rows.pop().ok_or_else(|| ScenarioError::input("maps", "no map to localize against"))
}

/// [`localize_datasets`] against several maps at once: every frame is decoded and extracted
/// once (SEG shared); one list of predictions per localizer, each equal to what that
/// localizer gives alone. The maps must share one calibration.
pub fn localize_datasets_many(
    localizers: &[Localizer],
    paths: &[PathBuf],
    progress: &(dyn Fn(Stage<'_>) + Sync),
) -> Result<Vec<Vec<PredictionRow>>> {
    let sources = paths
        .iter()
        .map(|p| Ok(Box::new(DatasetRun::open(p)?) as Box<dyn RunSource>))
        .collect::<Result<Vec<_>>>()?;
    Ok(localize_runs(localizers, &sources, None, progress)?.0)
}

/// The `[estimate]` of the scenario koala wrote these datasets from (their stored resolved
/// scenario), so that `koala localize` estimates as `koala run` does; `None` when no dataset
/// holds a scenario (written elsewhere). Datasets of scenarios with different settings are an
/// error naming two of them.
pub fn stored_estimate(paths: &[PathBuf]) -> Result<Option<EstimateConfig>> {
    let mut found: Option<(EstimateConfig, &PathBuf)> = None;
    for path in paths {
        let meta = read_meta(path)?;
        if meta.scenario_toml.trim().is_empty() {
            continue;
        }
        let estimate = Scenario::from_toml_str(&meta.scenario_toml, path)?.estimate;
        match &found {
            Some((first, at)) if *first != estimate => {
                return Err(ScenarioError::input(
                    "--dataset",
                    format!(
                        "{} and {} were written from scenarios with different `[estimate]` settings: \
                         localize them apart, or give --k and the index flags",
                        at.display(),
                        path.display()
                    ),
                ));
            }
            Some(_) => {}
            None => found = Some((estimate, path)),
        }
    }
    Ok(found.map(|(e, _)| e))
}

/// Ground truth of evaluation datasets: the exact pose where the dataset has one, else the
/// recorded pose. Frames with neither are refused. A mapping run is evaluated like any other.
pub fn truth_from_datasets(paths: &[PathBuf]) -> Result<Vec<TruthRow>> {
    let mut out = Vec::new();
    for path in paths {
        out.extend(truth_of(&DatasetRun::open(path)?)?);
    }
    Ok(out)
}

/// The ground truth of a run's frames: the exact pose where known, else the recorded one.
fn truth_of(source: &dyn RunSource) -> Result<Vec<TruthRow>> {
    let origin = source.origin();
    source
        .frames()
        .iter()
        .map(|f| {
            let truth = f.exact.or(f.recorded).ok_or_else(|| {
                run_error(origin, &format!("frame {} has no pose to evaluate against", f.index))
            })?;
            Ok(TruthRow {
                run: source.name().to_owned(),
                group: source.group().to_owned(),
                index: f.index,
                truth,
            })
        })
        .collect()
}

/// The one localization loop: every frame of every run of `sources`, against every localizer's
/// map, each frame extracted once for all of them. One list of predictions per localizer, and
/// the runs' ground truth. With `checkpoints`, a run whose predictions are checkpointed is read
/// back instead of localized, and each newly finished run is checkpointed.
pub(crate) fn localize_runs(
    localizers: &[Localizer],
    sources: &[Box<dyn RunSource + '_>],
    checkpoints: Option<&Checkpoints>,
    progress: &(dyn Fn(Stage<'_>) + Sync),
) -> Result<(Vec<Vec<PredictionRow>>, Vec<TruthRow>)> {
    let first =
        localizers.first().ok_or_else(|| ScenarioError::input("maps", "no map to localize against"))?;
    let cal = first.calibration().clone();
    if let Some(other) = localizers.iter().find(|l| *l.calibration() != cal) {
        return Err(ScenarioError::input(
            "maps",
            format!("the `{}` and `{}` maps have different calibrations", first.method(), other.method()),
        ));
    }
    let mut rows: Vec<Vec<PredictionRow>> = vec![Vec::new(); localizers.len()];
    let mut truth = Vec::new();
    for source in sources {
        if *source.calibration() != cal {
            return Err(run_error(source.origin(), "its calibration differs from the map's"));
        }
        truth.extend(truth_of(source.as_ref())?);
        let resumed = match checkpoints {
            Some(c) => c.load_rows(source.name())?,
            None => None,
        };
        let run_rows = match resumed {
            Some(r) => {
                let frames = r.first().map_or(0, |r| r.len() as u64);
                progress(Stage::Resumed { what: "localize", run: source.name(), frames });
                r
            }
            None => {
                let r = localize_run(localizers, &cal, source.as_ref(), progress)?;
                if let Some(c) = checkpoints {
                    c.save_rows(source.name(), &r)?;
                }
                r
            }
        };
        for (all, new) in rows.iter_mut().zip(run_rows) {
            all.extend(new);
        }
    }
    Ok((rows, truth))
}

/// Every frame of one run against every localizer: one list of rows per localizer.
fn localize_run(
    localizers: &[Localizer],
    cal: &PixelCalibration,
    source: &dyn RunSource,
    progress: &(dyn Fn(Stage<'_>) + Sync),
) -> Result<Vec<Vec<PredictionRow>>> {
    let frames = source.frames();
    progress(Stage::Started { what: "localize", run: source.name(), total: frames.len() as u64 });
    let positions: Vec<usize> = (0..frames.len()).collect();
    let mut rows: Vec<Vec<PredictionRow>> = vec![Vec::new(); localizers.len()];
    let mut done = 0u64;
    source.for_each_batch(&positions, &mut |(batch, rgb)| {
        let infos: Vec<&FrameInfo> = batch.iter().map(|&p| &frames[p]).collect();
        let new = localize_batch(localizers, cal, source, &infos, &rgb)?;
        for (all, new) in rows.iter_mut().zip(new) {
            all.extend(new);
        }
        done += batch.len() as u64;
        progress(Stage::Advanced { done });
        Ok(())
    })?;
    Ok(rows)
}

/// Localizes a batch of frames against every localizer's map, extracting each frame once for
/// all of them (SEG shared): one list of rows per localizer.
fn localize_batch(
    localizers: &[Localizer],
    cal: &PixelCalibration,
    source: &dyn RunSource,
    frames: &[&FrameInfo],
    rgb: &[Vec<u8>],
) -> Result<Vec<Vec<PredictionRow>>> {
    let (run, seed, origin) = (source.name(), source.seed(), source.origin());
    let extractors: Vec<Extractor> = localizers.iter().map(|l| l.extractor().clone()).collect();
    let per_frame: Vec<Vec<PredictionRow>> = frames
        .par_iter()
        .zip(rgb.par_iter())
        .map(|(f, rgb)| {
            let image = RgbImageView::new(cal.width_px, cal.height_px, rgb).ok_or_else(|| {
                run_error(origin, &format!("frame {}: its size differs from the map's calibration", f.index))
            })?;
            let extracted = Extractor::extract_many(&extractors, image)
                .map_err(|e| localize_err(&format!("{run} frame {}", f.index), e))?;
            let frame_seed = derive_seed(seed, "ransac", &[f.index]);
            Ok(localizers
                .iter()
                .zip(extracted)
                .map(|(l, x)| {
                    let p = l.localize_features(&x.keypoints, &x.descriptors, x.elapsed, frame_seed);
                    PredictionRow::new(run, f.index, f.t_s, &p)
                })
                .collect())
        })
        .collect::<Result<_>>()?;
    let mut rows: Vec<Vec<PredictionRow>> =
        (0..localizers.len()).map(|_| Vec::with_capacity(frames.len())).collect();
    for frame in per_frame {
        for (m, row) in frame.into_iter().enumerate() {
            rows[m].push(row);
        }
    }
    Ok(rows)
}

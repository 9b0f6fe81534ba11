//! The localization half of the runner: build a map from mapping frames, localize evaluation
//! frames against it, and evaluate the predictions with the paper's metrics.
//!
//! Two front ends share one code path: datasets on disk (MCAP or folder, koala's or imported:
//! `koala map`, `koala localize`, `koala eval`), and a scenario streamed from the simulator in
//! memory with no dataset on disk (`koala run`). Frames are processed in batches in parallel;
//! every result is a pure function of its frame and seed, so reports do not depend on the
//! thread count.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use koala_localize::geometry::{Metrics, MetricsConfig, OutlierConfig, remove_outliers};
use koala_localize::{
    DescriptorSet, EstimateConfig, Extractor, ExtractorOptions, Features, Keypoint, LocalizeError, Localizer,
    Map, MapBuilder, MapConfig, MapFrame, Method, PixelCalibration, Pose2, RgbImageView,
};
use koala_synth::dataset::{DatasetReader, RunKind, decode_frame};
use koala_synth::rng::derive_seed;
use koala_synth::{Calibration, SynthError};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::{Result, ScenarioError};
pub use crate::outputs::write_atomic;
pub use crate::predictions::{PREDICTIONS_HEADER, PredictionRow, read_predictions, write_predictions};
use crate::scenario::{RunPlan, Scenario};
use crate::synth::{PreparedRun, World, pose3};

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

fn localize_err(context: &str, e: LocalizeError) -> ScenarioError {
    ScenarioError::Localize { context: context.to_owned(), source: e }
}

/// Map-building options.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MapOptions {
    /// Clustering and merging.
    pub map: MapConfig,
    /// Outlier removal on the recorded mapping poses (the paper's sliding window, α = 0.8).
    pub outliers: OutlierConfig,
    /// Use every n-th mapping frame (after the scenario's own stride). Default 1.
    pub frame_step: usize,
    /// Where the learned methods' models are and how they run (not part of a scenario file);
    /// `None`: [`ExtractorOptions::from_env`].
    #[serde(skip)]
    pub extractor: Option<ExtractorOptions>,
}

impl Default for MapOptions {
    fn default() -> Self {
        Self { map: MapConfig::default(), outliers: OutlierConfig::default(), frame_step: 1, extractor: None }
    }
}

impl MapOptions {
    /// The method's extractor, its models loaded once, for frames of `cal`.
    pub fn extractor(&self, method: Method, cal: &PixelCalibration) -> Result<Extractor> {
        let options = match &self.extractor {
            Some(o) => o.clone(),
            None => ExtractorOptions::from_env().map_err(|e| localize_err("models", e))?,
        };
        method.extractor_with(cal, &options).map_err(|e| localize_err(method.name(), e))
    }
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
    /// The map is clustered and indexed.
    Clustering,
}

/// One mapping frame waiting to be added.
struct PendingFrame {
    rgb: Vec<u8>,
    world_from_camera: Pose2,
    frame_id: u64,
}

/// Extracts a batch of mapping frames once for every builder's method (SEG shared, see
/// [`Extractor::extract_many`]) and adds each method's features to its builder.
fn add_batch(
    builders: &mut [MapBuilder],
    extractors: &[Extractor],
    cal: &PixelCalibration,
    batch: &[PendingFrame],
) -> Result<()> {
    let views: Vec<MapFrame<'_>> = batch
        .iter()
        .map(|f| {
            let image = RgbImageView::new(cal.width_px, cal.height_px, &f.rgb).ok_or_else(|| {
                ScenarioError::Selection("frame size does not match the calibration".into())
            })?;
            Ok(MapFrame { image, world_from_camera: f.world_from_camera, frame_id: f.frame_id })
        })
        .collect::<Result<_>>()?;
    let extracted: Vec<Vec<Features>> = views
        .par_iter()
        .map(|v| Extractor::extract_many(extractors, v.image).map_err(|e| localize_err("map", e)))
        .collect::<Result<_>>()?;
    let mut per_method: Vec<Vec<(Vec<Keypoint>, DescriptorSet)>> =
        (0..extractors.len()).map(|_| Vec::with_capacity(views.len())).collect();
    for frame in extracted {
        for (m, f) in frame.into_iter().enumerate() {
            per_method[m].push((f.keypoints, f.descriptors));
        }
    }
    for (b, features) in builders.iter_mut().zip(per_method) {
        b.add_extracted(&views, features).map_err(|e| localize_err("map", e))?;
    }
    Ok(())
}

/// Frame ids in a map: the run's position in the high bits, the frame index in the low ones.
fn frame_id(run: usize, index: u64) -> u64 {
    ((run as u64) << 40) | (index & ((1 << 40) - 1))
}

/// The recorded pose of every frame of a mapping dataset (`pose3` of
/// `world_from_camera_recorded`), and which survive the paper's outlier removal. A frame
/// without a recorded pose is an error naming the dataset: `needs` says who needs poses;
/// `context` prefixes an outlier-removal error.
pub(crate) fn recorded_poses(
    reader: &DatasetReader,
    path: &Path,
    outliers: &OutlierConfig,
    needs: &str,
    context: &str,
) -> Result<(Vec<Pose2>, Vec<bool>)> {
    let mut poses = Vec::new();
    for frame in reader.poses() {
        let recorded = frame.world_from_camera_recorded.ok_or_else(|| {
            SynthError::dataset(
                path,
                format!("frame {} has no recorded pose: {needs} needs poses", frame.index),
            )
        })?;
        poses.push(pose3(recorded));
    }
    let keep = remove_outliers(&poses, outliers).map_err(|e| localize_err(context, e))?;
    Ok((poses, keep))
}

/// Builds a map from mapping datasets on disk. Every frame needs a recorded pose; outliers among
/// them are removed per run before any image is decoded.
pub fn build_map_from_datasets(
    paths: &[PathBuf],
    method: Method,
    options: &MapOptions,
    progress: &(dyn Fn(Stage<'_>) + Sync),
) -> Result<Map> {
    let mut maps = build_maps_from_datasets(paths, &[method], options, progress)?;
    maps.pop().ok_or_else(|| ScenarioError::Selection("no map was built".into()))
}

/// [`build_map_from_datasets`] for several methods at once, in their order: every frame is
/// decoded once, and methods that run the same SEG model share its output. Each map equals
/// the one built for its method alone.
pub fn build_maps_from_datasets(
    paths: &[PathBuf],
    methods: &[Method],
    options: &MapOptions,
    progress: &(dyn Fn(Stage<'_>) + Sync),
) -> Result<Vec<Map>> {
    Ok(build_maps_and_extractors(paths, methods, options, progress)?.into_iter().map(|(m, _)| m).collect())
}

/// [`build_maps_from_datasets`], handing back each method's extractor (its models loaded) for
/// the localizer.
fn build_maps_and_extractors(
    paths: &[PathBuf],
    methods: &[Method],
    options: &MapOptions,
    progress: &(dyn Fn(Stage<'_>) + Sync),
) -> Result<Vec<(Map, Extractor)>> {
    if methods.is_empty() {
        return Err(ScenarioError::Selection("no method to build a map for".into()));
    }
    let mut state: Option<(Vec<MapBuilder>, Vec<Extractor>, PixelCalibration)> = None;
    for (run, path) in paths.iter().enumerate() {
        let reader = DatasetReader::open(path)?;
        let cal = pixel_calibration(&reader.meta().calibration);
        if let Some((_, _, first)) = &state {
            if *first != cal {
                return Err(SynthError::dataset(
                    path,
                    "its calibration differs from the first mapping dataset's",
                )
                .into());
            }
        } else {
            let (builders, extractors) = new_builders(methods, options, &cal)?;
            state = Some((builders, extractors, cal.clone()));
        }
        // The recorded poses (kept at open) first, then the images of the kept frames.
        let (poses, keep) = recorded_poses(&reader, path, &options.outliers, "a map", "map.outliers")?;
        let name = reader.meta().run_name.clone();
        let kept: u64 = keep.iter().filter(|&&k| k).count() as u64;
        progress(Stage::Started {
            what: "map",
            run: &name,
            total: kept.div_ceil(options.frame_step.max(1) as u64),
        });
        // Decode and add the kept frames in batches.
        let (builders, extractors, cal) =
            state.as_mut().ok_or_else(|| ScenarioError::Selection("no mapping dataset".into()))?;
        let mut pending = Vec::new();
        let mut done = 0u64;
        let mut kept_seen = 0usize;
        for (i, frame) in reader.frames().enumerate() {
            let frame = frame?;
            if !keep.get(i).copied().unwrap_or(false) {
                continue;
            }
            kept_seen += 1;
            if !(kept_seen - 1).is_multiple_of(options.frame_step.max(1)) {
                continue;
            }
            pending.push((frame.index, frame.image, poses[i]));
            if pending.len() == BATCH_FRAMES {
                done += flush_encoded(builders, extractors, cal, (path, run), &mut pending)?;
                progress(Stage::Advanced { done });
            }
        }
        done += flush_encoded(builders, extractors, cal, (path, run), &mut pending)?;
        progress(Stage::Advanced { done });
    }
    let (builders, extractors, _) =
        state.ok_or_else(|| ScenarioError::Selection("koala map needs at least one dataset".into()))?;
    progress(Stage::Clustering);
    builders
        .into_iter()
        .zip(extractors)
        .map(|(b, e)| Ok((b.finish().map_err(|e| localize_err("map", e))?, e)))
        .collect()
}

/// One builder and one extractor (models loaded once) per method.
fn new_builders(
    methods: &[Method],
    options: &MapOptions,
    cal: &PixelCalibration,
) -> Result<(Vec<MapBuilder>, Vec<Extractor>)> {
    let extractors = methods.iter().map(|m| options.extractor(*m, cal)).collect::<Result<Vec<_>>>()?;
    let builders = extractors
        .iter()
        .map(|e| {
            MapBuilder::with_extractor(e.clone(), cal.clone(), options.map.clone())
                .map_err(|e| localize_err("map", e))
        })
        .collect::<Result<_>>()?;
    Ok((builders, extractors))
}

fn flush_encoded(
    builders: &mut [MapBuilder],
    extractors: &[Extractor],
    cal: &PixelCalibration,
    (path, run): (&Path, usize),
    pending: &mut Vec<(u64, koala_synth::dataset::EncodedImage, Pose2)>,
) -> Result<u64> {
    let decoded: Vec<PendingFrame> = pending
        .par_iter()
        .map(|(index, image, p)| {
            let rgb = decode_frame(path, *index, image)?;
            Ok(PendingFrame { rgb, world_from_camera: *p, frame_id: frame_id(run, *index) })
        })
        .collect::<Result<_>>()?;
    add_batch(builders, extractors, cal, &decoded)?;
    let n = pending.len() as u64;
    pending.clear();
    Ok(n)
}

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

/// Localizes a batch of frames against every localizer's map, extracting each frame once for
/// all of them (SEG shared): one list of rows per localizer.
fn localize_batch(
    localizers: &[Localizer],
    cal: &PixelCalibration,
    run: &str,
    seed: u64,
    frames: &[(u64, f64, Vec<u8>)],
) -> Result<Vec<Vec<PredictionRow>>> {
    let extractors: Vec<Extractor> = localizers.iter().map(|l| l.extractor().clone()).collect();
    let per_frame: Vec<Vec<PredictionRow>> = frames
        .par_iter()
        .map(|(index, t_s, rgb)| {
            let image = RgbImageView::new(cal.width_px, cal.height_px, rgb).ok_or_else(|| {
                ScenarioError::Selection(format!(
                    "{run} frame {index}: size differs from the map's calibration"
                ))
            })?;
            let extracted = Extractor::extract_many(&extractors, image)
                .map_err(|e| localize_err(&format!("{run} frame {index}"), e))?;
            let frame_seed = derive_seed(seed, "ransac", &[*index]);
            Ok(localizers
                .iter()
                .zip(extracted)
                .map(|(l, f)| {
                    let p = l.localize_features(&f.keypoints, &f.descriptors, f.elapsed, frame_seed);
                    PredictionRow::new(run, *index, *t_s, &p)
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

/// Localizes every frame of evaluation datasets on disk.
pub fn localize_datasets(
    localizer: &Localizer,
    paths: &[PathBuf],
    progress: &(dyn Fn(Stage<'_>) + Sync),
) -> Result<Vec<PredictionRow>> {
    let mut rows = localize_datasets_many(std::slice::from_ref(localizer), paths, progress)?;
    rows.pop().ok_or_else(|| ScenarioError::Selection("no localizer".into()))
}

/// [`localize_datasets`] against several maps at once: every frame is decoded and extracted
/// once (SEG shared); one list of predictions per localizer, each equal to what that
/// localizer gives alone. The maps must share one calibration.
pub fn localize_datasets_many(
    localizers: &[Localizer],
    paths: &[PathBuf],
    progress: &(dyn Fn(Stage<'_>) + Sync),
) -> Result<Vec<Vec<PredictionRow>>> {
    Ok(localize_datasets_with_truth(localizers, paths, progress)?.0)
}

/// [`localize_datasets_many`], with the datasets' [`truth_from_datasets`] from the same open.
fn localize_datasets_with_truth(
    localizers: &[Localizer],
    paths: &[PathBuf],
    progress: &(dyn Fn(Stage<'_>) + Sync),
) -> Result<(Vec<Vec<PredictionRow>>, Vec<TruthRow>)> {
    let first =
        localizers.first().ok_or_else(|| ScenarioError::Selection("no map to localize against".into()))?;
    let cal = first.map().calibration.clone();
    if let Some(other) = localizers.iter().find(|l| l.map().calibration != cal) {
        return Err(ScenarioError::Selection(format!(
            "the `{}` and `{}` maps have different calibrations",
            first.map().method,
            other.map().method
        )));
    }
    let mut rows: Vec<Vec<PredictionRow>> = vec![Vec::new(); localizers.len()];
    let mut truth = Vec::new();
    for path in paths {
        let reader = DatasetReader::open(path)?;
        if pixel_calibration(&reader.meta().calibration) != cal {
            return Err(SynthError::dataset(path, "its calibration differs from the map's").into());
        }
        truth.extend(truth_of(&reader, path)?);
        let name = reader.meta().run_name.clone();
        let seed = reader.meta().seed;
        progress(Stage::Started { what: "localize", run: &name, total: reader.frame_count() as u64 });
        let mut done = 0u64;
        let mut pending = Vec::new();
        let mut flush = |pending: &mut Vec<koala_synth::dataset::FrameRecord>| -> Result<()> {
            let decoded: Vec<(u64, f64, Vec<u8>)> = pending
                .par_iter()
                .map(|f| Ok((f.index, f.t_s, decode_frame(path, f.index, &f.image)?)))
                .collect::<Result<_>>()?;
            done += decoded.len() as u64;
            pending.clear();
            for (all, new) in rows.iter_mut().zip(localize_batch(localizers, &cal, &name, seed, &decoded)?) {
                all.extend(new);
            }
            progress(Stage::Advanced { done });
            Ok(())
        };
        for frame in reader.frames() {
            pending.push(frame?);
            if pending.len() == BATCH_FRAMES {
                flush(&mut pending)?;
            }
        }
        flush(&mut pending)?;
    }
    Ok((rows, truth))
}

/// Ground truth of evaluation datasets: the exact pose where the dataset has one, else the
/// recorded pose. Frames with neither are refused. A mapping run is evaluated like any other.
pub fn truth_from_datasets(paths: &[PathBuf]) -> Result<Vec<TruthRow>> {
    let mut out = Vec::new();
    for path in paths {
        out.extend(truth_of(&DatasetReader::open(path)?, path)?);
    }
    Ok(out)
}

/// [`truth_from_datasets`] of one opened dataset (from the poses kept at open).
fn truth_of(reader: &DatasetReader, path: &Path) -> Result<Vec<TruthRow>> {
    let meta = reader.meta();
    let group = group_of(&meta.scenario_toml, &meta.run_name);
    reader
        .poses()
        .iter()
        .map(|frame| {
            let exact = frame.world_from_camera_exact;
            let truth = if exact.iter().all(|v| v.is_finite()) {
                exact
            } else {
                frame.world_from_camera_recorded.ok_or_else(|| {
                    SynthError::dataset(
                        path,
                        format!("frame {} has no pose to evaluate against", frame.index),
                    )
                })?
            };
            Ok(TruthRow {
                run: meta.run_name.clone(),
                group: group.clone(),
                index: frame.index,
                truth: pose3(truth),
            })
        })
        .collect()
}

/// The area group of a run, from the scenario a dataset carries (empty when unknown).
fn group_of(scenario_toml: &str, run: &str) -> String {
    let Ok(s) = Scenario::from_toml_str(scenario_toml, Path::new("dataset metadata")) else {
        return String::new();
    };
    s.evaluation.iter().find(|e| e.name == run).map(|e| e.group.clone()).unwrap_or_default()
}

/// Metrics of one run or group, with mean stage times.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MetricsRow {
    /// Run or group name.
    pub name: String,
    /// The paper's metrics and percentiles.
    pub metrics: Metrics,
    /// Mean detection + description time, ms.
    pub extract_ms: f64,
    /// Mean kNN time, ms.
    pub knn_ms: f64,
    /// Mean mode + RANSAC time, ms.
    pub ransac_ms: f64,
}

/// Map statistics in a report.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MapSummary {
    /// Method.
    pub method: String,
    /// Mapping frames used.
    pub frames: u64,
    /// Keypoints detected before clustering.
    pub keypoints: u64,
    /// Map keypoints (clusters).
    pub clusters: u64,
    /// Bytes of map data.
    pub bytes: usize,
}

/// An evaluation report: per run, per area group, and overall.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// Scenario name (or "datasets").
    pub scenario: String,
    /// Method.
    pub method: String,
    /// The map.
    pub map: Option<MapSummary>,
    /// Per run.
    pub runs: Vec<MetricsRow>,
    /// Per area group.
    pub groups: Vec<MetricsRow>,
    /// All frames pooled.
    pub overall: MetricsRow,
}

fn metrics_row(name: &str, pairs: &[(Option<Pose2>, Pose2)], rows: &[&PredictionRow]) -> Result<MetricsRow> {
    let metrics = Metrics::from_results(pairs, &MetricsConfig::default())
        .map_err(|e| localize_err("eval.metrics", e))?;
    let n = rows.len().max(1) as f64;
    Ok(MetricsRow {
        name: name.to_owned(),
        metrics,
        extract_ms: rows.iter().map(|r| r.extract_ms).sum::<f64>() / n,
        knn_ms: rows.iter().map(|r| r.knn_ms).sum::<f64>() / n,
        ransac_ms: rows.iter().map(|r| r.ransac_ms).sum::<f64>() / n,
    })
}

/// (prediction, truth) pairs of some frames, and their prediction rows.
type Joined<'a> = (Vec<(Option<Pose2>, Pose2)>, Vec<&'a PredictionRow>);

/// Joins predictions with ground truth and computes the paper's metrics per run, per group and
/// overall. Every truth frame must have a prediction row (with or without a pose).
pub fn evaluate(
    scenario: &str,
    method: &str,
    map: Option<MapSummary>,
    predictions: &[PredictionRow],
    truth: &[TruthRow],
) -> Result<Report> {
    let by_key: BTreeMap<(&str, u64), &PredictionRow> =
        predictions.iter().map(|r| ((r.run.as_str(), r.index), r)).collect();
    // A prediction no dataset has a truth for would silently drop out of the metrics.
    let known: std::collections::BTreeSet<(&str, u64)> =
        truth.iter().map(|t| (t.run.as_str(), t.index)).collect();
    let unknown: Vec<&PredictionRow> =
        predictions.iter().filter(|r| !known.contains(&(r.run.as_str(), r.index))).collect();
    if let Some(first) = unknown.first() {
        return Err(ScenarioError::Selection(format!(
            "{} predictions have no frame in the datasets, the first for run `{}` frame {}: pass every \
             dataset the predictions were made on",
            unknown.len(),
            first.run,
            first.index
        )));
    }
    let mut runs: BTreeMap<&str, Joined<'_>> = BTreeMap::new();
    let mut groups: BTreeMap<&str, Joined<'_>> = BTreeMap::new();
    let mut all = (Vec::new(), Vec::new());
    let mut order: Vec<&str> = Vec::new();
    for t in truth {
        let row = by_key.get(&(t.run.as_str(), t.index)).ok_or_else(|| {
            ScenarioError::Selection(format!("no prediction for run `{}` frame {}", t.run, t.index))
        })?;
        let pair = (row.predicted.map(pose3), t.truth);
        if !runs.contains_key(t.run.as_str()) {
            order.push(&t.run);
        }
        let r = runs.entry(&t.run).or_default();
        r.0.push(pair);
        r.1.push(row);
        if !t.group.is_empty() {
            let g = groups.entry(&t.group).or_default();
            g.0.push(pair);
            g.1.push(row);
        }
        all.0.push(pair);
        all.1.push(*row);
    }
    let runs =
        order.iter().map(|name| metrics_row(name, &runs[name].0, &runs[name].1)).collect::<Result<_>>()?;
    let groups = groups.iter().map(|(name, (p, r))| metrics_row(name, p, r)).collect::<Result<_>>()?;
    Ok(Report {
        scenario: scenario.to_owned(),
        method: method.to_owned(),
        map,
        runs,
        groups,
        overall: metrics_row("all", &all.0, &all.1)?,
    })
}

impl Report {
    /// The metric table as markdown, like the paper's Table 1 plus percentiles and timing.
    pub fn to_markdown(&self) -> String {
        let mut s = format!("# {} — {}\n\n", self.scenario, self.method);
        if let Some(m) = &self.map {
            let _ = writeln!(
                s,
                "Map: {} frames, {} keypoints, {} clusters, {:.1} MB.\n",
                m.frames,
                m.keypoints,
                m.clusters,
                m.bytes as f64 / 1e6
            );
        }
        s.push_str("| | frames | TSR | PSR | position error | angle error | p90 position | extract | kNN | RANSAC |\n");
        s.push_str("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|\n");
        let rows = self.runs.iter().chain(self.groups.iter()).chain(std::iter::once(&self.overall));
        for (k, r) in rows.enumerate() {
            let label = if k < self.runs.len() {
                format!("run `{}`", r.name)
            } else if r.name == "all" {
                "**all**".to_owned()
            } else {
                format!("area {}", r.name)
            };
            let m = &r.metrics;
            let opt = |v: Option<f64>, f: &dyn Fn(f64) -> String| v.map(f).unwrap_or_else(|| "—".into());
            let _ = writeln!(
                s,
                "| {label} | {} | {:.1} % | {:.1} % | {} | {} | {} | {:.1} ms | {:.1} ms | {:.2} ms |",
                m.frames,
                100.0 * m.tsr,
                100.0 * m.psr,
                opt(m.mean_position_error_m, &|v| format!("{:.1} mm", 1e3 * v)),
                opt(m.mean_angle_error_deg, &|v| format!("{:.2}°", v)),
                opt(m.position_error_percentiles_m.map(|p| p.p90), &|v| format!("{:.1} mm", 1e3 * v)),
                r.extract_ms,
                r.knn_ms,
                r.ransac_ms
            );
        }
        s
    }

    /// One markdown table comparing several methods' reports of one scenario: a row per
    /// method with the pooled metrics and the map size, then each area group's TSR.
    pub fn comparison_markdown(reports: &[Report]) -> String {
        let scenario = reports.first().map(|r| r.scenario.as_str()).unwrap_or("");
        // Every report's area groups, in the order they first appear.
        let mut groups: Vec<&str> = Vec::new();
        for g in reports.iter().flat_map(|r| &r.groups) {
            if !groups.contains(&g.name.as_str()) {
                groups.push(&g.name);
            }
        }
        let mut s = format!("# {scenario}: {} methods\n\n", reports.len());
        s.push_str("| method | frames | TSR | PSR | position error | angle error | map clusters | extract |");
        for g in &groups {
            let _ = write!(s, " TSR {g} |");
        }
        s.push_str("\n|---|---:|---:|---:|---:|---:|---:|---:|");
        s.push_str(&"---:|".repeat(groups.len()));
        s.push('\n');
        for r in reports {
            let m = &r.overall.metrics;
            let opt = |v: Option<f64>, f: &dyn Fn(f64) -> String| v.map(f).unwrap_or_else(|| "—".into());
            let _ = write!(
                s,
                "| {} | {} | {:.1} % | {:.1} % | {} | {} | {} | {:.1} ms |",
                r.method,
                m.frames,
                100.0 * m.tsr,
                100.0 * m.psr,
                opt(m.mean_position_error_m, &|v| format!("{:.1} mm", 1e3 * v)),
                opt(m.mean_angle_error_deg, &|v| format!("{:.2}°", v)),
                r.map.as_ref().map(|m| m.clusters.to_string()).unwrap_or_else(|| "—".into()),
                r.overall.extract_ms,
            );
            for g in &groups {
                match r.groups.iter().find(|x| x.name == *g) {
                    Some(x) => {
                        let _ = write!(s, " {:.1} % |", 100.0 * x.metrics.tsr);
                    }
                    None => s.push_str(" — |"),
                }
            }
            s.push('\n');
        }
        s.push_str(
            "\nOne pass over the frames for all methods: SEG runs once per frame, and its time is \
             charged to the first method that uses it.\n",
        );
        s
    }
}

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
    out.pop().ok_or_else(|| ScenarioError::Selection("no method was run".into()))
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
pub fn run_scenario_many(
    scenario: &Scenario,
    methods: &[Method],
    options: &MapOptions,
    estimate: &EstimateConfig,
    source: FrameSource<'_>,
    progress: &(dyn Fn(Stage<'_>) + Sync),
) -> Result<Vec<RunOutput>> {
    let (maps, rows, truth) = match source {
        FrameSource::Synthesize => synthesize_and_localize(scenario, methods, options, estimate, progress)?,
        FrameSource::Datasets(dir) => {
            let (mapping, evaluation) = scenario_datasets(scenario, dir)?;
            let localizers = build_maps_and_extractors(&mapping, methods, options, progress)?
                .into_iter()
                .map(|(map, extractor)| {
                    Localizer::with_extractor(map, estimate.clone(), extractor)
                        .map_err(|e| localize_err("localize", e))
                })
                .collect::<Result<Vec<_>>>()?;
            let (rows, truth) = localize_datasets_with_truth(&localizers, &evaluation, progress)?;
            (localizers, rows, truth)
        }
    };
    maps.into_iter()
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

/// The mapping and the evaluation datasets of `scenario` in `dir`, in the scenario's order.
fn scenario_datasets(scenario: &Scenario, dir: &Path) -> Result<(Vec<PathBuf>, Vec<PathBuf>)> {
    let mut mapping = Vec::new();
    let mut evaluation = Vec::new();
    for plan in scenario.runs()? {
        let path = [koala_synth::dataset::DatasetFormat::Mcap, koala_synth::dataset::DatasetFormat::Folder]
            .into_iter()
            .map(|f| crate::synth::run_path(dir, &plan.name, f))
            .find(|p| p.exists())
            .ok_or_else(|| {
                ScenarioError::Selection(format!(
                    "{}: no dataset of run `{}` (neither {}.mcap nor a folder {0}/{1}); write them with \
                     `koala synth --scenario {} --out {0}`",
                    dir.display(),
                    plan.name,
                    plan.name,
                    scenario.name
                ))
            })?;
        // The metadata alone: the full check comes when the dataset is read.
        let meta = koala_synth::dataset::read_meta(&path)?;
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

type Localized = (Vec<Localizer>, Vec<Vec<PredictionRow>>, Vec<TruthRow>);

fn synthesize_and_localize(
    scenario: &Scenario,
    methods: &[Method],
    options: &MapOptions,
    estimate: &EstimateConfig,
    progress: &(dyn Fn(Stage<'_>) + Sync),
) -> Result<Localized> {
    let world = World::new(scenario)?;
    let cal = pixel_calibration(&world.camera.calibration());
    let plans = scenario.runs()?;
    let (mut builders, extractors) = new_builders(methods, options, &cal)?;
    for (run_no, plan) in plans.iter().enumerate().filter(|(_, p)| p.kind == RunKind::Mapping) {
        let run = PreparedRun::new(scenario, &world.camera, plan.clone())?;
        let poses: Vec<Option<Pose2>> = run
            .frame_indices
            .iter()
            .map(|&k| run.recorded_pose(&world.camera, world.camera.frame_time_s(k)))
            .collect();
        let with_pose: Vec<(u64, Pose2)> =
            run.frame_indices.iter().zip(&poses).filter_map(|(&k, p)| p.map(|p| (k, p))).collect();
        let track: Vec<Pose2> = with_pose.iter().map(|(_, p)| *p).collect();
        let keep = remove_outliers(&track, &options.outliers).map_err(|e| localize_err("map.outliers", e))?;
        let frames: Vec<(u64, Pose2)> = with_pose
            .into_iter()
            .zip(keep)
            .filter_map(|(f, k)| k.then_some(f))
            .step_by(options.frame_step.max(1))
            .collect();
        progress(Stage::Started { what: "map", run: &plan.name, total: frames.len() as u64 });
        let mut done = 0;
        for batch in frames.chunks(BATCH_FRAMES) {
            let rendered = render_batch(&world, &run, plan, batch.iter().map(|(k, _)| *k))?;
            let pending: Vec<PendingFrame> = rendered
                .into_iter()
                .zip(batch)
                .map(|((_, _, rgb), (k, p))| PendingFrame {
                    rgb,
                    world_from_camera: *p,
                    frame_id: frame_id(run_no, *k),
                })
                .collect();
            add_batch(&mut builders, &extractors, &cal, &pending)?;
            done += batch.len() as u64;
            progress(Stage::Advanced { done });
        }
    }
    progress(Stage::Clustering);
    let localizers = builders
        .into_iter()
        .zip(extractors)
        .map(|(b, extractor)| {
            let map = b.finish().map_err(|e| localize_err("map", e))?;
            Localizer::with_extractor(map, estimate.clone(), extractor)
                .map_err(|e| localize_err("localize", e))
        })
        .collect::<Result<Vec<_>>>()?;
    let mut rows: Vec<Vec<PredictionRow>> = vec![Vec::new(); localizers.len()];
    let mut truth = Vec::new();
    for plan in plans.iter().filter(|p| p.kind == RunKind::Evaluation) {
        let run = PreparedRun::new(scenario, &world.camera, plan.clone())?;
        progress(Stage::Started { what: "localize", run: &plan.name, total: run.frame_indices.len() as u64 });
        let mut done = 0u64;
        for batch in run.frame_indices.chunks(BATCH_FRAMES) {
            let rendered = render_batch(&world, &run, plan, batch.iter().copied())?;
            for (k, exact, _) in &rendered {
                truth.push(TruthRow {
                    run: plan.name.clone(),
                    group: plan.group.clone(),
                    index: *k,
                    truth: *exact,
                });
            }
            let frames: Vec<(u64, f64, Vec<u8>)> =
                rendered.into_iter().map(|(k, _, rgb)| (k, world.camera.frame_time_s(k), rgb)).collect();
            for (all, new) in
                rows.iter_mut().zip(localize_batch(&localizers, &cal, &plan.name, plan.seed, &frames)?)
            {
                all.extend(new);
            }
            done += frames.len() as u64;
            progress(Stage::Advanced { done });
        }
    }
    Ok((localizers, rows, truth))
}

/// Renders frames of a run in parallel: (index, exact `world_from_camera`, rgb).
fn render_batch(
    world: &World,
    run: &PreparedRun,
    plan: &RunPlan,
    indices: impl Iterator<Item = u64>,
) -> Result<Vec<(u64, Pose2, Vec<u8>)>> {
    let indices: Vec<u64> = indices.collect();
    let floor = world.floor_for(plan);
    let chunk = indices.len().div_ceil(rayon::current_num_threads().max(1)).max(1);
    Ok(indices
        .par_chunks(chunk)
        .map(|task| {
            let mut cache = world.camera.tile_cache(Arc::clone(floor));
            task.iter()
                .map(|&k| {
                    let frame = run.render_frame_with(&world.camera, &mut cache, k, false);
                    (k, pose3(frame.world_from_camera), frame.rgb)
                })
                .collect::<Vec<_>>()
        })
        .collect::<Vec<_>>()
        .into_iter()
        .flatten()
        .collect())
}

/// The four image corners of a frame in the world, for footprint plots.
pub fn footprint(cal: &PixelCalibration, world_from_camera: &Pose2) -> [[f64; 2]; 4] {
    let (w, h) = (f64::from(cal.width_px) - 0.5, f64::from(cal.height_px) - 0.5);
    [[-0.5, -0.5], [w, -0.5], [w, h], [-0.5, h]].map(|px| {
        let p = cal.pixel_to_camera(px);
        let q = world_from_camera * nalgebra::Point2::new(p[0], p[1]);
        [q.x, q.y]
    })
}

/// Writes the plots of a run: one trajectory plot per evaluation run (`trajectory-RUN.png`)
/// and a map view of the first localized frame (`map-view.png`). Returns the files written.
pub fn plot_run(out_dir: &Path, output: &RunOutput) -> Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    let mut runs: Vec<&str> = output.truth.iter().map(|t| t.run.as_str()).collect();
    runs.dedup();
    let by_key: BTreeMap<(&str, u64), &PredictionRow> =
        output.predictions.iter().map(|r| ((r.run.as_str(), r.index), r)).collect();
    for run in &runs {
        let rows: Vec<&TruthRow> = output.truth.iter().filter(|t| t.run == *run).collect();
        let truth: Vec<[f64; 2]> =
            rows.iter().map(|t| [t.truth.translation.x, t.truth.translation.y]).collect();
        let predicted: Vec<Option<[f64; 2]>> = rows
            .iter()
            .map(|t| by_key.get(&(t.run.as_str(), t.index)).and_then(|r| r.predicted).map(|p| [p[0], p[1]]))
            .collect();
        let path = out_dir.join(format!("trajectory-{run}.png"));
        crate::plot::trajectory(&path, &truth, &predicted)?;
        written.push(path);
    }
    let map = output.localizer.map();
    let shown = output
        .truth
        .iter()
        .find(|t| by_key.get(&(t.run.as_str(), t.index)).is_some_and(|r| r.predicted.is_some()))
        .or_else(|| output.truth.first());
    if let Some(t) = shown {
        let points: Vec<[f64; 2]> = map.keypoints.iter().map(|k| k.position_in_world_m).collect();
        let estimate = by_key.get(&(t.run.as_str(), t.index)).and_then(|r| r.predicted).map(pose3);
        let matches =
            by_key.get(&(t.run.as_str(), t.index)).map(|r| r.matched_map_points.clone()).unwrap_or_default();
        let path = out_dir.join("map-view.png");
        crate::plot::map_view(
            &path,
            &points,
            &matches,
            estimate.map(|e| footprint(&map.calibration, &e)),
            footprint(&map.calibration, &t.truth),
        )?;
        written.push(path);
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(run: &str, predicted: Option<[f64; 3]>) -> PredictionRow {
        PredictionRow {
            run: run.into(),
            index: 0,
            t_s: 0.0,
            predicted,
            keypoints: 5,
            matches: 4,
            inliers: 3,
            failure: if predicted.is_some() { String::new() } else { "too-few-matches".into() },
            extract_ms: 1.0,
            knn_ms: 0.1,
            ransac_ms: 0.1,
            matched_map_points: Vec::new(),
        }
    }

    fn truth(run: &str, group: &str) -> TruthRow {
        TruthRow { run: run.into(), group: group.into(), index: 0, truth: pose3([0.0; 3]) }
    }

    #[test]
    fn predictions_with_duplicate_non_finite_or_unknown_rows_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p.csv");
        let rows = [row("r1", Some([1.0, 2.0, 0.5])), PredictionRow { index: 1, ..row("r1", None) }];
        write_predictions(&path, &rows).unwrap();
        assert_eq!(read_predictions(&path).unwrap().len(), 2);
        let good = std::fs::read_to_string(&path).unwrap();
        let second = good.lines().nth(1).unwrap().to_owned();
        let cases = [
            (format!("{good}{second}\n"), "line 4: a second row for run `r1` frame 0 (the first is line 2)"),
            (good.replacen(",1.000000000,", ",NaN,", 1), "line 2: field `x_m` is not finite: `NaN`"),
            (good.replacen(",0.500000000,", ",inf,", 1), "line 2: field `yaw_rad` is not finite: `inf`"),
        ];
        for (text, want) in cases {
            std::fs::write(&path, text).unwrap();
            let e = read_predictions(&path).unwrap_err().to_string();
            assert!(e.contains(want) && e.contains("p.csv"), "expected `{want}` in `{e}`");
        }
        // A prediction for a frame no dataset has is not dropped silently.
        let e = evaluate("s", "m", None, &rows, &[truth("r1", "")]).unwrap_err().to_string();
        assert!(
            e.contains("1 predictions have no frame in the datasets, the first for run `r1` frame 1"),
            "{e}"
        );
    }

    #[test]
    fn the_comparison_table_has_every_reports_area_groups() {
        // One method evaluated on area `a` only, the other on `a` and `b`.
        let only_a = evaluate("s", "one", None, &[row("r1", Some([0.0; 3]))], &[truth("r1", "a")]).unwrap();
        let both = evaluate(
            "s",
            "two",
            None,
            &[row("r1", None), row("r2", Some([0.0; 3]))],
            &[truth("r1", "a"), truth("r2", "b")],
        )
        .unwrap();
        let table = Report::comparison_markdown(&[only_a, both]);
        let lines: Vec<&str> = table.lines().filter(|l| l.starts_with('|')).collect();
        assert!(lines[0].ends_with("| TSR a | TSR b |"), "{table}");
        assert!(lines[2].starts_with("| one |") && lines[2].ends_with("| 100.0 % | — |"), "{table}");
        assert!(lines[3].starts_with("| two |") && lines[3].ends_with("| 0.0 % | 100.0 % |"), "{table}");
    }
}

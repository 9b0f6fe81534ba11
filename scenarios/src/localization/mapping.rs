//! Building maps: the one loop over mapping runs, whatever their [`RunSource`], with outlier
//! removal on the recorded poses (the paper's, or against the local motion of the
//! motion-capture stream) and every method's map built in one pass.

use std::path::{Path, PathBuf};

use koala_localize::geometry::{OutlierConfig, OutlierMethod, TrackSample, Verdict};
use koala_localize::{
    DescriptorSet, Extractor, ExtractorOptions, Features, Keypoint, Map, MapBuilder, MapConfig, MapFrame,
    MapPart, Method, PixelCalibration, Pose2, RgbImageView,
};
use koala_synth::SynthError;
use koala_synth::dataset::DatasetReader;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::checkpoint::Checkpoints;
use super::source::{DatasetRun, RunSource, mocap_track};
use super::{Stage, localize_err, run_error};
use crate::error::{Result, ScenarioError};
use crate::synth::pose3;

/// Map-building options.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MapOptions {
    /// Clustering and merging.
    pub map: MapConfig,
    /// Outlier removal on the recorded mapping poses. Default [`OutlierMethod::LocalMotion`],
    /// on the motion-capture stream where the run has one (see [`frame_verdicts`]); the paper's
    /// sliding window (α = 0.8) on the frames' poses is [`OutlierConfig::paper`].
    pub outliers: OutlierConfig,
    /// Use every n-th mapping frame (after the scenario's own stride). Default 1.
    pub frame_step: usize,
    /// Where the learned methods' models are and how they run (not part of a scenario file);
    /// `None`: [`ExtractorOptions::default`].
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
            None => ExtractorOptions::default(),
        };
        method.extractor_with(cal, &options).map_err(|e| localize_err(method.name(), e))
    }
}

/// The outlier verdict on each frame, given as (time, recorded pose), of a run whose
/// motion-capture stream is `mocap` (empty if it has none). The paper's window-mean test runs
/// on the frames' poses. The local-motion test runs on the motion-capture stream where there is
/// one, and a frame then takes the verdict of the two samples its recorded pose was
/// interpolated from (the first one not kept, if any; past the stream's ends, its nearest
/// sample's); without a stream, or with one whose times do not cover the frames' (within
/// [`STREAM_SLACK_S`]), it runs on the frames' poses.
pub(crate) fn frame_verdicts(
    frames: &[(f64, Pose2)],
    mocap: &[TrackSample],
    cfg: &OutlierConfig,
) -> std::result::Result<Vec<Verdict>, koala_localize::LocalizeError> {
    let track: Vec<TrackSample> = frames
        .iter()
        .map(|(t_s, p)| TrackSample {
            t_s: *t_s,
            x_m: p.translation.x,
            y_m: p.translation.y,
            yaw_rad: p.rotation.angle(),
        })
        .collect();
    // A stream on another time base than the frames (a TUM file in epoch seconds) would give
    // every frame the verdict of its end: then the frames' own poses are tested instead.
    let within = |t: f64| {
        mocap.first().is_some_and(|m| t >= m.t_s - STREAM_SLACK_S)
            && mocap.last().is_some_and(|m| t <= m.t_s + STREAM_SLACK_S)
    };
    if cfg.method == OutlierMethod::WindowMean || !track.iter().all(|f| within(f.t_s)) {
        return cfg.verdicts(&track);
    }
    let stream = cfg.verdicts(mocap)?;
    Ok(track
        .iter()
        .map(|f| {
            let after = mocap.partition_point(|m| m.t_s <= f.t_s);
            // The samples the pose was interpolated from: the one at or before the frame and
            // the one after it, unless the frame lies on a sample (the next has no weight).
            let on_sample = after > 0 && mocap[after - 1].t_s == f.t_s;
            let next = (!on_sample && after < mocap.len()).then_some(after);
            [after.checked_sub(1), next]
                .into_iter()
                .flatten()
                .map(|i| stream[i])
                .find(|v| !v.kept())
                .unwrap_or(Verdict::Keep)
        })
        .collect())
}

/// How far, seconds, a frame may lie outside its run's motion-capture stream for the stream
/// to be taken as the frames' clock (a stream starts and ends within a sample or two of them).
const STREAM_SLACK_S: f64 = 0.1;

/// Frame ids in a map: the run's position in the high bits, the frame index in the low ones.
fn frame_id(run: usize, index: u64) -> u64 {
    ((run as u64) << 40) | (index & ((1 << 40) - 1))
}

/// The recorded pose of every frame of a mapping dataset (`pose3` of
/// `world_from_camera_recorded`), and which survive the paper's outlier removal. A frame
/// without a recorded pose is an error naming the dataset: `needs` says who needs poses;
/// `context` prefixes an outlier-removal error. (The SIM training export uses it; maps leave
/// such frames out instead, see [`build_maps`].)
pub(crate) fn recorded_poses(
    reader: &DatasetReader,
    path: &Path,
    outliers: &OutlierConfig,
    needs: &str,
    context: &str,
) -> Result<(Vec<Pose2>, Vec<bool>)> {
    let mut timed = Vec::new();
    for frame in reader.poses() {
        let recorded = frame.world_from_camera_recorded.ok_or_else(|| {
            SynthError::dataset(
                path,
                format!("frame {} has no recorded pose: {needs} needs poses", frame.index),
            )
        })?;
        timed.push((frame.t_s, pose3(recorded)));
    }
    let verdicts =
        frame_verdicts(&timed, &mocap_track(reader)?, outliers).map_err(|e| localize_err(context, e))?;
    Ok((timed.into_iter().map(|(_, p)| p).collect(), verdicts.into_iter().map(Verdict::kept).collect()))
}

/// Builds a map from mapping datasets on disk. Frames without a recorded pose are left out
/// (and reported through `progress`); outliers among the rest are removed per run before any
/// image is decoded.
pub fn build_map_from_datasets(
    paths: &[PathBuf],
    method: Method,
    options: &MapOptions,
    progress: &(dyn Fn(Stage<'_>) + Sync),
) -> Result<Map> {
    let mut maps = build_maps_from_datasets(paths, &[method], options, progress)?;
    maps.pop().ok_or_else(|| ScenarioError::option("--method", "no method was given"))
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
    let sources = paths
        .iter()
        .map(|p| Ok(Box::new(DatasetRun::open(p)?) as Box<dyn RunSource>))
        .collect::<Result<Vec<_>>>()?;
    let extractors = extractors_for(methods, options, &sources)?;
    build_maps(&sources, &extractors, options, None, progress)
}

/// One extractor per method (models loaded once), for the first mapping run's calibration.
pub(crate) fn extractors_for(
    methods: &[Method],
    options: &MapOptions,
    sources: &[Box<dyn RunSource + '_>],
) -> Result<Vec<Extractor>> {
    if methods.is_empty() {
        return Err(ScenarioError::option("--method", "no method to build a map for"));
    }
    let first =
        sources.first().ok_or_else(|| ScenarioError::input("mapping runs", "a map needs at least one"))?;
    methods.iter().map(|m| options.extractor(*m, first.calibration())).collect()
}

/// Frames a mapping run will extract, about (before outlier removal): for progress.
pub(crate) fn mapping_frames(source: &dyn RunSource, options: &MapOptions) -> u64 {
    let posed = source.frames().iter().filter(|f| f.recorded.is_some()).count();
    posed.div_ceil(options.frame_step.max(1)) as u64
}

/// The one map-building loop: every mapping run of `sources` in order, one map per extractor
/// (each extractor's method and models) built in the same pass.
///
/// Per run: frames without a recorded pose cannot be placed and are left out (a
/// [`Stage::Unposed`] says how many; a run with no posed frame at all is an error), the paper's
/// outlier removal runs on the recorded track, then every `frame_step`-th kept frame is
/// extracted and placed. Each run's placed keypoints become one [`MapPart`] per method, which
/// joins the map in run order; with `checkpoints`, a run whose parts are checkpointed is read
/// back instead of extracted, and a newly finished run's parts are checkpointed. The maps are
/// the same bytes either way.
pub(crate) fn build_maps(
    sources: &[Box<dyn RunSource + '_>],
    extractors: &[Extractor],
    options: &MapOptions,
    checkpoints: Option<&Checkpoints>,
    progress: &(dyn Fn(Stage<'_>) + Sync),
) -> Result<Vec<Map>> {
    let first =
        sources.first().ok_or_else(|| ScenarioError::input("mapping runs", "a map needs at least one"))?;
    let cal = first.calibration().clone();
    let mut builders: Vec<MapBuilder> = extractors
        .iter()
        .map(|e| {
            MapBuilder::with_extractor(e.clone(), cal.clone(), options.map.clone())
                .map_err(|e| localize_err("map", e))
        })
        .collect::<Result<_>>()?;
    for (run_no, source) in sources.iter().enumerate() {
        if *source.calibration() != cal {
            return Err(run_error(source.origin(), "its calibration differs from the first mapping run's"));
        }
        let resumed = match checkpoints {
            Some(c) => c.load_parts(source.name())?,
            None => None,
        };
        let parts = match resumed {
            Some(parts) => {
                let frames = parts.first().map_or(0, |p| p.frame_ids.len() as u64);
                progress(Stage::Resumed { what: "map", run: source.name(), frames });
                parts
            }
            None => {
                let mut parts = map_run(source.as_ref(), run_no, &builders, extractors, options, progress)?;
                if let Some(c) = checkpoints {
                    c.save_parts(source.name(), &mut parts)?;
                }
                parts
            }
        };
        for (b, part) in builders.iter_mut().zip(parts) {
            b.add_part(part).map_err(|e| localize_err("map", e))?;
        }
    }
    progress(Stage::Clustering);
    builders.into_iter().map(|b| b.finish().map_err(|e| localize_err("map", e))).collect()
}

/// Extracts and places one mapping run's frames (`run_no`: its position among the mapping
/// runs, which its frame ids carry): one part per builder's method.
pub(super) fn map_run(
    source: &dyn RunSource,
    run_no: usize,
    like: &[MapBuilder],
    extractors: &[Extractor],
    options: &MapOptions,
    progress: &(dyn Fn(Stage<'_>) + Sync),
) -> Result<Vec<MapPart>> {
    let mut builders: Vec<MapBuilder> = like.iter().map(MapBuilder::empty_like).collect();
    let cal = source.calibration();
    let frames = source.frames();
    let posed: Vec<(usize, Pose2)> =
        frames.iter().enumerate().filter_map(|(i, f)| f.recorded.map(|p| (i, p))).collect();
    if posed.is_empty() && !frames.is_empty() {
        return Err(run_error(source.origin(), "no frame has a recorded pose: a map needs poses"));
    }
    if posed.len() < frames.len() {
        progress(Stage::Unposed { run: source.name(), frames: (frames.len() - posed.len()) as u64 });
    }
    let timed: Vec<(f64, Pose2)> = posed.iter().map(|&(i, p)| (frames[i].t_s, p)).collect();
    let verdicts = frame_verdicts(&timed, source.mocap(), &options.outliers)
        .map_err(|e| localize_err("map.outliers", e))?;
    let count = |v: Verdict| verdicts.iter().filter(|&&x| x == v).count() as u64;
    progress(Stage::Outliers {
        run: source.name(),
        method: options.outliers.method,
        frames: verdicts.len() as u64,
        position: count(Verdict::Position),
        heading: count(Verdict::Heading),
    });
    let kept: Vec<(usize, Pose2)> = posed
        .into_iter()
        .zip(verdicts)
        .filter_map(|(f, v)| v.kept().then_some(f))
        .step_by(options.frame_step.max(1))
        .collect();
    let positions: Vec<usize> = kept.iter().map(|(i, _)| *i).collect();
    progress(Stage::Started { what: "map", run: source.name(), total: positions.len() as u64 });
    let mut done = 0u64;
    source.for_each_batch(&positions, &mut |(batch, rgb)| {
        // Batches come in order, so this one is the next stretch of `kept`.
        let poses = &kept[done as usize..done as usize + batch.len()];
        let pending: Vec<PendingFrame> = poses
            .iter()
            .zip(rgb)
            .map(|(&(p, world_from_camera), rgb)| PendingFrame {
                rgb,
                world_from_camera,
                frame_id: frame_id(run_no, frames[p].index),
            })
            .collect();
        add_batch(&mut builders, extractors, cal, &pending, source.origin())?;
        done += pending.len() as u64;
        progress(Stage::Advanced { done });
        Ok(())
    })?;
    Ok(builders.into_iter().map(MapBuilder::into_part).collect())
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
    origin: &Path,
) -> Result<()> {
    let views: Vec<MapFrame<'_>> = batch
        .iter()
        .map(|f| {
            let image = RgbImageView::new(cal.width_px, cal.height_px, &f.rgb)
                .ok_or_else(|| run_error(origin, "a frame's size does not match the calibration"))?;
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

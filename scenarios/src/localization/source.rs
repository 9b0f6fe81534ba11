//! Where the runner's frames come from: a dataset on disk ([`DatasetRun`]) or a scenario's run
//! rendered in memory ([`RenderedRun`]). Both are a [`RunSource`], so building maps
//! (`mapping.rs`) and localizing (`localizing.rs`) each have one loop, and the two front ends
//! cannot differ: the same frames, poses, seeds and batches reach the localizer either way.

use std::path::{Path, PathBuf};

use koala_localize::geometry::TrackSample;
use koala_localize::{PixelCalibration, Pose2};
use koala_synth::dataset::{DatasetReader, decode_frame};
use rayon::prelude::*;

use super::{BATCH_FRAMES, pixel_calibration};
use crate::error::Result;
use crate::render_pool::RenderPool;
use crate::scenario::{RunPlan, Scenario};
use crate::synth::{PreparedRun, World, pose3};

/// One frame's time and poses, known before its image is read or rendered.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct FrameInfo {
    /// Frame index in its run.
    pub index: u64,
    /// Timestamp, seconds from the start of the run.
    pub t_s: f64,
    /// The recorded `world_from_camera` (motion capture), when the frame has one.
    pub recorded: Option<Pose2>,
    /// The exact `world_from_camera`, when known (simulated runs).
    pub exact: Option<Pose2>,
}

/// The images of a batch of frames: their positions in [`RunSource::frames`] and their 8-bit
/// RGB pixels, in the same order.
pub(crate) type Batch<'a> = (&'a [usize], Vec<Vec<u8>>);

/// What a run source knows before any image: the run, its calibration and its frames.
#[derive(Clone, Debug)]
pub(crate) struct RunInfo {
    /// The run's name.
    name: String,
    /// The run's seed (RANSAC's per-frame seeds derive from it).
    seed: u64,
    /// The run's group (an evaluation run's area), empty when unknown.
    group: String,
    /// The localizer's calibration of the run's images.
    calibration: PixelCalibration,
    /// What an error about this run names: the dataset, or the scenario and run.
    origin: PathBuf,
    /// Every frame, in order.
    frames: Vec<FrameInfo>,
    /// The motion-capture stream the recorded poses were interpolated from, in time order
    /// (from time 0, as datasets keep it); empty when the source has none.
    mocap: Vec<TrackSample>,
}

/// A run's frames, from wherever they come.
pub(crate) trait RunSource {
    /// The run, its calibration and its frames.
    fn info(&self) -> &RunInfo;

    /// The run's name.
    fn name(&self) -> &str {
        &self.info().name
    }
    /// The run's seed (RANSAC's per-frame seeds derive from it).
    fn seed(&self) -> u64 {
        self.info().seed
    }
    /// The run's group, empty when unknown.
    fn group(&self) -> &str {
        &self.info().group
    }
    /// The localizer's calibration of the run's images.
    fn calibration(&self) -> &PixelCalibration {
        &self.info().calibration
    }
    /// What an error about this run names.
    fn origin(&self) -> &Path {
        &self.info().origin
    }
    /// The motion-capture stream, in time order; empty when the source has none.
    fn mocap(&self) -> &[TrackSample] {
        &self.info().mocap
    }

    /// Every frame, in order.
    fn frames(&self) -> &[FrameInfo] {
        &self.info().frames
    }

    /// Hands `sink` the images of the frames at `positions` (indices into
    /// [`RunSource::frames`], increasing), [`BATCH_FRAMES`] at a time and in order; each batch
    /// is decoded or rendered in parallel.
    fn for_each_batch(
        &self,
        positions: &[usize],
        sink: &mut dyn FnMut(Batch<'_>) -> Result<()>,
    ) -> Result<()>;
}

/// A run on disk: an MCAP or folder dataset, koala's or imported.
pub(crate) struct DatasetRun {
    reader: DatasetReader,
    info: RunInfo,
}

/// A dataset's motion-capture stream as the outlier test takes it (empty when it has none).
pub(crate) fn mocap_track(reader: &DatasetReader) -> Result<Vec<TrackSample>> {
    Ok(reader
        .mocap()?
        .iter()
        .map(|m| TrackSample { t_s: m.t_s, x_m: m.x_m, y_m: m.y_m, yaw_rad: m.yaw_rad })
        .collect())
}

impl DatasetRun {
    /// Opens a dataset; its poses are read here, its images only by
    /// [`RunSource::for_each_batch`].
    pub(crate) fn open(path: &Path) -> Result<Self> {
        let reader = DatasetReader::open(path)?;
        let meta = reader.meta();
        let frames = reader
            .poses()
            .iter()
            .map(|p| FrameInfo {
                index: p.index,
                t_s: p.t_s,
                recorded: p.world_from_camera_recorded.map(pose3),
                exact: p
                    .world_from_camera_exact
                    .iter()
                    .all(|v| v.is_finite())
                    .then(|| pose3(p.world_from_camera_exact)),
            })
            .collect();
        let info = RunInfo {
            name: meta.run_name.clone(),
            seed: meta.seed,
            group: group_of(&meta.scenario_toml, &meta.run_name),
            calibration: pixel_calibration(&meta.calibration),
            origin: path.to_owned(),
            frames,
            mocap: mocap_track(&reader)?,
        };
        Ok(Self { reader, info })
    }
}

impl RunSource for DatasetRun {
    fn info(&self) -> &RunInfo {
        &self.info
    }

    fn for_each_batch(
        &self,
        positions: &[usize],
        sink: &mut dyn FnMut(Batch<'_>) -> Result<()>,
    ) -> Result<()> {
        let mut flush = |start: usize, pending: &mut Vec<koala_synth::dataset::FrameRecord>| -> Result<()> {
            let rgb = pending
                .par_iter()
                .map(|f| Ok(decode_frame(&self.info.origin, f.index, &f.image)?))
                .collect::<Result<Vec<_>>>()?;
            let n = pending.len();
            pending.clear();
            sink((&positions[start..start + n], rgb))
        };
        let mut pending = Vec::with_capacity(BATCH_FRAMES);
        let mut next = 0usize;
        // Every frame is read (and so checked), the wanted ones kept.
        for (i, frame) in self.reader.frames().enumerate() {
            let frame = frame?;
            if positions.get(next) != Some(&i) {
                continue;
            }
            next += 1;
            pending.push(frame);
            if pending.len() == BATCH_FRAMES {
                flush(next - BATCH_FRAMES, &mut pending)?;
            }
        }
        if !pending.is_empty() {
            flush(next - pending.len(), &mut pending)?;
        }
        Ok(())
    }
}

/// The group of a run (an evaluation run's area, a mapping cell's mapping group), from the
/// scenario a dataset carries, as [`RunPlan::group`] gives it; empty when unknown.
fn group_of(scenario_toml: &str, run: &str) -> String {
    let Ok(s) = Scenario::from_toml_str(scenario_toml, Path::new("dataset metadata")) else {
        return String::new();
    };
    let plans = s.runs().unwrap_or_default();
    plans.into_iter().find(|p| p.name == run).map(|p| p.group).unwrap_or_default()
}

/// A scenario's run rendered in memory, exactly as `koala synth` would write it: the same
/// images and poses (a dataset stores times in nanoseconds and orientations as quaternions,
/// so its poses equal these to within rounding).
pub(crate) struct RenderedRun<'a> {
    world: &'a World,
    run: PreparedRun,
    info: RunInfo,
}

impl<'a> RenderedRun<'a> {
    /// Prepares the run's path and motion capture; nothing is rendered yet.
    pub(crate) fn new(scenario: &Scenario, world: &'a World, plan: &RunPlan) -> Result<Self> {
        let camera = &world.camera;
        let run = PreparedRun::new(scenario, camera, plan.clone())?;
        let frames = run
            .frame_indices
            .iter()
            .map(|&index| {
                let t_s = camera.frame_time_s(index);
                FrameInfo {
                    index,
                    t_s,
                    recorded: run.recorded_pose(camera, t_s),
                    exact: Some(pose3(camera.world_from_camera_at(&run.trajectory, index))),
                }
            })
            .collect();
        let info = RunInfo {
            name: plan.name.clone(),
            seed: plan.seed,
            group: plan.group.clone(),
            calibration: pixel_calibration(&camera.calibration()),
            origin: PathBuf::from(format!("scenario `{}`, run `{}`", scenario.name, plan.name)),
            frames,
            // As `koala synth` writes it: from the dataset's time 0.
            mocap: run
                .mocap
                .iter()
                .filter(|m| m.t_s >= 0.0)
                .map(|m| TrackSample { t_s: m.t_s, x_m: m.x_m, y_m: m.y_m, yaw_rad: m.yaw_rad })
                .collect(),
        };
        Ok(Self { world, run, info })
    }
}

impl RunSource for RenderedRun<'_> {
    fn info(&self) -> &RunInfo {
        &self.info
    }

    fn for_each_batch(
        &self,
        positions: &[usize],
        sink: &mut dyn FnMut(Batch<'_>) -> Result<()>,
    ) -> Result<()> {
        let camera = &self.world.camera;
        // The caches outlive the batches: consecutive frames share most of their tiles.
        let pool = RenderPool::new(camera, self.world.floor_for(&self.run.plan));
        for batch in positions.chunks(BATCH_FRAMES) {
            let indices: Vec<u64> = batch.iter().map(|&p| self.info.frames[p].index).collect();
            let rgb =
                pool.map(&indices, |cache, k| Ok(self.run.render_frame_with(camera, cache, k, false).rgb))?;
            sink((batch, rgb))?;
        }
        Ok(())
    }
}

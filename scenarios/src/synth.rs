//! The dataset runner: expands a scenario into runs and writes one dataset per run.
//!
//! Determinism: every frame is a pure function of (scenario, run, frame index), so frames are
//! rendered in parallel on any number of threads and written in index order: the bytes do not
//! depend on `jobs`. Runs are dealt to shards round-robin by their position in the scenario, so
//! the union of `--shard i/n` for all i is the unsharded output. Each run is written to a
//! temporary name and renamed when complete; an interrupted synth resumes by skipping runs
//! whose final file exists.

use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::sync::Arc;

use koala_synth::camera::{Camera, Frame, FrameRequest};
use koala_synth::dataset::{
    DatasetFormat, DatasetReader, DatasetWriter, FrameRecord, MocapRecord, RunKind, RunMeta, encode_rgb,
    is_complete,
};
use koala_synth::mocap::{MocapSample, interpolate_pose, simulate_mocap};
use koala_synth::rng::derive_seed;
use koala_synth::trajectory::Trajectory;
use koala_synth::{Floor, SynthError, TileCache};
use nalgebra::{Isometry2, Vector2};

use crate::error::{Result, ScenarioError};
use crate::render_pool::{FRAMES_PER_TASK, RenderPool};
use crate::scenario::{RunPath, RunPlan, Scenario};

/// `--shard i/n`: write only the runs whose position `p` in the scenario has `p % n == i`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    /// This shard, `0..count`.
    pub index: u32,
    /// Number of shards, ≥ 1.
    pub count: u32,
}

impl FromStr for Shard {
    type Err = ScenarioError;

    fn from_str(s: &str) -> Result<Self> {
        let bad =
            || ScenarioError::option("--shard", format!("`{s}`: expected I/N with 0 <= I < N, e.g. 0/4"));
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let index: u32 = i.trim().parse().map_err(|_| bad())?;
        let count: u32 = n.trim().parse().map_err(|_| bad())?;
        if count == 0 || index >= count {
            return Err(bad());
        }
        Ok(Self { index, count })
    }
}

/// What to write and how.
#[derive(Clone, Debug)]
pub struct SynthOptions {
    /// Output folder: one dataset per run inside it.
    pub out_dir: PathBuf,
    /// Container, overriding the scenario's `dataset.format`.
    pub format: Option<DatasetFormat>,
    /// Only these runs (empty = all).
    pub runs: Vec<String>,
    /// Only this shard.
    pub shard: Option<Shard>,
    /// Worker threads (None = all cores).
    pub jobs: Option<usize>,
    /// Regenerate runs whose output exists instead of skipping them.
    pub overwrite: bool,
}

/// Progress events, for progress bars.
#[derive(Clone, Debug)]
pub enum Progress<'a> {
    /// A run starts: `frames` will be written.
    RunStarted {
        /// Run name.
        run: &'a str,
        /// Frames in the run.
        frames: u64,
    },
    /// `done` of the run's frames are written.
    Frames {
        /// Run name.
        run: &'a str,
        /// Frames written so far.
        done: u64,
    },
    /// A run is complete (written now, or found complete and skipped).
    RunFinished {
        /// The run's summary.
        summary: &'a RunSummary,
    },
}

/// What happened to one run.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSummary {
    /// Run name.
    pub name: String,
    /// Mapping or evaluation.
    pub kind: RunKind,
    /// The dataset's final path.
    pub path: PathBuf,
    /// Frames in the run.
    pub frames: u64,
    /// True when the run was already complete and was skipped.
    pub skipped: bool,
}

/// The runs `options` selects, in scenario order.
pub fn select_runs(scenario: &Scenario, options: &SynthOptions) -> Result<Vec<RunPlan>> {
    let all = scenario.runs()?;
    for wanted in &options.runs {
        if !all.iter().any(|r| &r.name == wanted) {
            let names: Vec<&str> = all.iter().map(|r| r.name.as_str()).take(12).collect();
            return Err(ScenarioError::option(
                "--runs",
                format!(
                    "scenario `{}` has no run `{wanted}` (runs: {}{})",
                    scenario.name,
                    names.join(", "),
                    if all.len() > names.len() { ", …" } else { "" }
                ),
            ));
        }
    }
    Ok(all
        .into_iter()
        .enumerate()
        .filter(|(p, _)| options.shard.is_none_or(|s| *p as u64 % u64::from(s.count) == u64::from(s.index)))
        .filter(|(_, r)| options.runs.is_empty() || options.runs.contains(&r.name))
        .map(|(_, r)| r)
        .collect())
}

/// The final path of a run's dataset.
pub fn run_path(out_dir: &Path, run: &str, format: DatasetFormat) -> PathBuf {
    match format {
        DatasetFormat::Mcap | DatasetFormat::Ros2 => out_dir.join(format!("{run}.mcap")),
        DatasetFormat::Folder => out_dir.join(run),
    }
}

/// Everything shared by the runs of one scenario.
pub struct World {
    /// The camera.
    pub camera: Camera,
    /// The floor as mapped.
    pub floor: Arc<Floor>,
    /// The floor "weeks later", with the wear layer.
    pub worn_floor: Arc<Floor>,
}

impl World {
    /// Builds the camera and both floors of a scenario.
    pub fn new(scenario: &Scenario) -> Result<Self> {
        let camera = Camera::new(scenario.camera.clone())?;
        let floor = Floor::new(scenario.floor_seed(), scenario.floor.clone())?;
        let worn_floor = floor.clone().with_wear(scenario.wear_seed(), scenario.wear.clone())?;
        Ok(Self { camera, floor: Arc::new(floor), worn_floor: Arc::new(worn_floor) })
    }

    /// The floor a run sees.
    pub fn floor_for(&self, run: &RunPlan) -> &Arc<Floor> {
        if run.wear { &self.worn_floor } else { &self.floor }
    }
}

/// A run made ready to render: its trajectory, mocap stream and frame indices.
pub struct PreparedRun {
    /// The plan.
    pub plan: RunPlan,
    /// The exact path.
    pub trajectory: Trajectory,
    /// The recorded motion capture.
    pub mocap: Vec<MocapSample>,
    /// The frame indices to render (multiples of the stride).
    pub frame_indices: Vec<u64>,
}

impl PreparedRun {
    /// Builds the trajectory and the mocap stream of a run.
    pub fn new(scenario: &Scenario, camera: &Camera, plan: RunPlan) -> Result<Self> {
        let trajectory = match &plan.path {
            RunPath::Mapping(spec) => Trajectory::mapping(spec, derive_seed(plan.seed, "trajectory", &[]))?,
            RunPath::Evaluation(spec) => {
                Trajectory::evaluation(spec, derive_seed(plan.seed, "trajectory", &[]))?
            }
        };
        let mocap = simulate_mocap(&trajectory, &scenario.mocap, derive_seed(plan.seed, "mocap", &[]))?;
        let stride = u64::from(plan.frame_stride);
        let frame_indices =
            (0..trajectory.frame_count(camera.fps(), plan.frame_stride)).map(|k| k * stride).collect();
        Ok(Self { plan, trajectory, mocap, frame_indices })
    }

    /// Renders one frame exactly as `koala synth` does (same noise stream, same labels).
    pub fn render_frame(
        &self,
        scenario: &Scenario,
        camera: &Camera,
        cache: &mut TileCache,
        index: u64,
    ) -> Frame {
        self.render_frame_with(camera, cache, index, scenario.dataset.labels)
    }

    /// Renders one frame, with or without its label masks (the image is the same either way).
    pub fn render_frame_with(
        &self,
        camera: &Camera,
        cache: &mut TileCache,
        index: u64,
        labels: bool,
    ) -> Frame {
        let request =
            FrameRequest { index, noise_seed: derive_seed(self.plan.seed, "camera-noise", &[index]), labels };
        camera.render(cache, &self.trajectory, &request)
    }

    /// [`PreparedRun::render_frame_with`] plus the wall time of each camera stage.
    pub fn render_frame_timed(
        &self,
        camera: &Camera,
        cache: &mut TileCache,
        index: u64,
        labels: bool,
    ) -> (Frame, koala_synth::camera::StageTimes) {
        let request =
            FrameRequest { index, noise_seed: derive_seed(self.plan.seed, "camera-noise", &[index]), labels };
        camera.render_timed(cache, &self.trajectory, &request)
    }

    /// The recorded `world_from_camera` at `t_s`: mocap interpolated to the frame time,
    /// composed with the camera mount, as a real dataset's ground truth would be. `None`
    /// outside the mocap stream.
    pub fn recorded_pose(&self, camera: &Camera, t_s: f64) -> Option<Isometry2<f64>> {
        let robot_from_camera = pose3(camera.calibration().robot_from_camera);
        interpolate_pose(&self.mocap, t_s).map(|p| p.world_from_robot() * robot_from_camera)
    }

    /// Renders one frame into a dataset record: the encoded image, the exact pose, and the
    /// recorded pose.
    pub fn render_record(
        &self,
        scenario: &Scenario,
        camera: &Camera,
        cache: &mut TileCache,
        index: u64,
    ) -> Result<FrameRecord> {
        let frame = self.render_frame(scenario, camera, cache, index);
        let image = encode_rgb(&frame.rgb, frame.width_px, frame.height_px, scenario.dataset.image_format())?;
        let recorded = self.recorded_pose(camera, frame.t_s).map(|p| flat(&p));
        Ok(FrameRecord {
            index,
            t_s: frame.t_s,
            image,
            world_from_camera_exact: frame.world_from_camera,
            world_from_camera_recorded: recorded,
            class_mask: frame.class_mask,
            id_mask: frame.id_mask,
        })
    }
}

/// `[x_m, y_m, yaw_rad]` as an isometry.
pub(crate) fn pose3(p: [f64; 3]) -> Isometry2<f64> {
    Isometry2::new(Vector2::new(p[0], p[1]), p[2])
}

fn flat(p: &Isometry2<f64>) -> [f64; 3] {
    [p.translation.x, p.translation.y, p.rotation.angle()]
}

/// Writes the selected runs of a scenario. Returns one summary per selected run.
pub fn synthesize(
    scenario: &Scenario,
    options: &SynthOptions,
    progress: &(dyn Fn(Progress<'_>) + Sync),
) -> Result<Vec<RunSummary>> {
    let runs = select_runs(scenario, options)?;
    let format = options.format.unwrap_or(scenario.dataset.format);
    let _lock = crate::outputs::OutputLock::acquire(&options.out_dir)?;
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(options.jobs.unwrap_or(0))
        .build()
        .map_err(|e| ScenarioError::option("--jobs", format!("cannot start the thread pool: {e}")))?;
    let world = World::new(scenario)?;
    let scenario_toml = scenario.to_toml()?;
    let mut summaries = Vec::with_capacity(runs.len());
    for plan in runs {
        let path = run_path(&options.out_dir, &plan.name, format);
        if is_complete(&path) && !options.overwrite {
            // Resume by verification, never by the name alone: the file must read back whole
            // (CRCs, summary, end magic) as this run of this scenario, with every frame.
            let frames = trajectory_of(&plan)?.frame_count(world.camera.fps(), plan.frame_stride);
            if let Some(why) = existing_run_problem(&path, &plan, &scenario_toml, frames) {
                return Err(ScenarioError::Output {
                    path,
                    reason: format!(
                        "exists but is not this scenario's complete run `{}`: {why}; rerun with --overwrite to \
                         replace it",
                        plan.name
                    ),
                });
            }
            let summary = RunSummary { name: plan.name, kind: plan.kind, path, frames, skipped: true };
            progress(Progress::RunFinished { summary: &summary });
            summaries.push(summary);
            continue;
        }
        if path.exists() {
            remove(&path)?;
        }
        let run = PreparedRun::new(scenario, &world.camera, plan)?;
        let summary =
            pool.install(|| write_run(scenario, &world, &run, &path, format, &scenario_toml, progress))?;
        progress(Progress::RunFinished { summary: &summary });
        summaries.push(summary);
    }
    Ok(summaries)
}

/// Why the dataset at `path` is not the complete `plan` run of the scenario `scenario_toml`
/// with `frames` frames, or `None` when it is.
fn existing_run_problem(path: &Path, plan: &RunPlan, scenario_toml: &str, frames: u64) -> Option<String> {
    let reader = match DatasetReader::open(path) {
        Ok(r) => r,
        Err(e) => return Some(format!("it does not read back as a dataset ({e})")),
    };
    let meta = reader.meta();
    if meta.run_name != plan.name {
        return Some(format!("it holds the run `{}`", meta.run_name));
    }
    if meta.seed != plan.seed {
        return Some(format!(
            "it was written with the run seed {}, the scenario gives {}",
            meta.seed, plan.seed
        ));
    }
    if meta.scenario_toml != scenario_toml {
        return Some("it was written from another scenario (its recorded scenario differs)".into());
    }
    if reader.frame_count() as u64 != frames {
        return Some(format!("it holds {} frames, the run has {frames}", reader.frame_count()));
    }
    None
}

/// The exact path of a run.
fn trajectory_of(plan: &RunPlan) -> Result<Trajectory> {
    let seed = derive_seed(plan.seed, "trajectory", &[]);
    Ok(match &plan.path {
        RunPath::Mapping(spec) => Trajectory::mapping(spec, seed)?,
        RunPath::Evaluation(spec) => Trajectory::evaluation(spec, seed)?,
    })
}

fn remove(path: &Path) -> Result<()> {
    let r = if path.is_dir() { std::fs::remove_dir_all(path) } else { std::fs::remove_file(path) };
    r.map_err(|e| SynthError::io(path, e).into())
}

fn write_run(
    scenario: &Scenario,
    world: &World,
    run: &PreparedRun,
    path: &Path,
    format: DatasetFormat,
    scenario_toml: &str,
    progress: &(dyn Fn(Progress<'_>) + Sync),
) -> Result<RunSummary> {
    let camera = &world.camera;
    let floor = world.floor_for(&run.plan);
    let meta = RunMeta {
        run_name: run.plan.name.clone(),
        run_kind: run.plan.kind,
        scenario_toml: scenario_toml.to_owned(),
        koala_version: env!("CARGO_PKG_VERSION").to_owned(),
        seed: run.plan.seed,
        fps: camera.fps(),
        mocap_rate_hz: scenario.mocap.rate_hz,
        image_format: scenario.dataset.image_format(),
        calibration: camera.calibration(),
    };
    // The mocap stream starts a little before the camera (`mocap.lead_s`); a dataset's time axis
    // starts at 0, so the samples before it are not written (the recorded per-frame poses were
    // interpolated from the whole stream).
    let mocap: Vec<MocapRecord> = run
        .mocap
        .iter()
        .filter(|s| s.t_s >= 0.0)
        .map(|s| MocapRecord { t_s: s.t_s, x_m: s.x_m, y_m: s.y_m, yaw_rad: s.yaw_rad })
        .collect();
    let total = run.frame_indices.len() as u64;
    progress(Progress::RunStarted { run: &run.plan.name, frames: total });
    let mut writer = DatasetWriter::create(path, format, &meta, &mocap)?;
    let threads = rayon::current_num_threads().max(1);
    let batch = FRAMES_PER_TASK * threads * 2;
    let pool = RenderPool::new(camera, floor);
    let mut done = 0u64;
    for indices in run.frame_indices.chunks(batch) {
        let records = pool.map(indices, |cache, k| run.render_record(scenario, camera, cache, k))?;
        writer.write_frames(&records)?;
        done += records.len() as u64;
        progress(Progress::Frames { run: &run.plan.name, done });
    }
    let path = writer.finish()?;
    Ok(RunSummary { name: run.plan.name.clone(), kind: run.plan.kind, path, frames: total, skipped: false })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_parse_and_refuse_nonsense() {
        assert_eq!("1/4".parse::<Shard>().unwrap(), Shard { index: 1, count: 4 });
        for bad in ["4/4", "1", "a/2", "0/0", "-1/2"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
    }

    #[test]
    fn shards_partition_the_runs() {
        let scenario = crate::load("paper-36m2").unwrap();
        let all = scenario.runs().unwrap().len();
        let opts = |shard| SynthOptions {
            out_dir: PathBuf::new(),
            format: None,
            runs: Vec::new(),
            shard: Some(shard),
            jobs: None,
            overwrite: false,
        };
        let mut names: Vec<String> = (0..3)
            .flat_map(|i| select_runs(&scenario, &opts(Shard { index: i, count: 3 })).unwrap())
            .map(|r| r.name)
            .collect();
        assert_eq!(names.len(), all);
        names.sort();
        names.dedup();
        assert_eq!(names.len(), all);
    }
}

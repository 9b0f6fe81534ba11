//! Frames rendered in memory: a still frame at a pose (`render`, as `koala render` draws it)
//! and a run's frames in order (`RunFrames`, as `koala synth` writes them).

use std::sync::Mutex;

use koala_scenarios::RunPlan;
use koala_scenarios::still::{StillOptions, render_still};
use koala_scenarios::synth::{PreparedRun, World};
use koala_synth::camera::Frame;
use koala_synth::{RobotPose, TileCache};
use pyo3::prelude::*;
use pyo3::types::PyBytes;

use crate::koala_err;
use crate::scenario::Scenario;

/// A pose `(x_m, y_m, yaw_rad)`.
pub(crate) type Pose = (f64, f64, f64);

/// One frame as Python receives it: index, time, exact pose, recorded pose, width, height,
/// RGB bytes (row-major RGBRGB…), class-mask bytes (one per pixel) and granule-id bytes
/// (little-endian u64 per pixel), the masks when labels were rendered.
pub(crate) type FrameTuple<'py> = (
    u64,
    f64,
    Pose,
    Option<Pose>,
    u32,
    u32,
    Bound<'py, PyBytes>,
    Option<Bound<'py, PyBytes>>,
    Option<Bound<'py, PyBytes>>,
);

pub(crate) fn pose(p: [f64; 3]) -> Pose {
    (p[0], p[1], p[2])
}

/// The parts of a frame as a [`FrameTuple`].
#[allow(clippy::too_many_arguments)]
pub(crate) fn frame_tuple<'py>(
    py: Python<'py>,
    index: u64,
    t_s: f64,
    exact: [f64; 3],
    recorded: Option<[f64; 3]>,
    size: (u32, u32),
    rgb: &[u8],
    class_mask: Option<&[u8]>,
    id_mask: Option<&[u64]>,
) -> FrameTuple<'py> {
    let ids = id_mask.map(|ids| {
        let bytes: Vec<u8> = ids.iter().flat_map(|id| id.to_le_bytes()).collect();
        PyBytes::new(py, &bytes)
    });
    (
        index,
        t_s,
        pose(exact),
        recorded.map(pose),
        size.0,
        size.1,
        PyBytes::new(py, rgb),
        class_mask.map(|c| PyBytes::new(py, c)),
        ids,
    )
}

fn rendered_tuple<'py>(py: Python<'py>, frame: &Frame, recorded: Option<[f64; 3]>) -> FrameTuple<'py> {
    frame_tuple(
        py,
        frame.index,
        frame.t_s,
        frame.world_from_camera,
        recorded,
        (frame.width_px, frame.height_px),
        &frame.rgb,
        frame.class_mask.as_deref(),
        frame.id_mask.as_deref(),
    )
}

/// One frame of the scenario's camera at rest at `(x_m, y_m, yaw_rad)`: the bytes
/// `koala render --pose x,y,yaw_deg --frame FRAME` writes.
#[pyfunction]
#[pyo3(signature = (scenario, x_m, y_m, yaw_rad, frame = 0, labels = true, clean = false, worn = false))]
#[allow(clippy::too_many_arguments)]
pub fn render<'py>(
    py: Python<'py>,
    scenario: &Scenario,
    x_m: f64,
    y_m: f64,
    yaw_rad: f64,
    frame: u64,
    labels: bool,
    clean: bool,
    worn: bool,
) -> PyResult<FrameTuple<'py>> {
    let pose = RobotPose::planar(x_m, y_m, yaw_rad);
    let options = StillOptions { frame, labels, clean, worn };
    let inner = &scenario.inner;
    let frame = py.detach(|| render_still(inner, pose, options)).map_err(koala_err)?;
    Ok(rendered_tuple(py, &frame, None))
}

struct RunState {
    world: World,
    run: PreparedRun,
    cache: TileCache,
    labels: bool,
    position: usize,
}

/// A run's frames rendered in memory, in order, with the same bytes, poses and masks as
/// `koala synth` writes for that run. Iterating yields frame tuples (see the package).
#[pyclass(module = "koala._koala")]
pub struct RunFrames {
    state: Mutex<RunState>,
    len: usize,
}

#[pymethods]
impl RunFrames {
    /// The frames of `run` (a run name of `scenario`); `labels` defaults to the scenario's
    /// `dataset.labels`.
    #[new]
    #[pyo3(signature = (scenario, run, labels = None))]
    fn new(py: Python<'_>, scenario: &Scenario, run: &str, labels: Option<bool>) -> PyResult<Self> {
        let inner = scenario.inner.clone();
        let plans = inner.runs().map_err(koala_err)?;
        let names: Vec<&str> = plans.iter().map(|p| p.name.as_str()).collect();
        let Some(plan) = plans.iter().find(|p| p.name == run).cloned() else {
            return Err(crate::KoalaError::new_err(format!(
                "scenario `{}`: no run `{run}` (its runs: {})",
                inner.name,
                names.join(", ")
            )));
        };
        let state = py.detach(|| prepare(inner, plan, labels)).map_err(koala_err)?;
        let len = state.run.frame_indices.len();
        Ok(Self { state: Mutex::new(state), len })
    }

    fn __len__(&self) -> usize {
        self.len
    }

    fn __iter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    fn __next__<'py>(&self, py: Python<'py>) -> PyResult<Option<FrameTuple<'py>>> {
        let mut guard = self.state.lock().map_err(|_| crate::KoalaError::new_err("RunFrames: poisoned"))?;
        let state = &mut *guard;
        let Some(&index) = state.run.frame_indices.get(state.position) else { return Ok(None) };
        state.position += 1;
        let (frame, recorded) = py.detach(|| {
            let RunState { world, run, cache, labels, .. } = state;
            let frame = run.render_frame_with(&world.camera, cache, index, *labels);
            let recorded = run
                .recorded_pose(&world.camera, frame.t_s)
                .map(|p| [p.translation.x, p.translation.y, p.rotation.angle()]);
            (frame, recorded)
        });
        Ok(Some(rendered_tuple(py, &frame, recorded)))
    }
}

fn prepare(
    scenario: koala_scenarios::Scenario,
    plan: RunPlan,
    labels: Option<bool>,
) -> koala_scenarios::Result<RunState> {
    let world = World::new(&scenario)?;
    let cache = world.camera.tile_cache(world.floor_for(&plan).clone());
    let run = PreparedRun::new(&scenario, &world.camera, plan)?;
    let labels = labels.unwrap_or(scenario.dataset.labels);
    Ok(RunState { world, run, cache, labels, position: 0 })
}

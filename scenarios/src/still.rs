//! One frame at a pose with the robot at rest: what `koala render` draws and what the Python
//! package's `render` returns, from one function so that both give the same bytes.

use std::sync::Arc;

use koala_synth::camera::{Camera, Frame, FrameRequest};
use koala_synth::rng::derive_seed;
use koala_synth::{ConstantVelocity, Floor, MAX_FLOOR_COORD_M, RobotPose};

use crate::error::{Result, ScenarioError};
use crate::scenario::Scenario;

/// How a still frame is drawn.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StillOptions {
    /// Frame index: selects the sensor-noise stream.
    pub frame: u64,
    /// Also render the exact class and granule-id masks.
    pub labels: bool,
    /// The ideal floor: every camera effect switched off.
    pub clean: bool,
    /// The floor "weeks later", with the scenario's wear layer.
    pub worn: bool,
}

/// Renders the scenario's camera at `pose` (at rest) over its floor. The noise stream is
/// `derive_seed(scenario.seed, "render-noise", [frame])`. A pose that is not finite, or lies
/// beyond the floor's ±[`MAX_FLOOR_COORD_M`], is an error naming the coordinate.
pub fn render_still(scenario: &Scenario, pose: RobotPose, options: StillOptions) -> Result<Frame> {
    for (name, v) in [("x_m", pose.x_m), ("y_m", pose.y_m), ("yaw_rad", pose.yaw_rad)] {
        if !v.is_finite() || (name != "yaw_rad" && v.abs() > MAX_FLOOR_COORD_M) {
            return Err(ScenarioError::option(
                "pose",
                format!("{name} = {v} must be finite and within the floor's ±{MAX_FLOOR_COORD_M:.0e} m"),
            ));
        }
    }
    let config = if options.clean { scenario.camera.clean() } else { scenario.camera.clone() };
    let camera = Camera::new(config)?;
    let mut floor = Floor::new(scenario.floor_seed(), scenario.floor.clone())?;
    if options.worn {
        floor = floor.with_wear(scenario.wear_seed(), scenario.wear.clone())?;
    }
    let mut cache = camera.tile_cache(Arc::new(floor));
    let motion =
        ConstantVelocity { start: pose, velocity_m_s: [0.0, 0.0], yaw_rate_rad_s: 0.0, duration_s: 1e6 };
    let request = FrameRequest {
        index: options.frame,
        noise_seed: derive_seed(scenario.seed, "render-noise", &[options.frame]),
        labels: options.labels,
    };
    Ok(camera.render(&mut cache, &motion, &request))
}

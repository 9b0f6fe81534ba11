//! One frame at a pose with the robot at rest: what `koala render` draws and what the Python
//! package's `render` returns, from one function so that both give the same bytes.

use std::sync::Arc;

use koala_synth::camera::{Camera, Frame, FrameRequest};
use koala_synth::rng::derive_seed;
use koala_synth::{ConstantVelocity, Floor, RobotPose};

use crate::error::Result;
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
/// `derive_seed(scenario.seed, "render-noise", [frame])`.
pub fn render_still(scenario: &Scenario, pose: RobotPose, options: StillOptions) -> Result<Frame> {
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

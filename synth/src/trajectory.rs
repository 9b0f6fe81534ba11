//! Mapping (boustrophedon) and evaluation (smooth random) trajectories.
//!
//! CONTRACT placeholder: the trajectory owner replaces this file.

use crate::pose::{Motion, RobotPose};

/// A time-parameterised robot path.
#[derive(Clone, Debug)]
pub struct Trajectory {}

impl Motion for Trajectory {
    fn pose_at(&self, _t_s: f64) -> RobotPose {
        unimplemented!()
    }
    fn duration_s(&self) -> f64 {
        unimplemented!()
    }
}

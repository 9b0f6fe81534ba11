//! Poses and motion shared by the trajectory, mocap and camera modules.
//!
//! Frames: the world frame has x and y on the floor plane and z up. A robot pose is the planar
//! `world_from_robot` transform plus small out-of-plane terms (height change, pitch, roll) that
//! the camera model turns into defocus and perspective.

use nalgebra::{Isometry2, Vector2};
use serde::{Deserialize, Serialize};

/// Planar pose with optional small out-of-plane perturbations, all in SI units.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RobotPose {
    /// World x of the robot origin, metres.
    pub x_m: f64,
    /// World y of the robot origin, metres.
    pub y_m: f64,
    /// Heading about world z, radians, counter-clockwise from world x.
    pub yaw_rad: f64,
    /// Change of the camera height from its nominal value, metres (positive = further away).
    pub dz_m: f64,
    /// Pitch about the robot's lateral axis, radians.
    pub pitch_rad: f64,
    /// Roll about the robot's forward axis, radians.
    pub roll_rad: f64,
}

impl RobotPose {
    /// A planar pose with no out-of-plane terms.
    pub fn planar(x_m: f64, y_m: f64, yaw_rad: f64) -> Self {
        Self { x_m, y_m, yaw_rad, ..Self::default() }
    }

    /// The planar part as `world_from_robot`.
    pub fn world_from_robot(&self) -> Isometry2<f64> {
        Isometry2::new(Vector2::new(self.x_m, self.y_m), self.yaw_rad)
    }
}

/// Anything that gives the robot pose at a time: trajectories, and test fixtures.
///
/// Implementations must be pure functions of `t_s`, so that frames can be rendered in any
/// order and on any thread.
pub trait Motion: Sync {
    /// The exact robot pose at time `t_s` (seconds from the start of the run).
    fn pose_at(&self, t_s: f64) -> RobotPose;

    /// Duration of the motion, seconds.
    fn duration_s(&self) -> f64;
}

/// Constant linear and angular velocity from a start pose: the fixture the physics tests use.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConstantVelocity {
    /// Pose at t = 0.
    pub start: RobotPose,
    /// Velocity in the world frame, metres per second.
    pub velocity_m_s: [f64; 2],
    /// Yaw rate, radians per second.
    pub yaw_rate_rad_s: f64,
    /// Duration, seconds.
    pub duration_s: f64,
}

impl Motion for ConstantVelocity {
    fn pose_at(&self, t_s: f64) -> RobotPose {
        RobotPose {
            x_m: self.start.x_m + self.velocity_m_s[0] * t_s,
            y_m: self.start.y_m + self.velocity_m_s[1] * t_s,
            yaw_rad: self.start.yaw_rad + self.yaw_rate_rad_s * t_s,
            ..self.start
        }
    }

    fn duration_s(&self) -> f64 {
        self.duration_s
    }
}

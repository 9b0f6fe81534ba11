//! koala-synth: the simulator half of koala.
//!
//! It draws a procedural RGBW granulate floor of any size ([`Floor`]), looks at it through a
//! physically based model of the paper's Raspberry Pi floor camera ([`Camera`]), moves the robot
//! along mapping and evaluation trajectories ([`Trajectory`]) under simulated motion capture,
//! and writes MCAP or folder datasets ([`dataset`]).
//!
//! Everything is a pure function of seeds: any floor window, any frame, can be drawn alone and
//! gives the same bytes on any thread.
//!
//! ```
//! use koala_synth::{Floor, FloorRecipe, FloorWindow};
//!
//! let floor = Floor::new(7, FloorRecipe::default()).unwrap();
//! let window = FloorWindow { origin_m: [12.0, -3.0], width_px: 64, height_px: 32, m_per_px: 1e-4 };
//! let a = floor.render(&window);
//! let b = floor.render(&window);
//! assert_eq!(a, b);
//! ```
#![deny(missing_docs)]

mod error;
pub mod rng;
mod validate;

pub mod camera;
pub mod dataset;
pub mod floor;
pub mod mocap;
pub mod pose;
pub mod simd;
pub mod trajectory;

pub use camera::{Calibration, Camera, CameraConfig, Frame, FrameRequest};
pub use error::{Result, SynthError};
pub use floor::{
    Floor, FloorClass, FloorRaster, FloorRecipe, FloorSample, FloorWindow, Granule, MAX_FLOOR_COORD_M,
    TileCache, WearRecipe,
};
pub use mocap::{MocapConfig, MocapSample, interpolate_pose, simulate_mocap};
pub use pose::{ConstantVelocity, Motion, RobotPose};
pub use trajectory::{EvalSpec, MappingSpec, Trajectory, Wobble};

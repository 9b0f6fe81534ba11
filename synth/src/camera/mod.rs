//! Physically based model of the paper's downward Raspberry Pi Camera Module 2 with LED ring.
//!
//! CONTRACT (skeleton written by the lead; the camera owner fills in the bodies and may add
//! private items, fields and submodules under `camera/`, but keeps these public signatures so
//! that `dataset` and `scenarios` can build against them).

use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::error::Result;
use crate::floor::{Floor, TileCache};
use crate::pose::Motion;

/// The whole camera configuration: geometry, optics, LED ring, timing, sensor, ISP and the
/// per-effect switches. Every field documents its default and unit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {}

impl Default for CameraConfig {
    fn default() -> Self {
        unimplemented!()
    }
}

impl CameraConfig {
    /// Checks every range; errors name the field (`camera.…`).
    pub fn validate(&self) -> Result<()> {
        unimplemented!()
    }

    /// The same configuration with every non-ideal effect switched off: the ideal floor as
    /// seen through a perfect pinhole with uniform light, no blur, no noise, no distortion.
    pub fn clean(&self) -> Self {
        unimplemented!()
    }
}

/// Calibration of the corrected (undistorted, 632×480 by default) output images, as written
/// to datasets. The pixel scales differ: 4.95 cm / 632 px across, 2.80 cm / 480 px down.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// Image width, pixels.
    pub width_px: u32,
    /// Image height, pixels.
    pub height_px: u32,
    /// Focal length along columns, pixels.
    pub fx_px: f64,
    /// Focal length along rows, pixels.
    pub fy_px: f64,
    /// Principal point column, pixels.
    pub cx_px: f64,
    /// Principal point row, pixels.
    pub cy_px: f64,
    /// Floor metres per pixel along image columns at the nominal height.
    pub m_per_px_x: f64,
    /// Floor metres per pixel along image rows at the nominal height.
    pub m_per_px_y: f64,
    /// Nominal lens height above the floor, metres.
    pub height_m: f64,
    /// Brown-Conrady distortion of the raw lens, plumb_bob order [k1, k2, p1, p2, k3]. The
    /// output images are already corrected; this is kept for reference and re-distortion.
    pub distortion: [f64; 5],
    /// Mounting of the camera on the robot, `robot_from_camera` as [x_m, y_m, yaw_rad].
    pub robot_from_camera: [f64; 3],
}

/// What to render.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameRequest {
    /// Frame index in its run: the frame's nominal start is `index / fps`.
    pub index: u64,
    /// Seed of this frame's noise stream (derive it from the run seed and the index).
    pub noise_seed: u64,
    /// Also produce the class and granule-id masks.
    pub labels: bool,
}

/// A rendered, corrected frame and its exact ground truth.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// Frame index in its run.
    pub index: u64,
    /// Timestamp: mid-exposure of the centre row, seconds from the start of the run.
    pub t_s: f64,
    /// Width, pixels.
    pub width_px: u32,
    /// Height, pixels.
    pub height_px: u32,
    /// 8-bit sRGB, row-major, RGBRGB….
    pub rgb: Vec<u8>,
    /// Class per pixel (`FloorClass as u8`), when labels were asked for.
    pub class_mask: Option<Vec<u8>>,
    /// Granule id per pixel (0 on the matrix), when labels were asked for.
    pub id_mask: Option<Vec<u64>>,
    /// Exact `world_from_camera` [x_m, y_m, yaw_rad] at `t_s`, in the camera's floor frame
    /// (x along image columns, y against image rows, so that it is right-handed with world z).
    pub world_from_camera: [f64; 3],
}

/// The camera: a validated configuration plus precomputed tables (distortion maps, LED
/// irradiance and vignetting, per-row timing).
#[derive(Clone, Debug)]
pub struct Camera {}

impl Camera {
    /// Validates the configuration and precomputes the tables.
    pub fn new(_config: CameraConfig) -> Result<Self> {
        unimplemented!()
    }

    /// The configuration.
    pub fn config(&self) -> &CameraConfig {
        unimplemented!()
    }

    /// Calibration of the output images.
    pub fn calibration(&self) -> Calibration {
        unimplemented!()
    }

    /// Frames per second.
    pub fn fps(&self) -> f64 {
        unimplemented!()
    }

    /// A tile cache at the resolution this camera samples the floor with.
    pub fn tile_cache(&self, _floor: Arc<Floor>) -> TileCache {
        unimplemented!()
    }

    /// Renders one frame of a robot following `motion`. A pure function of (camera, floor,
    /// motion, request): the same request gives the same bytes on any thread, in any order.
    pub fn render(&self, _cache: &mut TileCache, _motion: &dyn Motion, _request: &FrameRequest) -> Frame {
        unimplemented!()
    }
}

//! Physically based model of the paper's downward Raspberry Pi Camera Module 2 with LED ring.
//!
//! A frame is simulated in the order of `shared/notes/camera-and-floor.md`:
//!
//! 1. floor reflectance from a [`TileCache`] (one Bayer channel per photosite);
//! 2. LED-ring irradiance `E = Σ I₀ cosᵐθᵢ cos φᵢ / dᵢ²` and the lens' relative illumination
//!    (cos⁴ plus extra falloff), precomputed as per-photosite gain maps normalised at the
//!    centre, plus optional specular glare of the ring on a glossy floor;
//! 3. defocus from height changes (a blur disk on the floor) and Brown-Conrady distortion:
//!    the raw sensor grid, slightly larger than the output, sees the floor through the
//!    distorted lens (each photosite's ray is precomputed by inverting the distortion);
//! 4. per-row exposure integration over `[t_k + r·line_time, … + exposure]` with
//!    `ceil(blur_px) + 1` temporal samples, which gives motion blur (linear and angular) and
//!    the rolling shutter; each (row, sample) pose is an exact ray–plane homography, so the
//!    height change, pitch and roll of [`RobotPose`](crate::RobotPose) are honoured;
//! 5. RGGB sampling;
//! 6. photo-electrons, Poisson shot noise, Gaussian read noise, full-well clipping, analog
//!    gain, 10-bit ADC with black level 64, clip at 1023;
//! 7. ISP: black-level subtraction, lens-shading correction, white balance, bilinear
//!    demosaic, sRGB gamma (LUT) to 8 bit;
//! 8. (JPEG is the dataset's job);
//! 9. bilinear undistortion remap to the 632×480 output.
//!
//! Frames and units: the camera floor frame has x along image columns and y against image
//! rows (right-handed with world z up), origin at the principal point. Output pixels are
//! anisotropic: 4.95 cm / 632 px = 78.3 µm across, 2.80 cm / 480 px = 58.3 µm down.
//!
//! Every effect has its own switch in [`Effects`]; [`CameraConfig::clean`] turns them all off.
//! A frame's randomness comes only from [`FrameRequest::noise_seed`], so frame k can be drawn
//! alone, on any thread, and gives the same bytes.

mod config;
mod develop;
mod exposure;
mod noise;
mod optics;
mod pipeline;
mod sampler;

use std::sync::Arc;
use std::time::Duration;

use serde::{Deserialize, Serialize};

pub use self::config::{
    Effects, GeometryConfig, IspConfig, LedRingConfig, MAX_ANALOG_GAIN, OpticsConfig, SensorConfig,
    TimingConfig,
};
use self::pipeline::Tables;
use crate::error::Result;
use crate::floor::{Floor, TileCache};
use crate::pose::Motion;

/// Texel size of the camera's tile cache as a fraction of the smaller output pixel scale
/// (0.5: 29.2 µm texels under 58.3 µm × 78.3 µm pixels). Half a pixel keeps the floor at its
/// Nyquist rate for the sensor grid; each photosite then reads a bilinear tent two texels wide
/// (one pixel), close to the area a real photosite integrates, while a finer grid (0.4 before)
/// only cost memory traffic and tile drawing (both scale with 1 / fraction²).
pub const TEXEL_FRACTION_OF_PIXEL: f64 = 0.5;
/// Side of one tile of the camera's tile cache, texels.
pub const TILE_PX: usize = 256;
/// Fastest robot speed the tile cache capacity is sized for, metres per second (faster motion
/// still renders correctly, it only redraws more tiles).
pub const CACHE_SIZING_SPEED_M_S: f64 = 1.0;

/// The whole camera configuration: geometry, optics, LED ring, timing, sensor, ISP and the
/// per-effect switches. Every field documents its default and unit.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// Output size, footprint, lens height and mounting. Default: the paper's 632×480 px over
    /// 4.95×2.80 cm at 44 mm.
    pub geometry: GeometryConfig,
    /// Distortion, vignetting, aperture, glare. Default: see [`OpticsConfig`].
    pub optics: OpticsConfig,
    /// The LED ring. Default: 12 LEDs on a 12 mm radius in the lens plane.
    pub leds: LedRingConfig,
    /// Frame rate, exposure, rolling shutter. Default: 60 Hz, 1 ms, 9.45 µs per line.
    pub timing: TimingConfig,
    /// Photosites and ADC. Default: IMX219 estimates (see [`SensorConfig`]).
    pub sensor: SensorConfig,
    /// Image signal processor. Default: see [`IspConfig`].
    pub isp: IspConfig,
    /// Per-effect switches. Default: all on.
    pub effects: Effects,
}

impl CameraConfig {
    /// Checks every range; errors name the field (`camera.…`).
    pub fn validate(&self) -> Result<()> {
        config::validate_all(&self.geometry, &self.optics, &self.leds, &self.timing, &self.sensor, &self.isp)
    }

    /// The same configuration with every non-ideal effect switched off: the ideal floor as
    /// seen through a perfect pinhole with uniform light, no blur, no noise, no distortion.
    /// Lens-shading correction is switched off too (there is no shading left to correct).
    pub fn clean(&self) -> Self {
        let mut clean = self.clone();
        clean.effects = Effects::all(false);
        clean.isp.lens_shading_correction = false;
        clean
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
    /// Principal point column, pixels, in OpenCV's convention (pixel centres at integer
    /// coordinates: 315.5 is the middle of 632 columns).
    pub cx_px: f64,
    /// Principal point row, pixels, same convention (239.5 is the middle of 480 rows).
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

/// The raw sensor output of one frame, before the ISP: digital numbers on the raw grid (the
/// distorted sensor grid, larger than the output by a margin on each side).
#[derive(Clone, Debug, PartialEq)]
pub struct RawFrame {
    /// Raw grid width, photosites.
    pub width_px: u32,
    /// Raw grid height, photosites.
    pub height_px: u32,
    /// Columns of margin left of the output area (raw column = output column + margin, before
    /// distortion).
    pub margin_x_px: u32,
    /// Rows of margin above the output area.
    pub margin_y_px: u32,
    /// 1 for an RGGB mosaic (photosite (0, 0) is red), 3 when the Bayer effect is off.
    pub channels: u32,
    /// Digital numbers, row-major (interleaved when `channels == 3`), black level included.
    /// Integers when quantisation is on.
    pub dn: Vec<f32>,
}

/// The Poisson-Gaussian noise model of the raw output: `var(DN) = a · (mean(DN) − black) + b`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct NoiseModel {
    /// Conversion gain, DN per electron (analog gain / e⁻ per DN), or 0 with shot noise off.
    pub a_dn_per_e: f64,
    /// Signal-independent variance, DN²: (a · read noise)² (if read noise is on) plus 1/12
    /// (if quantisation is on).
    pub b_dn2: f64,
    /// Black level, DN.
    pub black_level_dn: f64,
}

/// Wall time spent in each stage of one frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StageTimes {
    /// Footprint computation and tile prefetch (floor drawing).
    pub floor_tiles: Duration,
    /// Exposure integration: floor sampling over time and defocus samples, gain maps.
    pub exposure: Duration,
    /// Shot and read noise, full well, ADC.
    pub noise_adc: Duration,
    /// Black level, lens shading, white balance, demosaic, gamma.
    pub isp: Duration,
    /// Undistortion remap to the output.
    pub undistort: Duration,
    /// Class and granule-id masks.
    pub labels: Duration,
}

impl StageTimes {
    /// Sum of all stages.
    pub fn total(&self) -> Duration {
        self.floor_tiles + self.exposure + self.noise_adc + self.isp + self.undistort + self.labels
    }
}

impl std::ops::AddAssign for StageTimes {
    fn add_assign(&mut self, o: Self) {
        self.floor_tiles += o.floor_tiles;
        self.exposure += o.exposure;
        self.noise_adc += o.noise_adc;
        self.isp += o.isp;
        self.undistort += o.undistort;
        self.labels += o.labels;
    }
}

/// The camera: a validated configuration plus precomputed tables (distortion maps, LED
/// irradiance and vignetting, per-row timing).
#[derive(Clone, Debug)]
pub struct Camera {
    config: CameraConfig,
    tables: Arc<Tables>,
}

impl Camera {
    /// Validates the configuration and precomputes the tables.
    pub fn new(config: CameraConfig) -> Result<Self> {
        config.validate()?;
        let tables = Arc::new(Tables::new(&config));
        Ok(Self { config, tables })
    }

    /// The configuration.
    pub fn config(&self) -> &CameraConfig {
        &self.config
    }

    /// Calibration of the output images.
    pub fn calibration(&self) -> Calibration {
        let g = &self.config.geometry;
        let t = &self.tables;
        Calibration {
            width_px: g.width_px,
            height_px: g.height_px,
            fx_px: t.fx,
            fy_px: t.fy,
            // OpenCV's convention: pixel centres at integer coordinates.
            cx_px: t.cx - 0.5,
            cy_px: t.cy - 0.5,
            m_per_px_x: g.m_per_px_x(),
            m_per_px_y: g.m_per_px_y(),
            height_m: g.height_m,
            distortion: if self.config.effects.distortion {
                self.config.optics.plumb_bob()
            } else {
                [0.0; 5]
            },
            robot_from_camera: g.robot_from_camera,
        }
    }

    /// Frames per second.
    pub fn fps(&self) -> f64 {
        self.config.timing.fps
    }

    /// The configured raw noise model (for the flat-field test and for denoisers).
    pub fn noise_model(&self) -> NoiseModel {
        let s = &self.config.sensor;
        let e = &self.config.effects;
        let a = s.analog_gain / s.e_per_dn;
        let read = if e.read_noise { (a * s.read_noise_e).powi(2) } else { 0.0 };
        let quant = if e.quantisation { 1.0 / 12.0 } else { 0.0 };
        NoiseModel {
            a_dn_per_e: if e.shot_noise { a } else { 0.0 },
            b_dn2: read + quant,
            black_level_dn: s.black_level_dn,
        }
    }

    /// Where an ideal (undistorted) output pixel position lands in the raw, distorted image,
    /// in output pixel coordinates (pixel centres at `i + 0.5`). Identity with distortion off.
    pub fn distort_px(&self, ideal_px: [f64; 2]) -> [f64; 2] {
        self.tables.distort_px(&self.config, ideal_px)
    }

    /// Inverse of [`Camera::distort_px`].
    pub fn undistort_px(&self, distorted_px: [f64; 2]) -> [f64; 2] {
        self.tables.undistort_px(&self.config, distorted_px)
    }

    /// A tile cache at the resolution this camera samples the floor with
    /// ([`TEXEL_FRACTION_OF_PIXEL`] × the smaller pixel scale, tiles of [`TILE_PX`]²), with room
    /// for the bounding box of a frame footprint at any heading, plus the motion during one
    /// readout at [`CACHE_SIZING_SPEED_M_S`], plus one more strip of tiles for the next frame.
    /// With the defaults that is 110 tiles of ≈ 0.8 MB (≈ 87 MB per cache, per worker).
    pub fn tile_cache(&self, floor: Arc<Floor>) -> TileCache {
        self.tile_cache_spanning(floor, [0.0, 0.0])
    }

    /// [`Camera::tile_cache`] with room for frames whose centres sweep a rectangle of
    /// `extent_m` (x, y metres) instead of one point: for renderers that visit a block of
    /// views and want every tile the block shares kept until the block is done (the floor
    /// map renders a column of views, then its neighbour). Each side grows by its extent's
    /// tiles; a negative or non-finite extent counts as 0.
    pub fn tile_cache_spanning(&self, floor: Arc<Floor>, extent_m: [f64; 2]) -> TileCache {
        let texel_m = self.texel_m();
        let g = &self.config.geometry;
        let t = &self.config.timing;
        let diag_m = g.footprint_width_m.hypot(g.footprint_height_m) * self.tables.raw_scale;
        let motion_m = CACHE_SIZING_SPEED_M_S * (t.line_time_s * f64::from(g.height_px) + t.exposure_s);
        let side_m = diag_m + motion_m;
        let tile_m = texel_m * TILE_PX as f64;
        let tiles = |extent: f64| {
            let extent = if extent.is_finite() { extent.max(0.0) } else { 0.0 };
            ((side_m + extent) / tile_m).ceil() as usize + 1
        };
        let (per_x, per_y) = (tiles(extent_m[0]), tiles(extent_m[1]));
        TileCache::new(floor, texel_m, TILE_PX, per_x.saturating_mul(per_y + 1))
    }

    /// Texel size the camera samples the floor with, metres.
    pub fn texel_m(&self) -> f64 {
        let g = &self.config.geometry;
        TEXEL_FRACTION_OF_PIXEL * g.m_per_px_x().min(g.m_per_px_y())
    }

    /// Renders one frame of a robot following `motion`. A pure function of (camera, floor,
    /// motion, request): the same request gives the same bytes on any thread, in any order.
    pub fn render(&self, cache: &mut TileCache, motion: &dyn Motion, request: &FrameRequest) -> Frame {
        self.render_timed(cache, motion, request).0
    }

    /// [`Camera::render`] plus the wall time of each stage.
    pub fn render_timed(
        &self,
        cache: &mut TileCache,
        motion: &dyn Motion,
        request: &FrameRequest,
    ) -> (Frame, StageTimes) {
        let mut times = StageTimes::default();
        let raw = exposure::expose(&self.config, &self.tables, cache, motion, request, &mut times);
        let frame = develop::develop(&self.config, &self.tables, cache, motion, request, &raw, &mut times);
        (frame, times)
    }

    /// The raw sensor output (10-bit Bayer mosaic, black level included) of the frame that
    /// [`Camera::render`] would develop.
    pub fn render_raw(&self, cache: &mut TileCache, motion: &dyn Motion, request: &FrameRequest) -> RawFrame {
        let mut times = StageTimes::default();
        exposure::expose(&self.config, &self.tables, cache, motion, request, &mut times)
    }

    /// The exact planar `world_from_camera` [x_m, y_m, yaw_rad] of frame `index` on `motion`:
    /// the pose at [`Camera::frame_time_s`], as [`Frame::world_from_camera`] holds it, without
    /// rendering the frame.
    pub fn world_from_camera_at(&self, motion: &dyn Motion, index: u64) -> [f64; 3] {
        pipeline::world_from_camera(&self.config, &motion.pose_at(self.frame_time_s(index)))
    }

    /// Mid-exposure time of the centre row of frame `index`, seconds: the frame's timestamp.
    pub fn frame_time_s(&self, index: u64) -> f64 {
        self.tables.centre_time_s(&self.config, index)
    }
}

#[cfg(test)]
mod tests;

//! The camera's tunables: plain serde structs, one per stage, each with defaults from the paper
//! and the IMX219 notes (`shared/notes/camera-and-floor.md`), and a `validate` that names the
//! dotted field at fault.

use serde::{Deserialize, Serialize};

use crate::error::{Result, SynthError};
use crate::validate::check_range;

/// Largest analog gain of the IMX219 (code 232: 256 / (256 − 232)).
pub const MAX_ANALOG_GAIN: f64 = 10.7;
/// Most output pixels along one side the camera accepts.
pub const MAX_IMAGE_SIDE_PX: u32 = 8192;
/// Largest |k| accepted for a distortion coefficient.
pub const MAX_DISTORTION_COEFF: f64 = 2.0;

/// Geometry of the corrected output images and of the camera mounting.
///
/// The paper's images are 632×480 px covering 4.95×2.80 cm: the pixels are anisotropic,
/// 78.3 µm across (along image columns) and 58.3 µm down (along image rows), as a 16:9 sensor
/// mode resized to a 4:3 grid gives. Focal lengths follow as `fx_px = height_m / m_per_px_x`
/// and `fy_px = height_m / m_per_px_y`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GeometryConfig {
    /// Output image width, pixels. Default 632.
    pub width_px: u32,
    /// Output image height, pixels. Default 480.
    pub height_px: u32,
    /// Floor width covered by the output image at the nominal height, metres. Default 0.0495.
    pub footprint_width_m: f64,
    /// Floor height covered by the output image at the nominal height, metres. Default 0.0280.
    pub footprint_height_m: f64,
    /// Nominal height of the lens' centre of projection above the floor, metres. Default 0.044.
    pub height_m: f64,
    /// Mounting of the camera on the robot, `robot_from_camera` as [x_m, y_m, yaw_rad].
    /// Default [0, 0, 0]: image columns along the robot's forward axis, so that forward
    /// motion is horizontal in the image.
    pub robot_from_camera: [f64; 3],
}

impl Default for GeometryConfig {
    fn default() -> Self {
        Self {
            width_px: 632,
            height_px: 480,
            footprint_width_m: 0.0495,
            footprint_height_m: 0.0280,
            height_m: 0.044,
            robot_from_camera: [0.0, 0.0, 0.0],
        }
    }
}

impl GeometryConfig {
    /// Floor metres per output pixel along image columns at the nominal height.
    pub fn m_per_px_x(&self) -> f64 {
        self.footprint_width_m / f64::from(self.width_px)
    }

    /// Floor metres per output pixel along image rows at the nominal height.
    pub fn m_per_px_y(&self) -> f64 {
        self.footprint_height_m / f64::from(self.height_px)
    }

    fn validate(&self) -> Result<()> {
        if !(8..=MAX_IMAGE_SIDE_PX).contains(&self.width_px) || !self.width_px.is_multiple_of(2) {
            return Err(invalid(
                "camera.geometry.width_px",
                format!("must be even and in [8, {MAX_IMAGE_SIDE_PX}]"),
            ));
        }
        if !(8..=MAX_IMAGE_SIDE_PX).contains(&self.height_px) || !self.height_px.is_multiple_of(2) {
            return Err(invalid(
                "camera.geometry.height_px",
                format!("must be even and in [8, {MAX_IMAGE_SIDE_PX}]"),
            ));
        }
        check_range("camera.geometry.footprint_width_m", self.footprint_width_m, 1e-4, 1.0)?;
        check_range("camera.geometry.footprint_height_m", self.footprint_height_m, 1e-4, 1.0)?;
        check_range("camera.geometry.height_m", self.height_m, 1e-3, 1.0)?;
        for (k, v) in self.robot_from_camera.iter().enumerate() {
            if !v.is_finite() || v.abs() > 10.0 {
                return Err(invalid(
                    format!("camera.geometry.robot_from_camera[{k}]"),
                    "must be finite with |value| <= 10",
                ));
            }
        }
        Ok(())
    }
}

/// The lens: distortion, vignetting, aperture and focal length.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OpticsConfig {
    /// Brown-Conrady radial coefficient k1 on normalised coordinates, unitless. Default 0.10
    /// (plausible for the Pi Camera v2 lens, not a calibration).
    pub k1: f64,
    /// Radial coefficient k2, unitless. Default −0.20.
    pub k2: f64,
    /// Radial coefficient k3, unitless. Default 0.0.
    pub k3: f64,
    /// Tangential coefficient p1, unitless. Default 0.0005.
    pub p1: f64,
    /// Tangential coefficient p2, unitless. Default −0.0003.
    pub p2: f64,
    /// Focal length, metres (only used for defocus). Default 3.04e-3 (IMX219 module lens).
    pub focal_length_m: f64,
    /// f-number, unitless. Default 2.0.
    pub f_number: f64,
    /// Extra vignetting beyond the lens' natural cos⁴ relative illumination: the gain is
    /// multiplied by `1 − extra_vignetting · (r / r_corner)²`, unitless, in [0, 0.9].
    /// Default 0.1.
    pub extra_vignetting: f64,
    /// Specular glare peak, in units of the centre signal of a white (reflectance 1) floor, per
    /// unit of floor gloss and per LED image. Default 2.0.
    pub glare_gain: f64,
    /// Standard deviation of each LED's specular lobe on the floor, metres. Default 1.0e-3.
    pub glare_lobe_sigma_m: f64,
    /// Floor gloss (specular strength in [0, 1], as `FloorRecipe::gloss`) the glare uses.
    /// Default `None`: the floor's own `recipe().gloss`, read through the tile cache.
    pub gloss_override: Option<f64>,
}

impl Default for OpticsConfig {
    fn default() -> Self {
        Self {
            k1: 0.10,
            k2: -0.20,
            k3: 0.0,
            p1: 0.0005,
            p2: -0.0003,
            focal_length_m: 3.04e-3,
            f_number: 2.0,
            extra_vignetting: 0.1,
            glare_gain: 2.0,
            glare_lobe_sigma_m: 1.0e-3,
            gloss_override: None,
        }
    }
}

impl OpticsConfig {
    /// The plumb_bob vector [k1, k2, p1, p2, k3].
    pub fn plumb_bob(&self) -> [f64; 5] {
        [self.k1, self.k2, self.p1, self.p2, self.k3]
    }

    fn validate(&self, height_m: f64) -> Result<()> {
        for (name, v) in [("k1", self.k1), ("k2", self.k2), ("k3", self.k3), ("p1", self.p1), ("p2", self.p2)]
        {
            check_range(&format!("camera.optics.{name}"), v, -MAX_DISTORTION_COEFF, MAX_DISTORTION_COEFF)?;
        }
        check_range("camera.optics.focal_length_m", self.focal_length_m, 1e-4, 0.1)?;
        if self.focal_length_m >= height_m {
            return Err(invalid(
                "camera.optics.focal_length_m",
                "must be smaller than camera.geometry.height_m (the floor must be beyond the focal point)",
            ));
        }
        check_range("camera.optics.f_number", self.f_number, 0.5, 64.0)?;
        check_range("camera.optics.extra_vignetting", self.extra_vignetting, 0.0, 0.9)?;
        check_range("camera.optics.glare_gain", self.glare_gain, 0.0, 1000.0)?;
        check_range("camera.optics.glare_lobe_sigma_m", self.glare_lobe_sigma_m, 1e-6, 0.1)?;
        if let Some(g) = self.gloss_override {
            check_range("camera.optics.gloss_override", g, 0.0, 1.0)?;
        }
        Ok(())
    }
}

/// The LED ring around the lens.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LedRingConfig {
    /// Number of LEDs, evenly spaced. Default 12.
    pub count: u32,
    /// Ring radius around the optical axis, metres. Default 0.012.
    pub radius_m: f64,
    /// Height of the LEDs above the lens' centre of projection, metres (negative = closer to
    /// the floor). Default 0.0.
    pub height_offset_m: f64,
    /// Beam exponent m of each LED's intensity `I₀ cosᵐθ`, unitless (1 = Lambertian).
    /// Default 1.0.
    pub beam_exponent: f64,
    /// Angle of the first LED from the image x axis, radians. Default 0.0.
    pub phase_rad: f64,
    /// LEDs that have failed (dark), the first `failed` of the ring from `phase_rad` on, at most
    /// `count`. The exposure stays calibrated for the whole ring, so the frame darkens where
    /// they lit it. Default 0 (written only when set).
    #[serde(skip_serializing_if = "is_zero")]
    pub failed: u32,
}

fn is_zero(n: &u32) -> bool {
    *n == 0
}

impl Default for LedRingConfig {
    fn default() -> Self {
        Self {
            count: 12,
            radius_m: 0.012,
            height_offset_m: 0.0,
            beam_exponent: 1.0,
            phase_rad: 0.0,
            failed: 0,
        }
    }
}

impl LedRingConfig {
    fn validate(&self, height_m: f64) -> Result<()> {
        if !(1..=256).contains(&self.count) {
            return Err(invalid("camera.leds.count", "must be in [1, 256]"));
        }
        check_range("camera.leds.radius_m", self.radius_m, 0.0, 0.5)?;
        check_range("camera.leds.height_offset_m", self.height_offset_m, -0.9 * height_m, 0.5)?;
        check_range("camera.leds.beam_exponent", self.beam_exponent, 0.0, 100.0)?;
        check_range("camera.leds.phase_rad", self.phase_rad, -10.0, 10.0)?;
        if self.failed > self.count {
            return Err(invalid("camera.leds.failed", format!("{} of {} LEDs", self.failed, self.count)));
        }
        Ok(())
    }
}

/// Frame rate, exposure and rolling-shutter readout.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TimingConfig {
    /// Frames per second. Default 60.
    pub fps: f64,
    /// Exposure time of every row, seconds. Default 1.0e-3.
    pub exposure_s: f64,
    /// Rolling-shutter line time: row r starts exposing `r · line_time_s` after row 0,
    /// seconds. Default 9.45e-6 (IMX219, 2×2 binned).
    pub line_time_s: f64,
    /// Most temporal samples per row for motion blur (the renderer uses
    /// `ceil(blur_px) + 1`, capped here). Default 32.
    pub max_time_samples: u32,
}

impl Default for TimingConfig {
    fn default() -> Self {
        Self { fps: 60.0, exposure_s: 1.0e-3, line_time_s: 9.45e-6, max_time_samples: 32 }
    }
}

impl TimingConfig {
    fn validate(&self, height_px: u32) -> Result<()> {
        check_range("camera.timing.fps", self.fps, 0.1, 10_000.0)?;
        check_range("camera.timing.exposure_s", self.exposure_s, 1e-6, 1.0)?;
        check_range("camera.timing.line_time_s", self.line_time_s, 0.0, 1e-3)?;
        let frame_s = 1.0 / self.fps;
        if self.line_time_s * f64::from(height_px) + self.exposure_s > frame_s {
            return Err(invalid(
                "camera.timing.exposure_s",
                format!(
                    "readout ({height_px} rows × line_time_s) plus exposure must fit in one frame ({frame_s} s)"
                ),
            ));
        }
        if !(1..=256).contains(&self.max_time_samples) {
            return Err(invalid("camera.timing.max_time_samples", "must be in [1, 256]"));
        }
        Ok(())
    }
}

/// The IMX219 photosites and ADC.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    /// Photo-electrons collected by a green photosite at the image centre looking at a white
    /// (reflectance 1) floor, per millisecond of exposure, e⁻/ms. Default 3600 (a white granule
    /// of reflectance ≈ 0.85 then gives ≈ 3060 e⁻ at 1 ms: near, but below, full well and ADC
    /// saturation).
    pub centre_white_e_per_ms: f64,
    /// Relative colour response [R, G, B] of the sensor under the LED ring, unitless.
    /// Default [0.51, 1.0, 0.46] (IMX219 under 3200 K).
    pub colour_response: [f64; 3],
    /// Full-well capacity, electrons. Default 4300.
    pub full_well_e: f64,
    /// Read noise standard deviation, electrons. Default 2.5.
    pub read_noise_e: f64,
    /// Electrons per DN at unity analog gain, e⁻/DN. Default 4.4.
    pub e_per_dn: f64,
    /// Analog gain, unitless, in [1, 10.7]. Default 1.0.
    pub analog_gain: f64,
    /// Black level, DN. Default 64.
    pub black_level_dn: f64,
    /// Saturation (white level) of the 10-bit ADC, DN. Default 1023.
    pub white_level_dn: f64,
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self {
            centre_white_e_per_ms: 3600.0,
            colour_response: [0.51, 1.0, 0.46],
            full_well_e: 4300.0,
            read_noise_e: 2.5,
            e_per_dn: 4.4,
            analog_gain: 1.0,
            black_level_dn: 64.0,
            white_level_dn: 1023.0,
        }
    }
}

impl SensorConfig {
    fn validate(&self) -> Result<()> {
        check_range("camera.sensor.centre_white_e_per_ms", self.centre_white_e_per_ms, 1e-3, 1e8)?;
        for (k, &v) in self.colour_response.iter().enumerate() {
            check_range(&format!("camera.sensor.colour_response[{k}]"), v, 1e-3, 10.0)?;
        }
        check_range("camera.sensor.full_well_e", self.full_well_e, 1.0, 1e7)?;
        check_range("camera.sensor.read_noise_e", self.read_noise_e, 0.0, 1000.0)?;
        check_range("camera.sensor.e_per_dn", self.e_per_dn, 1e-3, 1e4)?;
        check_range("camera.sensor.analog_gain", self.analog_gain, 1.0, MAX_ANALOG_GAIN)?;
        check_range("camera.sensor.black_level_dn", self.black_level_dn, 0.0, 1022.0)?;
        check_range("camera.sensor.white_level_dn", self.white_level_dn, 1.0, 1023.0)?;
        if self.white_level_dn <= self.black_level_dn {
            return Err(invalid("camera.sensor.white_level_dn", "must exceed camera.sensor.black_level_dn"));
        }
        Ok(())
    }
}

/// The image signal processor.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct IspConfig {
    /// Divide by the lens' modelled relative illumination (vignetting) after black-level
    /// subtraction, as the Pi's ALSC does. The LED ring's falloff is not corrected. Default true.
    pub lens_shading_correction: bool,
    /// White-balance gains [R, G, B], unitless. Default [1/0.51, 1, 1/0.46]: they undo the
    /// default colour response.
    pub white_balance: [f64; 3],
    /// Digital gain after white balance, unitless: a white (reflectance 1) floor at the centre
    /// maps to linear `digital_gain`. Default 0.55: the frames come out as dark as the paper's
    /// raw floor images (its Figure 3, left), with the black matrix near sRGB 40 and white
    /// granules near 170.
    pub digital_gain: f64,
}

impl Default for IspConfig {
    fn default() -> Self {
        Self {
            lens_shading_correction: true,
            white_balance: [1.0 / 0.51, 1.0, 1.0 / 0.46],
            digital_gain: 0.55,
        }
    }
}

impl IspConfig {
    fn validate(&self) -> Result<()> {
        for (k, &v) in self.white_balance.iter().enumerate() {
            check_range(&format!("camera.isp.white_balance[{k}]"), v, 1e-3, 100.0)?;
        }
        check_range("camera.isp.digital_gain", self.digital_gain, 1e-3, 100.0)?;
        Ok(())
    }
}

/// One switch per non-ideal effect. All default to on; [`super::CameraConfig::clean`] turns
/// them all off.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Effects {
    /// Brown-Conrady lens distortion and its bilinear correction remap. Default true.
    pub distortion: bool,
    /// Lens relative illumination (cos⁴ plus extra falloff). Default true.
    pub vignetting: bool,
    /// LED-ring irradiance falloff across the footprint. Default true.
    pub led_falloff: bool,
    /// Specular glare of the LEDs on a glossy floor. Default true.
    pub glare: bool,
    /// Defocus blur from height changes (`RobotPose::dz_m`). Default true.
    pub defocus: bool,
    /// Motion blur: integration over the exposure. Default true.
    pub motion_blur: bool,
    /// Rolling shutter: rows start exposing one line time apart. Default true.
    pub rolling_shutter: bool,
    /// Poisson shot noise. Default true.
    pub shot_noise: bool,
    /// Gaussian read noise. Default true.
    pub read_noise: bool,
    /// 10-bit quantisation of the ADC (off: DN stay real-valued). Default true.
    pub quantisation: bool,
    /// Full-well and ADC clipping. Default true.
    pub saturation: bool,
    /// RGGB colour filter array and demosaicing (off: every photosite sees R, G and B).
    /// Default true.
    pub bayer: bool,
}

impl Default for Effects {
    fn default() -> Self {
        Self::all(true)
    }
}

impl Effects {
    /// Every switch set to `on`.
    pub fn all(on: bool) -> Self {
        Self {
            distortion: on,
            vignetting: on,
            led_falloff: on,
            glare: on,
            defocus: on,
            motion_blur: on,
            rolling_shutter: on,
            shot_noise: on,
            read_noise: on,
            quantisation: on,
            saturation: on,
            bayer: on,
        }
    }

    /// The names of the switches, in declaration order (for tests and reports).
    pub const NAMES: [&'static str; 12] = [
        "distortion",
        "vignetting",
        "led_falloff",
        "glare",
        "defocus",
        "motion_blur",
        "rolling_shutter",
        "shot_noise",
        "read_noise",
        "quantisation",
        "saturation",
        "bayer",
    ];

    /// Mutable access to a switch by name; `None` for an unknown name.
    pub fn switch_mut(&mut self, name: &str) -> Option<&mut bool> {
        Some(match name {
            "distortion" => &mut self.distortion,
            "vignetting" => &mut self.vignetting,
            "led_falloff" => &mut self.led_falloff,
            "glare" => &mut self.glare,
            "defocus" => &mut self.defocus,
            "motion_blur" => &mut self.motion_blur,
            "rolling_shutter" => &mut self.rolling_shutter,
            "shot_noise" => &mut self.shot_noise,
            "read_noise" => &mut self.read_noise,
            "quantisation" => &mut self.quantisation,
            "saturation" => &mut self.saturation,
            "bayer" => &mut self.bayer,
            _ => return None,
        })
    }
}

pub(crate) fn validate_all(
    geometry: &GeometryConfig,
    optics: &OpticsConfig,
    leds: &LedRingConfig,
    timing: &TimingConfig,
    sensor: &SensorConfig,
    isp: &IspConfig,
) -> Result<()> {
    geometry.validate()?;
    optics.validate(geometry.height_m)?;
    leds.validate(geometry.height_m)?;
    timing.validate(geometry.height_px)?;
    sensor.validate()?;
    isp.validate()
}

fn invalid(field: impl Into<String>, reason: impl Into<String>) -> SynthError {
    SynthError::invalid(field, reason)
}

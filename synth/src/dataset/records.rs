//! What a dataset holds: the run's metadata, its frames and motion capture, and the invariants
//! every writer checks before a record is written (and every reader after it is read).

use serde::{Deserialize, Serialize};

use super::codec::{EncodedImage, ImageFormat};
use crate::camera::Calibration;
use crate::error::{Result, SynthError};

/// Largest timestamp a dataset can hold, seconds (`u64` nanoseconds, with margin).
pub const MAX_T_S: f64 = 1.0e10;

/// Name of the MCAP metadata record that describes the run.
pub const MCAP_METADATA_NAME: &str = "koala";

/// What a run is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RunKind {
    /// A mapping run (zigzag coverage, builds the map).
    Mapping,
    /// An evaluation run (localized against a map).
    Evaluation,
    /// Foreign data imported without a `meta.json` (a real recording, another simulator).
    Imported,
}

impl RunKind {
    /// `"mapping"`, `"evaluation"` or `"imported"`.
    pub fn as_str(&self) -> &'static str {
        match self {
            RunKind::Mapping => "mapping",
            RunKind::Evaluation => "evaluation",
            RunKind::Imported => "imported",
        }
    }

    /// Parses [`RunKind::as_str`].
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "mapping" => Some(RunKind::Mapping),
            "evaluation" => Some(RunKind::Evaluation),
            "imported" => Some(RunKind::Imported),
            _ => None,
        }
    }
}

/// Everything a dataset says about how its run was made.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunMeta {
    /// Name of the run, e.g. `eval-144m2-03`.
    pub run_name: String,
    /// Mapping or evaluation.
    pub run_kind: RunKind,
    /// The resolved scenario, as TOML, so that every file says how it was made (may be empty
    /// for imported data).
    pub scenario_toml: String,
    /// Version of koala that wrote the run.
    pub koala_version: String,
    /// The run's seed (0 for imported data).
    pub seed: u64,
    /// Nominal frame rate, frames per second (> 0).
    pub fps: f64,
    /// Nominal motion-capture rate, Hz (≥ 0; 0 when the run has no mocap).
    pub mocap_rate_hz: f64,
    /// How every frame image of the run is stored.
    pub image_format: ImageFormat,
    /// Calibration of the output images.
    pub calibration: Calibration,
}

impl RunMeta {
    /// Checks the ranges; errors name the field (`meta.…`).
    pub fn validate(&self) -> Result<()> {
        if !(self.fps.is_finite() && self.fps > 0.0) {
            return Err(SynthError::invalid("meta.fps", format!("{} must be finite and > 0", self.fps)));
        }
        if !(self.mocap_rate_hz.is_finite() && self.mocap_rate_hz >= 0.0) {
            return Err(SynthError::invalid(
                "meta.mocap_rate_hz",
                format!("{} must be finite and >= 0", self.mocap_rate_hz),
            ));
        }
        validate_calibration(&self.calibration, "meta.calibration")?;
        self.image_format.validate("meta.image_format")
    }
}

/// Checks a calibration read from a dataset: a non-empty image, focal lengths, pixel scales and
/// height finite and > 0, every other number finite. Errors name `{prefix}.{field}`.
pub fn validate_calibration(c: &Calibration, prefix: &str) -> Result<()> {
    if c.width_px == 0 || c.height_px == 0 {
        return Err(SynthError::invalid(
            format!("{prefix}.width_px"),
            format!("image size {}x{} must be at least 1x1", c.width_px, c.height_px),
        ));
    }
    for (field, v) in [
        ("fx_px", c.fx_px),
        ("fy_px", c.fy_px),
        ("m_per_px_x", c.m_per_px_x),
        ("m_per_px_y", c.m_per_px_y),
        ("height_m", c.height_m),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(SynthError::invalid(
                format!("{prefix}.{field}"),
                format!("{v} must be finite and > 0"),
            ));
        }
    }
    let others = [("cx_px", c.cx_px), ("cy_px", c.cy_px)].into_iter().chain(
        c.distortion
            .iter()
            .map(|&v| ("distortion", v))
            .chain(c.robot_from_camera.iter().map(|&v| ("robot_from_camera", v))),
    );
    for (field, v) in others {
        if !v.is_finite() {
            return Err(SynthError::invalid(format!("{prefix}.{field}"), format!("{v} must be finite")));
        }
    }
    Ok(())
}

/// One motion-capture sample: the robot marker pose in the world frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MocapRecord {
    /// Time, seconds from the start of the run.
    pub t_s: f64,
    /// World x, metres.
    pub x_m: f64,
    /// World y, metres.
    pub y_m: f64,
    /// Heading about world z, radians.
    pub yaw_rad: f64,
}

/// One frame of a run, as stored.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameRecord {
    /// Frame index in its run (strictly increasing; at most `u32::MAX` in MCAP).
    pub index: u64,
    /// Timestamp, seconds from the start of the run (strictly increasing, ≥ 0).
    pub t_s: f64,
    /// The encoded image; its size must equal the calibration's.
    pub image: EncodedImage,
    /// Exact `world_from_camera` `[x_m, y_m, yaw_rad]` at `t_s` (koala only; for imported folder
    /// data without `exact.csv` the recorded pose, else NaN).
    pub world_from_camera_exact: [f64; 3],
    /// Ground truth as recorded: mocap interpolated to `t_s`, `[x_m, y_m, yaw_rad]`.
    pub world_from_camera_recorded: Option<[f64; 3]>,
    /// Class per pixel, when labels were rendered.
    pub class_mask: Option<Vec<u8>>,
    /// Granule id per pixel (0 on the matrix), when labels were rendered.
    pub id_mask: Option<Vec<u64>>,
}

/// A frame's poses without its image ([`DatasetReader::poses`](super::DatasetReader::poses)).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FramePoses {
    /// Frame index in its run.
    pub index: u64,
    /// Timestamp, seconds from the start of the run.
    pub t_s: f64,
    /// As [`FrameRecord::world_from_camera_exact`].
    pub world_from_camera_exact: [f64; 3],
    /// As [`FrameRecord::world_from_camera_recorded`].
    pub world_from_camera_recorded: Option<[f64; 3]>,
}

impl FrameRecord {
    /// A frame with its exact pose and nothing optional.
    pub fn new(index: u64, t_s: f64, image: EncodedImage, world_from_camera_exact: [f64; 3]) -> Self {
        Self {
            index,
            t_s,
            image,
            world_from_camera_exact,
            world_from_camera_recorded: None,
            class_mask: None,
            id_mask: None,
        }
    }
}

/// Converts seconds to the nanoseconds used as MCAP log time.
pub(crate) fn t_to_ns(t_s: f64) -> Result<u64> {
    if !(t_s.is_finite() && (0.0..=MAX_T_S).contains(&t_s)) {
        return Err(SynthError::invalid("t_s", format!("{t_s} must be finite and in [0, {MAX_T_S}] s")));
    }
    Ok((t_s * 1e9).round() as u64)
}

/// The nominal rate of `n` samples spread over `span_s` seconds, for data that does not say it:
/// `(n − 1) / span`, or 1 Hz when there are fewer than two samples or no span.
pub(crate) fn estimated_rate_hz(n: usize, span_s: f64) -> f64 {
    if n > 1 && span_s > 0.0 { (n - 1) as f64 / span_s } else { 1.0 }
}

/// Converts MCAP nanoseconds back to seconds.
pub(crate) fn ns_to_t(ns: u64) -> f64 {
    ns as f64 * 1e-9
}

/// Checks the per-frame invariants every writer enforces.
#[derive(Debug, Default)]
pub(crate) struct FrameChecker {
    last: Option<(u64, f64)>,
}

impl FrameChecker {
    pub fn check(&mut self, meta: &RunMeta, frame: &FrameRecord) -> Result<()> {
        let field = |f: &str| format!("frame[{}].{f}", frame.index);
        t_to_ns(frame.t_s).map_err(|_| {
            SynthError::invalid(field("t_s"), format!("{} must be finite and in [0, {MAX_T_S}] s", frame.t_s))
        })?;
        if let Some((index, t_s)) = self.last {
            if frame.index <= index {
                return Err(SynthError::invalid(
                    field("index"),
                    format!("{} does not follow the previous index {index}", frame.index),
                ));
            }
            // Compared in whole nanoseconds, the resolution of MCAP log times.
            if t_to_ns(frame.t_s)? <= t_to_ns(t_s)? {
                return Err(SynthError::invalid(
                    field("t_s"),
                    format!("{} s is not at least 1 ns after the previous frame's {t_s} s", frame.t_s),
                ));
            }
        }
        let (w, h) = (meta.calibration.width_px, meta.calibration.height_px);
        if (frame.image.width, frame.image.height) != (w, h) {
            return Err(SynthError::invalid(
                field("image"),
                format!(
                    "{}x{} differs from the calibration's {w}x{h}",
                    frame.image.width, frame.image.height
                ),
            ));
        }
        if frame.image.format != meta.image_format {
            return Err(SynthError::invalid(
                field("image.format"),
                format!("{:?} differs from the run's {:?}", frame.image.format, meta.image_format),
            ));
        }
        if frame.image.format == ImageFormat::Raw && frame.image.data.len() != (w as usize) * (h as usize) * 3
        {
            return Err(SynthError::invalid(
                field("image.data"),
                format!("{} raw bytes, expected {w}x{h}x3", frame.image.data.len()),
            ));
        }
        if !frame.world_from_camera_exact.iter().all(|v| v.is_finite()) {
            return Err(SynthError::invalid(field("world_from_camera_exact"), "must be finite"));
        }
        if let Some(p) = frame.world_from_camera_recorded
            && !p.iter().all(|v| v.is_finite())
        {
            return Err(SynthError::invalid(field("world_from_camera_recorded"), "must be finite"));
        }
        let pixels = (w as usize) * (h as usize);
        if let Some(m) = &frame.class_mask
            && m.len() != pixels
        {
            return Err(SynthError::invalid(
                field("class_mask"),
                format!("{} values, expected {pixels}", m.len()),
            ));
        }
        if let Some(m) = &frame.id_mask
            && m.len() != pixels
        {
            return Err(SynthError::invalid(
                field("id_mask"),
                format!("{} values, expected {pixels}", m.len()),
            ));
        }
        self.last = Some((frame.index, frame.t_s));
        Ok(())
    }
}

/// Checks mocap samples: finite, strictly increasing times in range.
pub(crate) fn check_mocap(mocap: &[MocapRecord]) -> Result<()> {
    let mut last = None;
    for (i, m) in mocap.iter().enumerate() {
        t_to_ns(m.t_s)
            .map_err(|_| SynthError::invalid(format!("mocap[{i}].t_s"), format!("{} out of range", m.t_s)))?;
        if !(m.x_m.is_finite() && m.y_m.is_finite() && m.yaw_rad.is_finite()) {
            return Err(SynthError::invalid(format!("mocap[{i}]"), "pose must be finite"));
        }
        if let Some(t) = last
            && t_to_ns(m.t_s)? <= t_to_ns(t)?
        {
            return Err(SynthError::invalid(
                format!("mocap[{i}].t_s"),
                format!("{} s is not after the previous sample's {t} s", m.t_s),
            ));
        }
        last = Some(m.t_s);
    }
    Ok(())
}

//! Dataset I/O: one MCAP file (Foxglove protobuf schemas) or one plain folder per run.
//!
//! - [`DatasetWriter`] writes a run: [`RunMeta`] first, the run's motion-capture samples
//!   ([`MocapRecord`]), then [`FrameRecord`]s in time order. Images arrive already encoded
//!   ([`encode_rgb`], or [`encode_rgb_par`] on the rayon pool); label masks are encoded in
//!   parallel by [`DatasetWriter::write_frames`]; one thread writes. The output is written to a
//!   hidden sibling of the writer's own (`.NAME.<pid>.<random>.partial`) and renamed on
//!   [`DatasetWriter::finish`], so a final name always means a complete run ([`is_complete`]).
//! - [`DatasetReader`] opens either format (auto-detected), gives the [`RunMeta`] and mocap,
//!   and streams frames with their images still encoded ([`decode`] gives rgb8).
//!
//! Output is deterministic: the same records give the same bytes (no wall clock anywhere).
//!
//! ```
//! use koala_synth::dataset::{self, DatasetFormat, DatasetReader, DatasetWriter, FrameRecord, ImageFormat, RunKind, RunMeta};
//! use koala_synth::Calibration;
//!
//! let calibration = Calibration {
//!     width_px: 8, height_px: 6, fx_px: 100.0, fy_px: 100.0, cx_px: 4.0, cy_px: 3.0,
//!     m_per_px_x: 1e-4, m_per_px_y: 1e-4, height_m: 0.05, distortion: [0.0; 5],
//!     robot_from_camera: [0.0; 3],
//! };
//! let meta = RunMeta {
//!     run_name: "demo".into(), run_kind: RunKind::Evaluation, scenario_toml: String::new(),
//!     koala_version: "0.1.0".into(), seed: 1, fps: 60.0, mocap_rate_hz: 200.0,
//!     image_format: ImageFormat::Png, calibration,
//! };
//! let dir = tempfile::tempdir().unwrap();
//! let path = dir.path().join("demo.mcap");
//! let mut writer = DatasetWriter::create(&path, DatasetFormat::Mcap, &meta, &[]).unwrap();
//! let image = dataset::encode_rgb(&[128; 8 * 6 * 3], 8, 6, ImageFormat::Png).unwrap();
//! writer.write_frame(&FrameRecord::new(0, 0.0, image, [1.0, 2.0, 0.5])).unwrap();
//! writer.finish().unwrap();
//!
//! let reader = DatasetReader::open(&path).unwrap();
//! let frames: Vec<_> = reader.frames().collect::<Result<_, _>>().unwrap();
//! assert_eq!(frames[0].world_from_camera_exact, [1.0, 2.0, 0.5]);
//! assert_eq!(dataset::decode(&frames[0].image).unwrap(), vec![128; 8 * 6 * 3]);
//! ```
//!
#![doc = include_str!("FORMAT.md")]

mod codec;
mod folder;
mod mcap_io;
mod partial;
mod proto;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub(crate) use self::partial::{create_partial_dir, create_partial_file};
pub use self::partial::{create_partial_tempdir, output_file_permissions, partial_path};

use crate::camera::Calibration;
use crate::error::{Result, SynthError};

pub use codec::{
    EncodedImage, ImageFormat, MAX_IDS_PER_FRAME, decode, decode_frame, encode_rgb, encode_rgb_par,
    encoded_dimensions,
};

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

/// A frame's poses without its image ([`DatasetReader::poses`]).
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

/// Which container a run is written to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DatasetFormat {
    /// One `.mcap` file.
    Mcap,
    /// One folder (see the layout above).
    Folder,
}

/// Whether a finished dataset exists at `path` (writers only create the final name on
/// [`DatasetWriter::finish`]), so a resumed job can skip it.
pub fn is_complete(path: impl AsRef<Path>) -> bool {
    path.as_ref().exists()
}

/// Converts seconds to the nanoseconds used as MCAP log time.
pub(crate) fn t_to_ns(t_s: f64) -> Result<u64> {
    if !(t_s.is_finite() && (0.0..=MAX_T_S).contains(&t_s)) {
        return Err(SynthError::invalid("t_s", format!("{t_s} must be finite and in [0, {MAX_T_S}] s")));
    }
    Ok((t_s * 1e9).round() as u64)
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

/// Label masks of one frame, encoded (in parallel) before the single-threaded write.
#[derive(Debug, Default)]
pub(crate) struct EncodedLabels {
    pub class_png: Option<Vec<u8>>,
    pub id: Option<(Vec<u8>, codec::IdTable)>,
}

pub(crate) fn encode_labels(frame: &FrameRecord) -> Result<EncodedLabels> {
    let (w, h) = (frame.image.width, frame.image.height);
    Ok(EncodedLabels {
        class_png: frame.class_mask.as_deref().map(|m| codec::encode_class_mask(m, w, h)).transpose()?,
        id: frame.id_mask.as_deref().map(|m| codec::encode_id_mask(m, w, h, frame.index)).transpose()?,
    })
}

enum WriterInner {
    Mcap(Box<mcap_io::McapRunWriter>),
    Folder(Box<folder::FolderRunWriter>),
}

/// Writes one run to an MCAP file or a folder, atomically (see the module docs).
pub struct DatasetWriter {
    inner: WriterInner,
    meta: RunMeta,
    checker: FrameChecker,
}

impl DatasetWriter {
    /// Starts a run at `path` (written to its own `.NAME.<pid>.<random>.partial` until [`DatasetWriter::finish`]).
    /// `mocap` holds the run's motion-capture samples in time order; they are interleaved with
    /// the frames by time. Errors if `path` already exists (check [`is_complete`] to resume).
    pub fn create(path: &Path, format: DatasetFormat, meta: &RunMeta, mocap: &[MocapRecord]) -> Result<Self> {
        meta.validate()?;
        check_mocap(mocap)?;
        if path.exists() {
            return Err(SynthError::io(
                path,
                std::io::Error::new(
                    std::io::ErrorKind::AlreadyExists,
                    "dataset already exists: delete it, or skip the run (is_complete)",
                ),
            ));
        }
        let inner = match format {
            DatasetFormat::Mcap => {
                WriterInner::Mcap(Box::new(mcap_io::McapRunWriter::create(path, meta, mocap)?))
            }
            DatasetFormat::Folder => {
                WriterInner::Folder(Box::new(folder::FolderRunWriter::create(path, meta, mocap)?))
            }
        };
        Ok(Self { inner, meta: meta.clone(), checker: FrameChecker::default() })
    }

    /// Writes one frame (after every earlier frame in time).
    pub fn write_frame(&mut self, frame: &FrameRecord) -> Result<()> {
        self.checker.check(&self.meta, frame)?;
        let labels = encode_labels(frame)?;
        self.write_checked(frame, labels)
    }

    /// Writes frames in order, encoding their label masks on the rayon pool first.
    pub fn write_frames(&mut self, frames: &[FrameRecord]) -> Result<()> {
        use rayon::prelude::*;
        for f in frames {
            self.checker.check(&self.meta, f)?;
        }
        let labels: Vec<EncodedLabels> = frames.par_iter().map(encode_labels).collect::<Result<_>>()?;
        for (frame, labels) in frames.iter().zip(labels) {
            self.write_checked(frame, labels)?;
        }
        Ok(())
    }

    fn write_checked(&mut self, frame: &FrameRecord, labels: EncodedLabels) -> Result<()> {
        match &mut self.inner {
            WriterInner::Mcap(w) => w.write_frame(frame, labels),
            WriterInner::Folder(w) => w.write_frame(frame, labels),
        }
    }

    /// Writes the remaining mocap and the indexes, then renames the run to its final name,
    /// which it returns.
    pub fn finish(self) -> Result<PathBuf> {
        match self.inner {
            WriterInner::Mcap(w) => w.finish(),
            WriterInner::Folder(w) => w.finish(),
        }
    }
}

/// A dataset's [`RunMeta`] without opening it whole: an MCAP file's metadata record is read
/// from the file's start; a folder is opened (its tables, no image). [`DatasetReader::open`]
/// still validates everything.
pub fn read_meta(path: impl AsRef<Path>) -> Result<RunMeta> {
    let path = path.as_ref();
    let md = std::fs::metadata(path).map_err(|e| SynthError::io(path, e))?;
    if md.is_dir() {
        Ok(folder::FolderRunReader::open(path)?.meta().clone())
    } else {
        mcap_io::read_mcap_meta(path)
    }
}

enum ReaderInner {
    Mcap(mcap_io::McapRunReader),
    Folder(folder::FolderRunReader),
}

/// Reads a run from an MCAP file or a folder (auto-detected).
pub struct DatasetReader {
    inner: ReaderInner,
}

impl DatasetReader {
    /// Opens a dataset: a folder is read as the folder layout, a file as MCAP.
    ///
    /// MCAP files are validated in one streaming pass at open (structure, CRCs, channels,
    /// metadata, times, the per-frame join and the poses), without decoding images; it keeps
    /// the mocap and every frame's poses, and [`Self::frames`] then streams a second pass.
    /// Memory stays at about one chunk (1 MiB) plus one frame, and the poses.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let md = std::fs::metadata(path).map_err(|e| SynthError::io(path, e))?;
        let inner = if md.is_dir() {
            ReaderInner::Folder(folder::FolderRunReader::open(path)?)
        } else {
            ReaderInner::Mcap(mcap_io::McapRunReader::open(path)?)
        };
        Ok(Self { inner })
    }

    /// The container format.
    pub fn format(&self) -> DatasetFormat {
        match self.inner {
            ReaderInner::Mcap(_) => DatasetFormat::Mcap,
            ReaderInner::Folder(_) => DatasetFormat::Folder,
        }
    }

    /// The run's metadata.
    pub fn meta(&self) -> &RunMeta {
        match &self.inner {
            ReaderInner::Mcap(r) => r.meta(),
            ReaderInner::Folder(r) => r.meta(),
        }
    }

    /// Number of frames in the run.
    pub fn frame_count(&self) -> usize {
        match &self.inner {
            ReaderInner::Mcap(r) => r.frame_count(),
            ReaderInner::Folder(r) => r.frame_count(),
        }
    }

    /// The motion-capture samples, in time order (empty when the run has none).
    pub fn mocap(&self) -> Result<Vec<MocapRecord>> {
        match &self.inner {
            ReaderInner::Mcap(r) => Ok(r.mocap().to_vec()),
            ReaderInner::Folder(r) => Ok(r.mocap().to_vec()),
        }
    }

    /// Every frame's poses, in frame order, without reading an image: kept at open (MCAP) or
    /// read from the pose tables (folder). They equal the poses [`Self::frames`] yields.
    pub fn poses(&self) -> &[FramePoses] {
        match &self.inner {
            ReaderInner::Mcap(r) => r.poses(),
            ReaderInner::Folder(r) => r.poses(),
        }
    }

    /// Streams the frames in order. The iterator ends after its first error.
    pub fn frames(&self) -> Frames<'_> {
        let inner: Box<dyn Iterator<Item = Result<FrameRecord>> + Send + '_> = match &self.inner {
            ReaderInner::Mcap(r) => Box::new(r.frames()),
            ReaderInner::Folder(r) => Box::new(r.frames()),
        };
        Frames { inner, failed: false }
    }
}

/// Streaming iterator over a run's frames (see [`DatasetReader::frames`]).
pub struct Frames<'a> {
    inner: Box<dyn Iterator<Item = Result<FrameRecord>> + Send + 'a>,
    failed: bool,
}

impl Iterator for Frames<'_> {
    type Item = Result<FrameRecord>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed {
            return None;
        }
        let item = self.inner.next();
        if matches!(item, Some(Err(_))) {
            self.failed = true;
        }
        item
    }
}

#[cfg(test)]
mod tests {
    use super::partial::tests::partials;
    use super::*;

    pub(super) const W: u32 = 24;
    pub(super) const H: u32 = 16;

    pub(super) fn calibration() -> Calibration {
        Calibration {
            width_px: W,
            height_px: H,
            fx_px: 560.0,
            fy_px: 750.5,
            cx_px: 11.5,
            cy_px: 7.5,
            m_per_px_x: 7.83e-5,
            m_per_px_y: 5.83e-5,
            height_m: 0.044,
            distortion: [-0.1, 0.02, 1e-4, -2e-4, 0.003],
            robot_from_camera: [0.1, -0.02, 0.25],
        }
    }

    pub(super) fn meta(format: ImageFormat) -> RunMeta {
        RunMeta {
            run_name: "eval-test".into(),
            run_kind: RunKind::Evaluation,
            scenario_toml: "[run]\nseed = 7\nname = \"eval-test\"\n".into(),
            koala_version: "0.1.0-test".into(),
            seed: 7,
            fps: 60.0,
            mocap_rate_hz: 200.0,
            image_format: format,
            calibration: calibration(),
        }
    }

    pub(super) fn rgb(i: u64) -> Vec<u8> {
        (0..W * H * 3).map(|k| ((k as u64 * 13 + i * 31 + (k as u64 / 7) * i) % 256) as u8).collect()
    }

    pub(super) fn frames(format: ImageFormat, n: u64, labels: bool) -> Vec<FrameRecord> {
        (0..n)
            .map(|i| {
                let t_s = 0.01 + i as f64 / 60.0;
                let mut f = FrameRecord::new(
                    i * 2 + 3,
                    t_s,
                    encode_rgb(&rgb(i), W, H, format).unwrap(),
                    [0.3 * t_s + 1.0, -0.2 * t_s, 0.5 - 0.7 * t_s],
                );
                if i % 3 != 1 {
                    f.world_from_camera_recorded =
                        Some([0.3 * t_s + 1.001, -0.2 * t_s - 0.002, 0.5 - 0.7 * t_s]);
                }
                if labels {
                    f.class_mask = Some((0..W * H).map(|k| ((k as u64 + i) % 4) as u8).collect());
                    f.id_mask = Some(
                        (0..W * H)
                            .map(|k| if k % 5 == 0 { 0 } else { (u64::MAX - i) ^ (k as u64 / 40) })
                            .collect(),
                    );
                }
                f
            })
            .collect()
    }

    pub(super) fn mocap(n: usize) -> Vec<MocapRecord> {
        (0..n)
            .map(|k| {
                let t_s = k as f64 * 0.005;
                MocapRecord { t_s, x_m: 1.0 + 0.3 * t_s, y_m: -0.2 * t_s, yaw_rad: 0.5 - 0.7 * t_s }
            })
            .collect()
    }

    pub(super) fn write(
        path: &Path,
        format: DatasetFormat,
        meta: &RunMeta,
        mocap: &[MocapRecord],
        frames: &[FrameRecord],
    ) {
        let mut w = DatasetWriter::create(path, format, meta, mocap).unwrap();
        let (a, b) = frames.split_at(frames.len() / 2);
        for f in a {
            w.write_frame(f).unwrap();
        }
        w.write_frames(b).unwrap();
        assert_eq!(w.finish().unwrap(), path);
    }

    /// Opens and reads every frame (see [`assert_poses_match`]).
    fn read_all(path: &Path) -> (DatasetReader, Vec<FrameRecord>) {
        let r = DatasetReader::open(path).unwrap();
        let frames = r.frames().collect::<Result<Vec<_>>>().unwrap();
        assert_poses_match(&r, &frames, path);
        (r, frames)
    }

    /// The poses kept at open equal the frames' (bit for bit, NaN included).
    pub(super) fn assert_poses_match(r: &DatasetReader, frames: &[FrameRecord], path: &Path) {
        let bits = |p: [f64; 3]| p.map(f64::to_bits);
        let from_frames: Vec<_> = frames
            .iter()
            .map(|f| {
                (
                    f.index,
                    f.t_s.to_bits(),
                    bits(f.world_from_camera_exact),
                    f.world_from_camera_recorded.map(bits),
                )
            })
            .collect();
        let kept: Vec<_> = r
            .poses()
            .iter()
            .map(|p| {
                (
                    p.index,
                    p.t_s.to_bits(),
                    bits(p.world_from_camera_exact),
                    p.world_from_camera_recorded.map(bits),
                )
            })
            .collect();
        assert_eq!(kept, from_frames, "{}: poses() and frames() disagree", path.display());
    }

    fn dir_bytes(root: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
        let mut out = BTreeMap::new();
        let mut stack = vec![root.to_path_buf()];
        while let Some(d) = stack.pop() {
            for e in std::fs::read_dir(&d).unwrap() {
                let p = e.unwrap().path();
                if p.is_dir() {
                    stack.push(p);
                } else {
                    out.insert(p.strip_prefix(root).unwrap().to_path_buf(), std::fs::read(&p).unwrap());
                }
            }
        }
        out
    }

    use std::collections::BTreeMap;

    fn assert_pose_close(a: [f64; 3], b: [f64; 3], what: &str) {
        assert_eq!(a[0], b[0], "{what} x");
        assert_eq!(a[1], b[1], "{what} y");
        assert!((a[2] - b[2]).abs() < 1e-14, "{what} yaw {} vs {}", a[2], b[2]);
    }

    #[test]
    fn mcap_round_trip_keeps_every_record() {
        let dir = tempfile::tempdir().unwrap();
        for format in [ImageFormat::Png, ImageFormat::Jpeg { quality: 90 }, ImageFormat::Raw] {
            let path = dir.path().join(format!("run-{}.mcap", format.extension()));
            let (m, mc, fr) = (meta(format), mocap(100), frames(format, 7, true));
            write(&path, DatasetFormat::Mcap, &m, &mc, &fr);
            let (r, back) = read_all(&path);
            assert_eq!(r.format(), DatasetFormat::Mcap);
            assert_eq!(r.meta(), &m);
            assert_eq!(read_meta(&path).unwrap(), m);
            assert_eq!(r.frame_count(), fr.len());
            let mocap_back = r.mocap().unwrap();
            assert_eq!(mocap_back.len(), mc.len());
            for (a, b) in mocap_back.iter().zip(&mc) {
                assert!((a.t_s - b.t_s).abs() <= 0.5e-9);
                assert_pose_close([a.x_m, a.y_m, a.yaw_rad], [b.x_m, b.y_m, b.yaw_rad], "mocap");
            }
            assert_eq!(back.len(), fr.len());
            for (a, b) in back.iter().zip(&fr) {
                assert_eq!(a.index, b.index);
                assert!((a.t_s - b.t_s).abs() <= 0.5e-9, "t {} vs {}", a.t_s, b.t_s);
                assert_eq!(a.image, b.image);
                assert_pose_close(a.world_from_camera_exact, b.world_from_camera_exact, "exact");
                assert_eq!(a.world_from_camera_recorded.is_some(), b.world_from_camera_recorded.is_some());
                if let (Some(x), Some(y)) = (a.world_from_camera_recorded, b.world_from_camera_recorded) {
                    assert_pose_close(x, y, "recorded");
                }
                assert_eq!(a.class_mask, b.class_mask);
                assert_eq!(a.id_mask, b.id_mask);
            }
        }
    }

    #[test]
    fn folder_round_trip_is_exact() {
        let dir = tempfile::tempdir().unwrap();
        for format in [ImageFormat::Png, ImageFormat::Jpeg { quality: 80 }, ImageFormat::Raw] {
            let path = dir.path().join(format!("run-{}", format.extension()));
            let (m, mc, fr) = (meta(format), mocap(50), frames(format, 6, true));
            write(&path, DatasetFormat::Folder, &m, &mc, &fr);
            let (r, back) = read_all(&path);
            assert_eq!(r.format(), DatasetFormat::Folder);
            assert_eq!(r.meta(), &m);
            assert_eq!(read_meta(&path).unwrap(), m);
            assert_eq!(r.mocap().unwrap(), mc);
            assert_eq!(back, fr);
        }
    }

    #[test]
    fn writing_twice_gives_identical_bytes() {
        let dir = tempfile::tempdir().unwrap();
        let (m, mc, fr) = (meta(ImageFormat::Png), mocap(40), frames(ImageFormat::Png, 5, true));
        let a = dir.path().join("a.mcap");
        let b = dir.path().join("b.mcap");
        write(&a, DatasetFormat::Mcap, &m, &mc, &fr);
        // Second copy written frame by frame on a one-thread pool.
        let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
        pool.install(|| write(&b, DatasetFormat::Mcap, &m, &mc, &fr));
        assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());

        let fa = dir.path().join("fa");
        let fb = dir.path().join("fb");
        write(&fa, DatasetFormat::Folder, &m, &mc, &fr);
        pool.install(|| write(&fb, DatasetFormat::Folder, &m, &mc, &fr));
        let (da, db) = (dir_bytes(&fa), dir_bytes(&fb));
        assert!(da.contains_key(Path::new("labels/id/000003.json")));
        assert_eq!(da, db);
    }

    #[test]
    fn mcap_messages_are_in_time_order() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("order.mcap");
        write(
            &path,
            DatasetFormat::Mcap,
            &meta(ImageFormat::Png),
            &mocap(60),
            &frames(ImageFormat::Png, 5, false),
        );
        let bytes = std::fs::read(&path).unwrap();
        let mut last = 0;
        let mut n = 0;
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            assert!(m.log_time >= last, "{} after {last} on {}", m.log_time, m.channel.topic);
            last = m.log_time;
            n += 1;
        }
        // 60 mocap + 5 frames × (calibration, exact, image) + 3 recorded (frames 0, 2, 3).
        assert_eq!(n, 60 + 5 * 3 + 3);
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        assert_eq!(summary.metadata_indexes.len(), 1);
        assert!(summary.chunk_indexes.iter().all(|c| c.compression.is_empty()));
    }

    #[test]
    fn unfinished_writers_leave_no_final_name() {
        let dir = tempfile::tempdir().unwrap();
        let fr = frames(ImageFormat::Png, 3, true);
        for (format, name) in [(DatasetFormat::Mcap, "run.mcap"), (DatasetFormat::Folder, "run")] {
            let path = dir.path().join(name);
            let mut w = DatasetWriter::create(&path, format, &meta(ImageFormat::Png), &mocap(10)).unwrap();
            w.write_frames(&fr).unwrap();
            assert_eq!(partials(&path).len(), 1, "{:?}", partials(&path));
            assert!(!is_complete(&path));
            drop(w);
            assert!(!is_complete(&path));
            assert!(partials(&path).is_empty());
            write(&path, format, &meta(ImageFormat::Png), &mocap(10), &fr);
            assert!(is_complete(&path));
            assert!(partials(&path).is_empty());
            // An existing run is not overwritten.
            assert!(matches!(
                DatasetWriter::create(&path, format, &meta(ImageFormat::Png), &[]),
                Err(SynthError::Io { .. })
            ));
        }
        assert_eq!(partial_path(Path::new("/a/b/run.mcap")).unwrap(), Path::new("/a/b/.run.mcap.partial"));
    }

    #[test]
    fn writers_refuse_inconsistent_frames() {
        let dir = tempfile::tempdir().unwrap();
        let fr = frames(ImageFormat::Png, 3, true);
        for format in [DatasetFormat::Mcap, DatasetFormat::Folder] {
            let path = dir.path().join(format!("{format:?}"));
            let mut w = DatasetWriter::create(&path, format, &meta(ImageFormat::Png), &[]).unwrap();
            w.write_frame(&fr[1]).unwrap();
            let field = |r: Result<()>| match r {
                Err(SynthError::InvalidParameter { field, .. }) => field,
                other => panic!("{other:?}"),
            };
            assert_eq!(field(w.write_frame(&fr[0])), "frame[3].index");
            let mut f = fr[2].clone();
            f.t_s = fr[1].t_s;
            assert_eq!(field(w.write_frame(&f)), "frame[7].t_s");
            f.t_s = fr[1].t_s + 1e-10;
            assert_eq!(field(w.write_frame(&f)), "frame[7].t_s");
            let mut f = fr[2].clone();
            f.image = encode_rgb(&vec![0; (W * 2 * H * 3) as usize], W * 2, H, ImageFormat::Png).unwrap();
            assert_eq!(field(w.write_frame(&f)), "frame[7].image");
            let mut f = fr[2].clone();
            f.image = encode_rgb(&rgb(0), W, H, ImageFormat::Raw).unwrap();
            assert_eq!(field(w.write_frame(&f)), "frame[7].image.format");
            let mut f = fr[2].clone();
            f.class_mask = Some(vec![0; 3]);
            assert_eq!(field(w.write_frame(&f)), "frame[7].class_mask");
            let mut f = fr[2].clone();
            f.world_from_camera_exact[0] = f64::NAN;
            assert_eq!(field(w.write_frame(&f)), "frame[7].world_from_camera_exact");
        }
        let mut bad = meta(ImageFormat::Png);
        bad.fps = 0.0;
        let r = DatasetWriter::create(&dir.path().join("x"), DatasetFormat::Mcap, &bad, &[]);
        assert!(matches!(r, Err(SynthError::InvalidParameter { field, .. }) if field == "meta.fps"));
        let mut mc = mocap(3);
        mc[2].t_s = mc[1].t_s;
        let r =
            DatasetWriter::create(&dir.path().join("y"), DatasetFormat::Mcap, &meta(ImageFormat::Png), &mc);
        assert!(matches!(r, Err(SynthError::InvalidParameter { field, .. }) if field == "mocap[2].t_s"));
    }

    /// Runs `scripts/check_mcap.py` with the reference Python readers on one file per image
    /// format. Needs the venv of `scripts/requirements.txt` at `$KOALA_PYREF` (default
    /// `/tmp/pyref/bin/python`); skipped, with a notice, where it is absent — except under CI
    /// (`CI` set, as `.ci/run` runs), where a missing reference is a failure.
    #[test]
    fn python_reference_readers_decode_every_channel() {
        let python = std::env::var("KOALA_PYREF").unwrap_or_else(|_| "/tmp/pyref/bin/python".into());
        if !Path::new(&python).exists() {
            assert!(std::env::var_os("CI").is_none(), "CI must provide the reference Python at {python}");
            eprintln!("skipped: no reference Python at {python}");
            return;
        }
        let dir = tempfile::tempdir().unwrap();
        let mut paths = Vec::new();
        for format in [ImageFormat::Png, ImageFormat::Jpeg { quality: 90 }, ImageFormat::Raw] {
            let path = dir.path().join(format!("run-{}.mcap", format.extension()));
            write(&path, DatasetFormat::Mcap, &meta(format), &mocap(30), &frames(format, 4, true));
            paths.push(path);
        }
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/check_mcap.py");
        let out = std::process::Command::new(&python).arg(&script).args(&paths).output().unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
        assert!(stdout.contains("/labels/id_table"), "{stdout}");
        assert_eq!(stdout.matches(": ok, 57 messages").count(), 3, "{stdout}");
        // And a broken file fails the check.
        let bytes = std::fs::read(&paths[0]).unwrap();
        let cut = dir.path().join("cut.mcap");
        std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
        let out = std::process::Command::new(&python).arg(&script).arg(&cut).output().unwrap();
        assert!(!out.status.success());
    }

    /// Reads a dataset completely: open, mocap and every frame.
    pub(super) fn read_everything(path: &Path) -> Result<(RunMeta, Vec<MocapRecord>, Vec<FrameRecord>)> {
        let r = DatasetReader::open(path)?;
        let frames = r.frames().collect::<Result<Vec<_>>>()?;
        assert_poses_match(&r, &frames, path);
        Ok((r.meta().clone(), r.mocap()?, frames))
    }

    pub(super) fn dataset_reason(r: Result<impl std::fmt::Debug>) -> String {
        match r {
            Err(SynthError::Dataset { reason, .. }) => reason,
            other => panic!("expected a Dataset error, got {other:?}"),
        }
    }

    #[test]
    fn truncated_mcap_is_refused_at_every_cut() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("full.mcap");
        write(
            &path,
            DatasetFormat::Mcap,
            &meta(ImageFormat::Png),
            &mocap(40),
            &frames(ImageFormat::Png, 4, true),
        );
        let bytes = std::fs::read(&path).unwrap();
        let cut_path = dir.path().join("cut.mcap");
        let step = (bytes.len() / 300).max(1);
        let cuts = (0..bytes.len()).step_by(step).chain(bytes.len() - 20..bytes.len());
        for cut in cuts {
            std::fs::write(&cut_path, &bytes[..cut]).unwrap();
            let reason = dataset_reason(read_everything(&cut_path));
            // Said as what it is, before any record is parsed.
            let want = if cut < 8 { "not an MCAP file" } else { "truncated or unfinished MCAP file" };
            assert!(reason.contains(want), "cut at {cut}: {reason}");
        }
    }

    #[test]
    fn corrupt_mcap_bytes_are_detected_or_harmless() {
        use rand::Rng;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("good.mcap");
        write(
            &path,
            DatasetFormat::Mcap,
            &meta(ImageFormat::Png),
            &mocap(40),
            &frames(ImageFormat::Png, 4, true),
        );
        let good = read_everything(&path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let bad_path = dir.path().join("bad.mcap");
        let mut rng = crate::rng::stream_rng(11, "dataset-corruption-test", &[]);
        let mut detected = 0;
        let trials = 400;
        for _ in 0..trials {
            let mut b = bytes.clone();
            let at = rng.random_range(0..b.len());
            b[at] ^= rng.random_range(1..=255u8);
            std::fs::write(&bad_path, &b).unwrap();
            match read_everything(&bad_path) {
                Err(SynthError::Dataset { .. }) => detected += 1,
                Err(other) => panic!("byte {at}: not a Dataset error: {other:?}"),
                // Undetected corruption must not change what is read.
                Ok(read) => assert_eq!(read, good, "byte {at} corrupted silently"),
            }
        }
        assert!(detected > trials * 9 / 10, "only {detected} of {trials} corruptions detected");
    }
}

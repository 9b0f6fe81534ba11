//! Dataset I/O: one MCAP file (Foxglove protobuf schemas), one ROS 2 bag (MCAP, CDR; see
//! [`ros2`]) or one plain folder per run.
//!
//! - [`DatasetWriter`] writes a run: [`RunMeta`] first, the run's motion-capture samples
//!   ([`MocapRecord`]), then [`FrameRecord`]s in time order. Images arrive already encoded
//!   ([`encode_rgb`], or [`encode_rgb_par`] on the rayon pool); label masks are encoded in
//!   parallel by [`DatasetWriter::write_frames`]; one thread writes. The output is written to a
//!   hidden sibling of the writer's own (`.NAME.<pid>.<random>.partial`) and renamed on
//!   [`DatasetWriter::finish`], so a final name always means a complete run ([`is_complete`]).
//! - [`DatasetReader`] opens any of them (auto-detected), koala's or a real robot's, gives the
//!   [`RunMeta`] and mocap, and streams frames with their images still encoded ([`decode`]
//!   gives rgb8).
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
mod records;
pub mod ros2;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub(crate) use self::partial::{create_partial_dir, create_partial_file};
pub use self::partial::{
    create_partial_tempdir, output_file_permissions, partial_path, sync_parent_dir, write_synced,
};

use crate::error::{Result, SynthError};

pub use codec::{
    EncodedImage, ImageFormat, MAX_IDS_PER_FRAME, decode, decode_frame, encode_rgb, encode_rgb_par,
    encoded_dimensions,
};

pub(crate) use records::{FrameChecker, check_mocap, estimated_rate_hz, ns_to_t, t_to_ns};
pub use records::{
    FramePoses, FrameRecord, MAX_T_S, MCAP_METADATA_NAME, MocapRecord, RunKind, RunMeta, validate_calibration,
};

/// Which container a run is written to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DatasetFormat {
    /// One `.mcap` file.
    Mcap,
    /// One folder (see the layout above).
    Folder,
    /// One ROS 2 bag: an `.mcap` file with `ros2msg` schemas and CDR messages ([`ros2`]).
    Ros2,
}

/// Whether a finished dataset exists at `path` (writers only create the final name on
/// [`DatasetWriter::finish`]), so a resumed job can skip it.
pub fn is_complete(path: impl AsRef<Path>) -> bool {
    path.as_ref().exists()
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
    Ros2(Box<ros2::Ros2RunWriter>),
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
            DatasetFormat::Ros2 => {
                WriterInner::Ros2(Box::new(ros2::Ros2RunWriter::create(path, meta, mocap)?))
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
            WriterInner::Ros2(w) => w.write_frame(frame, labels),
            WriterInner::Folder(w) => w.write_frame(frame, labels),
        }
    }

    /// Writes the remaining mocap and the indexes, then renames the run to its final name,
    /// which it returns.
    pub fn finish(self) -> Result<PathBuf> {
        match self.inner {
            WriterInner::Mcap(w) => w.finish(),
            WriterInner::Ros2(w) => w.finish(),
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
        Ok(folder::FolderRunReader::open(checked_folder(path)?)?.meta().clone())
    } else if ros2::is_ros2_mcap(path)? {
        match mcap_io::read_mcap_meta_if_any(path)? {
            Some(meta) => Ok(meta),
            None => Ok(ros2::Ros2RunReader::open(path)?.meta().clone()),
        }
    } else {
        mcap_io::read_mcap_meta(path)
    }
}

/// `path`, unless it is a rosbag2 folder (`metadata.yaml` beside its storage files), which koala
/// reads by its `.mcap` file instead.
fn checked_folder(path: &Path) -> Result<&Path> {
    if path.join("metadata.yaml").is_file() && !path.join("frames.csv").exists() {
        let mcap = std::fs::read_dir(path)
            .ok()
            .and_then(|d| d.flatten().map(|e| e.path()).find(|p| p.extension().is_some_and(|x| x == "mcap")));
        let hint = match mcap {
            Some(p) => format!("give its MCAP file instead: {}", p.display()),
            None => {
                "koala reads rosbag2's MCAP storage; this folder has no .mcap file (record with `-s mcap`)"
                    .into()
            }
        };
        return Err(SynthError::dataset(path, format!("a rosbag2 folder (metadata.yaml): {hint}")));
    }
    Ok(path)
}

enum ReaderInner {
    Mcap(mcap_io::McapRunReader),
    Ros2(Box<ros2::Ros2RunReader>),
    Folder(folder::FolderRunReader),
}

/// Reads a run from an MCAP file or a folder (auto-detected).
pub struct DatasetReader {
    inner: ReaderInner,
}

impl DatasetReader {
    /// Opens a dataset: a folder is read as the folder layout, a file as MCAP: koala's, or a ROS
    /// 2 bag when its header's profile is `ros2` (koala's own by its metadata, a foreign one
    /// through its [`ros2::Ros2Import`] file).
    ///
    /// MCAP files are validated in one streaming pass at open (structure, CRCs, channels,
    /// metadata, times, the per-frame join and the poses), without decoding images; it keeps
    /// the mocap and every frame's poses, and [`Self::frames`] then streams a second pass.
    /// Memory stays at about one chunk (1 MiB) plus one frame, and the poses.
    pub fn open(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let md = std::fs::metadata(path).map_err(|e| SynthError::io(path, e))?;
        let inner = if md.is_dir() {
            ReaderInner::Folder(folder::FolderRunReader::open(checked_folder(path)?)?)
        } else if ros2::is_ros2_mcap(path)? {
            ReaderInner::Ros2(Box::new(ros2::Ros2RunReader::open(path)?))
        } else {
            ReaderInner::Mcap(mcap_io::McapRunReader::open(path)?)
        };
        Ok(Self { inner })
    }

    /// The container format.
    pub fn format(&self) -> DatasetFormat {
        match self.inner {
            ReaderInner::Mcap(_) => DatasetFormat::Mcap,
            ReaderInner::Ros2(_) => DatasetFormat::Ros2,
            ReaderInner::Folder(_) => DatasetFormat::Folder,
        }
    }

    /// The run's metadata.
    pub fn meta(&self) -> &RunMeta {
        match &self.inner {
            ReaderInner::Mcap(r) => r.meta(),
            ReaderInner::Ros2(r) => r.meta(),
            ReaderInner::Folder(r) => r.meta(),
        }
    }

    /// Number of frames in the run.
    pub fn frame_count(&self) -> usize {
        match &self.inner {
            ReaderInner::Mcap(r) => r.frame_count(),
            ReaderInner::Ros2(r) => r.frame_count(),
            ReaderInner::Folder(r) => r.frame_count(),
        }
    }

    /// The motion-capture samples, in time order (empty when the run has none).
    pub fn mocap(&self) -> Result<Vec<MocapRecord>> {
        match &self.inner {
            ReaderInner::Mcap(r) => Ok(r.mocap().to_vec()),
            ReaderInner::Ros2(r) => Ok(r.mocap().to_vec()),
            ReaderInner::Folder(r) => Ok(r.mocap().to_vec()),
        }
    }

    /// Every frame's poses, in frame order, without reading an image: kept at open (MCAP) or
    /// read from the pose tables (folder). They equal the poses [`Self::frames`] yields.
    pub fn poses(&self) -> &[FramePoses] {
        match &self.inner {
            ReaderInner::Mcap(r) => r.poses(),
            ReaderInner::Ros2(r) => r.poses(),
            ReaderInner::Folder(r) => r.poses(),
        }
    }

    /// Streams the frames in order. The iterator ends after its first error.
    pub fn frames(&self) -> Frames<'_> {
        let inner: Box<dyn Iterator<Item = Result<FrameRecord>> + Send + '_> = match &self.inner {
            ReaderInner::Mcap(r) => Box::new(r.frames()),
            ReaderInner::Ros2(r) => Box::new(r.frames()),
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
mod tests;

//! `Dataset`: a run written by `koala synth` (MCAP, ROS 2 bag or folder) or a robot's own
//! recording, read back: its metadata, poses, mocap and frames, decoded on a reader thread
//! a few frames ahead of the consumer.

use std::path::PathBuf;
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
use std::sync::{Arc, Mutex};

use koala_synth::dataset::{DatasetReader, FrameRecord, decode};
use pyo3::prelude::*;

use crate::frames::{FrameTuple, Pose, frame_tuple, pose};
use crate::koala_err;

/// Frames decoded ahead of the consumer.
const READ_AHEAD: usize = 4;

/// A dataset opened for reading: validated at open, frames streamed by [`Dataset::frames`].
#[pyclass(module = "koala._koala", frozen)]
pub struct Dataset {
    path: PathBuf,
    reader: Arc<DatasetReader>,
}

#[pymethods]
impl Dataset {
    /// Opens an MCAP file, a ROS 2 bag or a dataset folder (see docs/ros2.md for a robot's bag).
    #[new]
    fn new(py: Python<'_>, path: PathBuf) -> PyResult<Self> {
        let reader = py.detach(|| DatasetReader::open(&path)).map_err(koala_err)?;
        Ok(Self { path, reader: Arc::new(reader) })
    }

    /// The path it was opened from.
    #[getter]
    fn path(&self) -> PathBuf {
        self.path.clone()
    }

    /// The container: `mcap`, `ros2` or `folder`.
    #[getter]
    fn format(&self) -> String {
        format!("{:?}", self.reader.format()).to_lowercase()
    }

    /// The run's metadata (name, kind, seed, rates, calibration, the resolved scenario) as JSON.
    fn meta_json(&self) -> PyResult<String> {
        serde_json::to_string(self.reader.meta()).map_err(koala_err)
    }

    fn __len__(&self) -> usize {
        self.reader.frame_count()
    }

    /// Every frame's `(index, t_s, exact pose, recorded pose or None)`, without an image.
    fn poses(&self) -> Vec<(u64, f64, Pose, Option<Pose>)> {
        self.reader
            .poses()
            .iter()
            .map(|p| {
                (p.index, p.t_s, pose(p.world_from_camera_exact), p.world_from_camera_recorded.map(pose))
            })
            .collect()
    }

    /// The motion-capture samples `(t_s, x_m, y_m, yaw_rad)` (empty when the run has none).
    fn mocap(&self) -> PyResult<Vec<(f64, f64, f64, f64)>> {
        let records = self.reader.mocap().map_err(koala_err)?;
        Ok(records.iter().map(|m| (m.t_s, m.x_m, m.y_m, m.yaw_rad)).collect())
    }

    /// The frames in order, decoded.
    fn frames(&self) -> DatasetFrames {
        let (tx, rx) = sync_channel(READ_AHEAD);
        let reader = Arc::clone(&self.reader);
        let path = self.path.clone();
        std::thread::spawn(move || read_frames(&reader, &path, &tx));
        DatasetFrames { rx: Mutex::new(Some(rx)) }
    }
}

/// A decoded frame, or why reading stopped.
type Item = Result<Decoded, String>;

struct Decoded {
    record: FrameRecord,
    rgb: Vec<u8>,
    size: (u32, u32),
}

/// Reads and decodes every frame into `tx`, until the end, an error or the consumer's drop.
fn read_frames(reader: &DatasetReader, path: &std::path::Path, tx: &SyncSender<Item>) {
    let cal = &reader.meta().calibration;
    let size = (cal.width_px, cal.height_px);
    for item in reader.frames() {
        let decoded = item.and_then(|record| {
            let rgb = decode(&record.image)?;
            Ok(Decoded { record, rgb, size })
        });
        let failed = decoded.is_err();
        let message = decoded.map_err(|e| format!("{}: {e}", path.display()));
        if tx.send(message).is_err() || failed {
            return;
        }
    }
}

fn poisoned<T>(_: T) -> PyErr {
    crate::KoalaError::new_err("DatasetFrames: a reader panicked earlier")
}

/// The frames of a [`Dataset`], as frame tuples (see the package).
#[pyclass(module = "koala._koala")]
pub struct DatasetFrames {
    /// `None` once the frames have ended or failed.
    rx: Mutex<Option<Receiver<Item>>>,
}

#[pymethods]
impl DatasetFrames {
    fn __iter__(slf: PyRef<'_, Self>) -> PyRef<'_, Self> {
        slf
    }

    fn __next__<'py>(&self, py: Python<'py>) -> PyResult<Option<FrameTuple<'py>>> {
        let mut guard = self.rx.lock().map_err(poisoned)?;
        let Some(rx) = guard.as_mut() else { return Ok(None) };
        let item = py.detach(move || rx.recv());
        let d = match item {
            Ok(Ok(d)) => d,
            Ok(Err(e)) => {
                *guard = None;
                return Err(crate::KoalaError::new_err(e));
            }
            Err(_) => {
                *guard = None;
                return Ok(None);
            }
        };
        let r = &d.record;
        Ok(Some(frame_tuple(
            py,
            r.index,
            r.t_s,
            r.world_from_camera_exact,
            r.world_from_camera_recorded,
            d.size,
            &d.rgb,
            r.class_mask.as_deref(),
            r.id_mask.as_deref(),
        )))
    }
}

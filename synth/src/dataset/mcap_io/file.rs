//! What both MCAP writers (koala's Foxglove file and the ROS 2 bag) share: the file written
//! under its own partial name, renamed when finished and removed when dropped unfinished, and
//! the mocap samples interleaved with the frames by time.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Metadata};

use super::{mcap_err, meta_to_map};
use crate::dataset::{MocapRecord, RunMeta};
use crate::error::{Result, SynthError};

/// One MCAP file being written to `.NAME.<pid>.<random>.partial`, renamed to NAME by
/// [`PartialMcap::finish`].
pub(crate) struct PartialMcap {
    writer: Option<mcap::Writer<BufWriter<File>>>,
    partial: PathBuf,
    final_path: PathBuf,
}

impl PartialMcap {
    /// Starts the file with the MCAP `profile` and the `koala` metadata record of `meta`.
    pub fn create(path: &Path, profile: &str, meta: &RunMeta) -> Result<Self> {
        let (partial, file) = crate::dataset::create_partial_file(path)?;
        let err = |e: mcap::McapError| mcap_err(&partial, "write", e);
        let options = mcap::WriteOptions::new()
            .compression(None)
            .profile(profile)
            .library(format!("koala-synth/{}", env!("CARGO_PKG_VERSION")));
        let mut w = options.create(BufWriter::new(file)).map_err(err)?;
        w.write_metadata(&Metadata {
            name: crate::dataset::MCAP_METADATA_NAME.into(),
            metadata: meta_to_map(meta)?,
        })
        .map_err(err)?;
        Ok(Self { writer: Some(w), partial, final_path: path.to_path_buf() })
    }

    fn writer(&mut self) -> Result<&mut mcap::Writer<BufWriter<File>>> {
        self.writer.as_mut().ok_or_else(|| SynthError::dataset(&self.partial, "writer already finished"))
    }

    pub fn add_schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> Result<u16> {
        let partial = self.partial.clone();
        self.writer()?.add_schema(name, encoding, data).map_err(|e| mcap_err(&partial, "write", e))
    }

    pub fn add_channel(
        &mut self,
        schema_id: u16,
        topic: &str,
        encoding: &str,
        metadata: &BTreeMap<String, String>,
    ) -> Result<u16> {
        let partial = self.partial.clone();
        self.writer()?
            .add_channel(schema_id, topic, encoding, metadata)
            .map_err(|e| mcap_err(&partial, "write", e))
    }

    /// One message, with log and publish time `ns`.
    pub fn put(&mut self, channel_id: u16, sequence: u32, ns: u64, data: &[u8]) -> Result<()> {
        let header = MessageHeader { channel_id, sequence, log_time: ns, publish_time: ns };
        let partial = self.partial.clone();
        self.writer()?.write_to_known_channel(&header, data).map_err(|e| mcap_err(&partial, "write", e))
    }

    /// Writes the summary, syncs the file and renames it to its final name, which it returns.
    pub fn finish(mut self) -> Result<PathBuf> {
        let mut w = self
            .writer
            .take()
            .ok_or_else(|| SynthError::dataset(&self.partial, "writer already finished"))?;
        w.finish().map_err(|e| mcap_err(&self.partial, "finish", e))?;
        let file = w.into_inner().into_inner().map_err(|e| SynthError::io(&self.partial, e.into_error()))?;
        file.sync_all().map_err(|e| SynthError::io(&self.partial, e))?;
        drop(file);
        std::fs::rename(&self.partial, &self.final_path).map_err(|e| SynthError::io(&self.final_path, e))?;
        crate::dataset::sync_parent_dir(&self.final_path);
        Ok(self.final_path.clone())
    }
}

impl Drop for PartialMcap {
    fn drop(&mut self) {
        if let Some(w) = self.writer.take() {
            // Unfinished: close the partial file and remove it (best effort).
            drop(w);
            let _ = std::fs::remove_file(&self.partial);
        }
    }
}

/// A run's mocap samples, handed out in time order as the frames pass them.
pub(crate) struct MocapQueue {
    samples: Vec<MocapRecord>,
    next: usize,
}

impl MocapQueue {
    pub fn new(samples: &[MocapRecord]) -> Self {
        Self { samples: samples.to_vec(), next: 0 }
    }

    /// Hands `write` (sequence number, nanoseconds, sample) every sample up to and including
    /// `until_ns` (all if `None`) not handed out yet.
    pub fn flush(
        &mut self,
        until_ns: Option<u64>,
        mut write: impl FnMut(u32, u64, &MocapRecord) -> Result<()>,
    ) -> Result<()> {
        while let Some(m) = self.samples.get(self.next).copied() {
            let ns = crate::dataset::t_to_ns(m.t_s)?;
            if until_ns.is_some_and(|u| ns > u) {
                break;
            }
            let seq = u32::try_from(self.next)
                .map_err(|_| SynthError::invalid("mocap", "more than u32::MAX samples"))?;
            write(seq, ns, &m)?;
            self.next += 1;
        }
        Ok(())
    }
}

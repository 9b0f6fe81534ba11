//! Writes one run's MCAP file: a partial file, renamed when the run is finished.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Metadata};
use prost::Message as _;

use super::{
    CAMERA_FRAME_ID, FRAME_TOPICS, ID_TABLE_JSON_SCHEMA, SLOT_CALIBRATION, SLOT_CLASS_MASK, SLOT_ID_MASK,
    SLOT_ID_TABLE, SLOT_IMAGE, SLOT_POSE_EXACT, SLOT_POSE_RECORDED, TOPIC_IMAGE, TOPIC_MOCAP, WORLD_FRAME_ID,
    calibration_message, expected_schema, mcap_err, meta_to_map,
};
use crate::dataset::proto::{self, CompressedImage, PoseInFrame, RawImage, Timestamp};
use crate::dataset::{EncodedLabels, FrameRecord, ImageFormat, MocapRecord, RunMeta};
use crate::error::{Result, SynthError};

/// The channel of each frame topic and of the mocap samples.
struct ChannelIds {
    frame: [u16; FRAME_TOPICS.len()],
    mocap: u16,
}

/// Writes one run to its own `.NAME.<pid>.<random>.partial`, renamed to NAME on
/// [`McapRunWriter::finish`].
pub(crate) struct McapRunWriter {
    writer: Option<mcap::Writer<BufWriter<File>>>,
    partial: PathBuf,
    final_path: PathBuf,
    channels: ChannelIds,
    meta: RunMeta,
    mocap: Vec<MocapRecord>,
    next_mocap: usize,
}

impl McapRunWriter {
    pub fn create(path: &Path, meta: &RunMeta, mocap: &[MocapRecord]) -> Result<Self> {
        let (partial, file) = crate::dataset::create_partial_file(path)?;
        let mut this = Self {
            writer: None,
            partial: partial.clone(),
            final_path: path.to_path_buf(),
            channels: ChannelIds { frame: [0; FRAME_TOPICS.len()], mocap: 0 },
            meta: meta.clone(),
            mocap: mocap.to_vec(),
            next_mocap: 0,
        };
        let err = |e: mcap::McapError| mcap_err(&partial, "write", e);
        let options = mcap::WriteOptions::new()
            .compression(None)
            .profile("")
            .library(format!("koala-synth/{}", env!("CARGO_PKG_VERSION")));
        let mut w = options.create(BufWriter::new(file)).map_err(err)?;
        w.write_metadata(&Metadata {
            name: crate::dataset::MCAP_METADATA_NAME.into(),
            metadata: meta_to_map(meta)?,
        })
        .map_err(err)?;
        let mut schema_ids: BTreeMap<&str, u16> = BTreeMap::new();
        let topics = FRAME_TOPICS.iter().copied().chain([TOPIC_MOCAP]);
        for topic in topics {
            let Some((schema, schema_enc, msg_enc)) = expected_schema(topic, meta.image_format) else {
                continue;
            };
            let schema_id = match schema_ids.get(schema) {
                Some(&id) => id,
                None => {
                    let data: &[u8] = match schema {
                        "foxglove.RawImage" => proto::RAW_IMAGE_FDS,
                        "foxglove.CompressedImage" => proto::COMPRESSED_IMAGE_FDS,
                        "foxglove.CameraCalibration" => proto::CAMERA_CALIBRATION_FDS,
                        "foxglove.PoseInFrame" => proto::POSE_IN_FRAME_FDS,
                        _ => ID_TABLE_JSON_SCHEMA.as_bytes(),
                    };
                    let id = w.add_schema(schema, schema_enc, data).map_err(err)?;
                    schema_ids.insert(schema, id);
                    id
                }
            };
            let mut channel_meta = BTreeMap::new();
            if topic == TOPIC_IMAGE
                && let ImageFormat::Jpeg { quality } = meta.image_format
            {
                channel_meta.insert("koala.jpeg_quality".to_string(), quality.to_string());
            }
            let id = w.add_channel(schema_id, topic, msg_enc, &channel_meta).map_err(err)?;
            match FRAME_TOPICS.iter().position(|t| *t == topic) {
                Some(slot) => this.channels.frame[slot] = id,
                None => this.channels.mocap = id,
            }
        }
        this.writer = Some(w);
        Ok(this)
    }

    fn put(&mut self, channel_id: u16, sequence: u32, ns: u64, data: &[u8]) -> Result<()> {
        let w = self
            .writer
            .as_mut()
            .ok_or_else(|| SynthError::dataset(&self.partial, "writer already finished"))?;
        let header = MessageHeader { channel_id, sequence, log_time: ns, publish_time: ns };
        w.write_to_known_channel(&header, data).map_err(|e| mcap_err(&self.partial, "write", e))
    }

    /// Writes the mocap samples up to and including `until_ns` (all if `None`).
    fn flush_mocap(&mut self, until_ns: Option<u64>) -> Result<()> {
        while let Some(m) = self.mocap.get(self.next_mocap).copied() {
            let ns = crate::dataset::t_to_ns(m.t_s)?;
            if until_ns.is_some_and(|u| ns > u) {
                break;
            }
            let seq = u32::try_from(self.next_mocap)
                .map_err(|_| SynthError::invalid("mocap", "more than u32::MAX samples"))?;
            let msg = PoseInFrame::planar(ns, WORLD_FRAME_ID, [m.x_m, m.y_m, m.yaw_rad]);
            self.put(self.channels.mocap, seq, ns, &msg.encode_to_vec())?;
            self.next_mocap += 1;
        }
        Ok(())
    }

    pub fn write_frame(&mut self, frame: &FrameRecord, labels: EncodedLabels) -> Result<()> {
        let ns = crate::dataset::t_to_ns(frame.t_s)?;
        let seq = u32::try_from(frame.index).map_err(|_| {
            SynthError::invalid(format!("frame[{}].index", frame.index), "MCAP frame indices must fit in u32")
        })?;
        self.flush_mocap(Some(ns))?;
        let ts = Some(Timestamp::from_ns(ns));
        let ch = self.channels.frame;
        let calib = calibration_message(&self.meta.calibration, ns).encode_to_vec();
        self.put(ch[SLOT_CALIBRATION], seq, ns, &calib)?;
        let exact = PoseInFrame::planar(ns, WORLD_FRAME_ID, frame.world_from_camera_exact).encode_to_vec();
        self.put(ch[SLOT_POSE_EXACT], seq, ns, &exact)?;
        if let Some(p) = frame.world_from_camera_recorded {
            self.put(
                ch[SLOT_POSE_RECORDED],
                seq,
                ns,
                &PoseInFrame::planar(ns, WORLD_FRAME_ID, p).encode_to_vec(),
            )?;
        }
        if let Some(png) = labels.class_png {
            self.put(ch[SLOT_CLASS_MASK], seq, ns, &mask_message(ts, png).encode_to_vec())?;
        }
        if let Some((png, table)) = labels.id {
            self.put(ch[SLOT_ID_MASK], seq, ns, &mask_message(ts, png).encode_to_vec())?;
            let json =
                serde_json::to_vec(&table).map_err(|e| SynthError::invalid("id_table", e.to_string()))?;
            self.put(ch[SLOT_ID_TABLE], seq, ns, &json)?;
        }
        let image = match frame.image.format {
            ImageFormat::Raw => RawImage {
                timestamp: ts,
                frame_id: CAMERA_FRAME_ID.into(),
                width: frame.image.width,
                height: frame.image.height,
                encoding: "rgb8".into(),
                step: frame.image.width * 3,
                data: frame.image.data.clone(),
            }
            .encode_to_vec(),
            ImageFormat::Png | ImageFormat::Jpeg { .. } => CompressedImage {
                timestamp: ts,
                frame_id: CAMERA_FRAME_ID.into(),
                data: frame.image.data.clone(),
                format: if frame.image.format == ImageFormat::Png { "png" } else { "jpeg" }.into(),
            }
            .encode_to_vec(),
        };
        self.put(ch[SLOT_IMAGE], seq, ns, &image)
    }

    pub fn finish(mut self) -> Result<PathBuf> {
        self.flush_mocap(None)?;
        let mut w = self
            .writer
            .take()
            .ok_or_else(|| SynthError::dataset(&self.partial, "writer already finished"))?;
        w.finish().map_err(|e| mcap_err(&self.partial, "finish", e))?;
        let file = w.into_inner().into_inner().map_err(|e| SynthError::io(&self.partial, e.into_error()))?;
        file.sync_all().map_err(|e| SynthError::io(&self.partial, e))?;
        drop(file);
        std::fs::rename(&self.partial, &self.final_path).map_err(|e| SynthError::io(&self.final_path, e))?;
        super::super::partial::sync_parent_dir(&self.final_path);
        Ok(self.final_path.clone())
    }
}

impl Drop for McapRunWriter {
    fn drop(&mut self) {
        if let Some(w) = self.writer.take() {
            // Unfinished: close the partial file and remove it (best effort).
            drop(w);
            let _ = std::fs::remove_file(&self.partial);
        }
    }
}

/// A label mask's message: its PNG in the camera frame.
fn mask_message(timestamp: Option<Timestamp>, png: Vec<u8>) -> CompressedImage {
    CompressedImage { timestamp, frame_id: CAMERA_FRAME_ID.into(), data: png, format: "png".into() }
}

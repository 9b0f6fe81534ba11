//! Writes one run's MCAP file: a partial file, renamed when the run is finished.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use prost::Message as _;

use super::file::{MocapQueue, PartialMcap};
use super::{
    CAMERA_FRAME_ID, FRAME_TOPICS, ID_TABLE_JSON_SCHEMA, SLOT_CALIBRATION, SLOT_CLASS_MASK, SLOT_ID_MASK,
    SLOT_ID_TABLE, SLOT_IMAGE, SLOT_POSE_EXACT, SLOT_POSE_RECORDED, TOPIC_IMAGE, TOPIC_MOCAP, WORLD_FRAME_ID,
    calibration_message, expected_schema,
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
    file: PartialMcap,
    channels: ChannelIds,
    meta: RunMeta,
    mocap: MocapQueue,
}

impl McapRunWriter {
    pub fn create(path: &Path, meta: &RunMeta, mocap: &[MocapRecord]) -> Result<Self> {
        let mut file = PartialMcap::create(path, "", meta)?;
        let mut channels = ChannelIds { frame: [0; FRAME_TOPICS.len()], mocap: 0 };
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
                    let id = file.add_schema(schema, schema_enc, data)?;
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
            let id = file.add_channel(schema_id, topic, msg_enc, &channel_meta)?;
            match FRAME_TOPICS.iter().position(|t| *t == topic) {
                Some(slot) => channels.frame[slot] = id,
                None => channels.mocap = id,
            }
        }
        Ok(Self { file, channels, meta: meta.clone(), mocap: MocapQueue::new(mocap) })
    }

    fn put(&mut self, channel_id: u16, sequence: u32, ns: u64, data: &[u8]) -> Result<()> {
        self.file.put(channel_id, sequence, ns, data)
    }

    /// Writes the mocap samples up to and including `until_ns` (all if `None`).
    fn flush_mocap(&mut self, until_ns: Option<u64>) -> Result<()> {
        let (file, channel) = (&mut self.file, self.channels.mocap);
        self.mocap.flush(until_ns, |seq, ns, m| {
            let msg = PoseInFrame::planar(ns, WORLD_FRAME_ID, [m.x_m, m.y_m, m.yaw_rad]);
            file.put(channel, seq, ns, &msg.encode_to_vec())
        })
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
        self.file.finish()
    }
}

/// A label mask's message: its PNG in the camera frame.
fn mask_message(timestamp: Option<Timestamp>, png: Vec<u8>) -> CompressedImage {
    CompressedImage { timestamp, frame_id: CAMERA_FRAME_ID.into(), data: png, format: "png".into() }
}

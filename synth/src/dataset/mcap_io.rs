//! MCAP writer and streaming reader (uncompressed chunks, Foxglove protobuf schemas).

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::{BufReader, BufWriter, Read};
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Metadata, Record};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use prost::Message as _;

use super::codec::{self, IdTable};
use super::proto::{self, CameraCalibration, CompressedImage, PoseInFrame, RawImage, Timestamp};
use super::{
    EncodedImage, EncodedLabels, FramePoses, FrameRecord, ImageFormat, MocapRecord, RunKind, RunMeta,
};
use crate::camera::Calibration;
use crate::error::{Result, SynthError};

/// Topic of the frame images.
pub const TOPIC_IMAGE: &str = "/camera/image";
/// Topic of the per-frame camera calibration.
pub const TOPIC_CALIBRATION: &str = "/camera/calibration";
/// Topic of the exact per-frame camera pose.
pub const TOPIC_POSE_EXACT: &str = "/camera/pose_exact";
/// Topic of the recorded (mocap-interpolated) per-frame camera pose.
pub const TOPIC_POSE_RECORDED: &str = "/camera/pose_recorded";
/// Topic of the motion-capture samples.
pub const TOPIC_MOCAP: &str = "/mocap/pose";
/// Topic of the class masks.
pub const TOPIC_CLASS_MASK: &str = "/labels/class_mask";
/// Topic of the id masks (16-bit local indices).
pub const TOPIC_ID_MASK: &str = "/labels/id_mask";
/// Topic of the per-frame id tables (JSON).
pub const TOPIC_ID_TABLE: &str = "/labels/id_table";

/// Frame id of images and calibration.
const CAMERA_FRAME_ID: &str = "camera";
/// Frame id of poses.
const WORLD_FRAME_ID: &str = "world";
/// Schema name of the id-table JSON channel.
const ID_TABLE_SCHEMA: &str = "koala.IdTable";
/// JSON Schema of the id-table messages.
const ID_TABLE_JSON_SCHEMA: &str = r#"{"type":"object","properties":{"index":{"type":"integer"},"ids":{"type":"array","items":{"type":"string"}}},"required":["index","ids"]}"#;

/// Per-frame topics, in the order a frame's messages are written. Index = slot in a join.
const FRAME_TOPICS: [&str; 7] = [
    TOPIC_CALIBRATION,
    TOPIC_POSE_EXACT,
    TOPIC_POSE_RECORDED,
    TOPIC_CLASS_MASK,
    TOPIC_ID_MASK,
    TOPIC_ID_TABLE,
    TOPIC_IMAGE,
];
const SLOT_CALIBRATION: usize = 0;
const SLOT_POSE_EXACT: usize = 1;
const SLOT_POSE_RECORDED: usize = 2;
const SLOT_CLASS_MASK: usize = 3;
const SLOT_ID_MASK: usize = 4;
const SLOT_ID_TABLE: usize = 5;
const SLOT_IMAGE: usize = 6;

/// (schema name, schema encoding, message encoding) every koala topic must have.
fn expected_schema(
    topic: &str,
    image_format: ImageFormat,
) -> Option<(&'static str, &'static str, &'static str)> {
    Some(match topic {
        TOPIC_IMAGE if image_format == ImageFormat::Raw => ("foxglove.RawImage", "protobuf", "protobuf"),
        TOPIC_IMAGE | TOPIC_CLASS_MASK | TOPIC_ID_MASK => {
            ("foxglove.CompressedImage", "protobuf", "protobuf")
        }
        TOPIC_CALIBRATION => ("foxglove.CameraCalibration", "protobuf", "protobuf"),
        TOPIC_POSE_EXACT | TOPIC_POSE_RECORDED | TOPIC_MOCAP => {
            ("foxglove.PoseInFrame", "protobuf", "protobuf")
        }
        TOPIC_ID_TABLE => (ID_TABLE_SCHEMA, "jsonschema", "json"),
        _ => return None,
    })
}

/// An MCAP error, with the I/O error inside it when there is one (the crate's own message for
/// an I/O error names no cause: a full disk must say ENOSPC).
fn mcap_err(path: &Path, what: &str, e: mcap::McapError) -> SynthError {
    match e {
        mcap::McapError::Io(io) => SynthError::io(path, io),
        e => SynthError::dataset(path, format!("MCAP {what}: {e}")),
    }
}

// ---------------------------------------------------------------------------------------------
// Metadata

fn to_json<T: serde::Serialize>(value: &T) -> Result<String> {
    serde_json::to_string(value).map_err(|e| SynthError::invalid("meta", e.to_string()))
}

fn meta_to_map(meta: &RunMeta) -> Result<BTreeMap<String, String>> {
    let mut m = BTreeMap::new();
    m.insert("run_name".into(), meta.run_name.clone());
    m.insert("run_kind".into(), meta.run_kind.as_str().into());
    m.insert("scenario_toml".into(), meta.scenario_toml.clone());
    m.insert("koala_version".into(), meta.koala_version.clone());
    m.insert("seed".into(), meta.seed.to_string());
    m.insert("fps".into(), meta.fps.to_string());
    m.insert("mocap_rate_hz".into(), meta.mocap_rate_hz.to_string());
    m.insert("image_format".into(), to_json(&meta.image_format)?);
    m.insert("calibration".into(), to_json(&meta.calibration)?);
    Ok(m)
}

fn meta_from_map(path: &Path, m: &BTreeMap<String, String>) -> Result<RunMeta> {
    let get = |key: &str| {
        m.get(key).ok_or_else(|| {
            SynthError::dataset(
                path,
                format!("metadata `{}`: key `{key}` missing", super::MCAP_METADATA_NAME),
            )
        })
    };
    let bad = |key: &str, e: &dyn std::fmt::Display| {
        SynthError::dataset(path, format!("metadata `{}`: key `{key}`: {e}", super::MCAP_METADATA_NAME))
    };
    let run_kind_s = get("run_kind")?;
    let meta = RunMeta {
        run_name: get("run_name")?.clone(),
        run_kind: RunKind::parse(run_kind_s)
            .ok_or_else(|| bad("run_kind", &format!("unknown kind `{run_kind_s}`")))?,
        scenario_toml: get("scenario_toml")?.clone(),
        koala_version: get("koala_version")?.clone(),
        seed: get("seed")?.parse().map_err(|e| bad("seed", &e))?,
        fps: get("fps")?.parse().map_err(|e| bad("fps", &e))?,
        mocap_rate_hz: get("mocap_rate_hz")?.parse().map_err(|e| bad("mocap_rate_hz", &e))?,
        image_format: serde_json::from_str(get("image_format")?).map_err(|e| bad("image_format", &e))?,
        calibration: serde_json::from_str::<Calibration>(get("calibration")?)
            .map_err(|e| bad("calibration", &e))?,
    };
    meta.validate().map_err(|e| bad("value", &e))?;
    Ok(meta)
}

fn calibration_message(c: &Calibration, ns: u64) -> CameraCalibration {
    CameraCalibration {
        timestamp: Some(Timestamp::from_ns(ns)),
        frame_id: CAMERA_FRAME_ID.into(),
        width: c.width_px,
        height: c.height_px,
        distortion_model: "plumb_bob".into(),
        d: c.distortion.to_vec(),
        k: vec![c.fx_px, 0.0, c.cx_px, 0.0, c.fy_px, c.cy_px, 0.0, 0.0, 1.0],
        r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: vec![c.fx_px, 0.0, c.cx_px, 0.0, 0.0, c.fy_px, c.cy_px, 0.0, 0.0, 0.0, 1.0, 0.0],
    }
}

// ---------------------------------------------------------------------------------------------
// Writer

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
        let (partial, file) = super::create_partial_file(path)?;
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
        w.write_metadata(&Metadata { name: super::MCAP_METADATA_NAME.into(), metadata: meta_to_map(meta)? })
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
            let ns = super::t_to_ns(m.t_s)?;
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
        let ns = super::t_to_ns(frame.t_s)?;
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
            let msg = CompressedImage {
                timestamp: ts,
                frame_id: CAMERA_FRAME_ID.into(),
                data: png,
                format: "png".into(),
            };
            self.put(ch[SLOT_CLASS_MASK], seq, ns, &msg.encode_to_vec())?;
        }
        if let Some((png, table)) = labels.id {
            let msg = CompressedImage {
                timestamp: ts,
                frame_id: CAMERA_FRAME_ID.into(),
                data: png,
                format: "png".into(),
            };
            self.put(ch[SLOT_ID_MASK], seq, ns, &msg.encode_to_vec())?;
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

// ---------------------------------------------------------------------------------------------
// Reader

/// A streaming MCAP record source: the file is read through a small buffer, never whole.
struct RecordStream {
    path: PathBuf,
    file: BufReader<File>,
    reader: LinearReader,
}

impl RecordStream {
    fn open(path: &Path) -> Result<Self> {
        let mut file = File::open(path).map_err(|e| SynthError::io(path, e))?;
        let len = file.metadata().map_err(|e| SynthError::io(path, e))?.len();
        check_magic(path, &mut file, len)?;
        let options = LinearReaderOptions::default()
            .with_prevalidate_chunk_crcs(true)
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true)
            .with_check_finishes_after_end_magic(true)
            .with_record_length_limit(usize::try_from(len).unwrap_or(usize::MAX));
        Ok(Self {
            path: path.to_path_buf(),
            file: BufReader::with_capacity(1 << 16, file),
            reader: LinearReader::new_with_options(options),
        })
    }

    fn next_record(&mut self) -> Option<Result<Record<'static>>> {
        loop {
            match self.reader.next_event()? {
                Ok(LinearReadEvent::ReadRequest(need)) => {
                    let buf = self.reader.insert(need);
                    match self.file.read(buf) {
                        Ok(n) => self.reader.notify_read(n),
                        Err(e) => return Some(Err(SynthError::io(&self.path, e))),
                    }
                }
                Ok(LinearReadEvent::Record { data, opcode }) => {
                    return Some(
                        mcap::parse_record(opcode, data)
                            .map(Record::into_owned)
                            .map_err(|e| mcap_err(&self.path, &format!("record (opcode {opcode:#04x})"), e)),
                    );
                }
                Err(e) => return Some(Err(mcap_err(&self.path, "file", e))),
            }
        }
    }
}

/// Refuses a file that does not start and end with the MCAP magic before any record is read:
/// a truncated or unfinished file otherwise surfaces as a record "length exceeds limit" deep
/// inside, which names neither the cause nor the way out.
fn check_magic(path: &Path, file: &mut File, len: u64) -> Result<()> {
    use std::io::{Seek, SeekFrom};
    let magic = mcap::MAGIC;
    let n = magic.len() as u64;
    // The magic-sized bytes at `at`.
    let mut bytes_at = |at: u64| -> Result<Vec<u8>> {
        let mut buf = vec![0u8; magic.len()];
        file.seek(SeekFrom::Start(at))
            .and_then(|_| file.read_exact(&mut buf))
            .map_err(|e| SynthError::io(path, e))?;
        Ok(buf)
    };
    if len < n || bytes_at(0)? != magic {
        return Err(SynthError::dataset(path, "not an MCAP file: it does not start with the MCAP magic"));
    }
    if len < 2 * n || bytes_at(len - n)? != magic {
        return Err(SynthError::dataset(
            path,
            format!(
                "truncated or unfinished MCAP file ({len} bytes): it does not end with the MCAP magic, \
                 so its footer and summary are missing; copy the file again, or write it again with \
                 `koala synth`"
            ),
        ));
    }
    file.seek(SeekFrom::Start(0)).map_err(|e| SynthError::io(path, e))?;
    Ok(())
}

#[cfg(test)]
#[test]
fn an_io_error_inside_an_mcap_error_is_named() {
    let full = mcap::McapError::Io(std::io::Error::from_raw_os_error(28));
    let msg = mcap_err(Path::new("out/map-0.mcap"), "write", full).to_string();
    assert!(msg.contains("out/map-0.mcap") && msg.contains("No space left on device"), "{msg}");
    let other = mcap_err(Path::new("x.mcap"), "file", mcap::McapError::UnexpectedEof).to_string();
    assert!(other.contains("MCAP file") && other.contains("x.mcap"), "{other}");
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Topic {
    Frame(usize),
    Mocap,
    Other,
}

/// One frame's messages, joined by sequence number.
struct Pending {
    seq: u32,
    ns: u64,
    parts: [Option<Vec<u8>>; FRAME_TOPICS.len()],
}

/// Walks the records of a koala MCAP file, checking channels and the per-frame join.
struct Scanner {
    stream: RecordStream,
    /// Keep message payloads (the frames pass) or only their headers (the open pass).
    keep_payloads: bool,
    schemas: HashMap<u16, (String, String)>,
    channels: HashMap<u16, Topic>,
    meta: Option<RunMeta>,
    pending: Option<Pending>,
    last_mocap: Option<(u32, u64)>,
    done: bool,
}

enum Item {
    Frame(Pending),
    Mocap(u32, u64, Vec<u8>),
}

impl Scanner {
    fn new(path: &Path, keep_payloads: bool, meta: Option<RunMeta>) -> Result<Self> {
        Ok(Self {
            stream: RecordStream::open(path)?,
            keep_payloads,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            meta,
            pending: None,
            last_mocap: None,
            done: false,
        })
    }

    fn err(&self, reason: String) -> SynthError {
        SynthError::dataset(&self.stream.path, reason)
    }

    fn on_channel(&mut self, ch: mcap::records::Channel) -> Result<()> {
        let Some(expected) = self.meta.as_ref().map(|m| expected_schema(&ch.topic, m.image_format)) else {
            return Err(self.err(format!(
                "channel {} appears before the `{}` metadata record",
                ch.topic,
                super::MCAP_METADATA_NAME
            )));
        };
        let topic = match FRAME_TOPICS.iter().position(|t| *t == ch.topic) {
            Some(slot) => Topic::Frame(slot),
            None if ch.topic == TOPIC_MOCAP => Topic::Mocap,
            None => Topic::Other,
        };
        if let Some((schema, schema_enc, msg_enc)) = expected {
            let (name, enc) = self.schemas.get(&ch.schema_id).ok_or_else(|| {
                self.err(format!("channel {}: unknown schema id {}", ch.topic, ch.schema_id))
            })?;
            if name != schema || enc != schema_enc || ch.message_encoding != msg_enc {
                return Err(self.err(format!(
                    "channel {}: schema `{name}` ({enc}), messages {}; expected schema `{schema}` ({schema_enc}), messages {msg_enc}",
                    ch.topic, ch.message_encoding
                )));
            }
        }
        if let Some(old) = self.channels.insert(ch.id, topic)
            && old != topic
        {
            return Err(self.err(format!("channel id {} redefined as {}", ch.id, ch.topic)));
        }
        Ok(())
    }

    /// The next frame or mocap sample; `None` at the clean end of the file.
    fn next_item(&mut self) -> Option<Result<Item>> {
        if self.done {
            return None;
        }
        let r = self.next_item_inner();
        if !matches!(r, Some(Ok(_))) {
            self.done = true;
        }
        r
    }

    fn next_item_inner(&mut self) -> Option<Result<Item>> {
        loop {
            let record = match self.stream.next_record() {
                None => return self.pending.take().map(|p| self.check_complete(p).map(Item::Frame)),
                Some(Err(e)) => return Some(Err(e)),
                Some(Ok(r)) => r,
            };
            match record {
                Record::Schema { header, .. } => {
                    self.schemas.insert(header.id, (header.name, header.encoding));
                }
                Record::Channel(ch) => {
                    if let Err(e) = self.on_channel(ch) {
                        return Some(Err(e));
                    }
                }
                Record::Metadata(md) if md.name == super::MCAP_METADATA_NAME => {
                    match meta_from_map(&self.stream.path, &md.metadata) {
                        Ok(meta) => match &self.meta {
                            Some(old) if *old != meta => {
                                return Some(Err(self.err("two different `koala` metadata records".into())));
                            }
                            _ => self.meta = Some(meta),
                        },
                        Err(e) => return Some(Err(e)),
                    }
                }
                Record::Message { header, data } => match self.on_message(header, data.into_owned()) {
                    Ok(Some(item)) => return Some(Ok(item)),
                    Ok(None) => {}
                    Err(e) => return Some(Err(e)),
                },
                _ => {}
            }
        }
    }

    fn on_message(&mut self, h: MessageHeader, data: Vec<u8>) -> Result<Option<Item>> {
        let topic = *self.channels.get(&h.channel_id).ok_or_else(|| {
            self.err(format!("message seq {} on unknown channel id {}", h.sequence, h.channel_id))
        })?;
        let slot = match topic {
            Topic::Other => return Ok(None),
            Topic::Mocap => {
                if let Some((seq, ns)) = self.last_mocap
                    && (h.sequence <= seq || h.log_time <= ns)
                {
                    return Err(self.err(format!(
                        "{TOPIC_MOCAP} seq {} at {} ns does not follow seq {seq} at {ns} ns (non-monotonic)",
                        h.sequence, h.log_time
                    )));
                }
                self.last_mocap = Some((h.sequence, h.log_time));
                return Ok(Some(Item::Mocap(h.sequence, h.log_time, data)));
            }
            Topic::Frame(slot) => slot,
        };
        // The open pass keeps the (small) pose payloads: the reader holds every frame's poses.
        let keep = self.keep_payloads || slot == SLOT_POSE_EXACT || slot == SLOT_POSE_RECORDED;
        let data = if keep { data } else { Vec::new() };
        let mut finished = None;
        let path = &self.stream.path;
        match &mut self.pending {
            Some(p) if p.seq == h.sequence => {
                if p.ns != h.log_time {
                    return Err(SynthError::dataset(
                        path,
                        format!(
                            "{} seq {}: log time {} ns differs from the frame's {} ns",
                            FRAME_TOPICS[slot], h.sequence, h.log_time, p.ns
                        ),
                    ));
                }
                if p.parts[slot].is_some() {
                    return Err(SynthError::dataset(
                        path,
                        format!("{} seq {}: duplicate message", FRAME_TOPICS[slot], h.sequence),
                    ));
                }
                p.parts[slot] = Some(data);
                return Ok(None);
            }
            Some(p) => {
                if h.sequence <= p.seq || h.log_time <= p.ns {
                    return Err(SynthError::dataset(
                        path,
                        format!(
                            "{} seq {} at {} ns does not follow frame seq {} at {} ns (non-monotonic)",
                            FRAME_TOPICS[slot], h.sequence, h.log_time, p.seq, p.ns
                        ),
                    ));
                }
                finished = self.pending.take();
            }
            None => {}
        }
        let mut parts: [Option<Vec<u8>>; FRAME_TOPICS.len()] = Default::default();
        parts[slot] = Some(data);
        self.pending = Some(Pending { seq: h.sequence, ns: h.log_time, parts });
        finished.map(|p| self.check_complete(p).map(Item::Frame)).transpose()
    }

    fn check_complete(&self, p: Pending) -> Result<Pending> {
        for slot in [SLOT_IMAGE, SLOT_CALIBRATION, SLOT_POSE_EXACT] {
            if p.parts[slot].is_none() {
                return Err(self.err(format!("frame seq {}: no {} message", p.seq, FRAME_TOPICS[slot])));
            }
        }
        if p.parts[SLOT_ID_MASK].is_some() != p.parts[SLOT_ID_TABLE].is_some() {
            return Err(self.err(format!(
                "frame seq {}: {TOPIC_ID_MASK} and {TOPIC_ID_TABLE} must come together",
                p.seq
            )));
        }
        Ok(p)
    }
}

fn decode_mocap(path: &Path, seq: u32, ns: u64, data: &[u8]) -> Result<MocapRecord> {
    let msg = PoseInFrame::decode(data)
        .map_err(|e| SynthError::dataset(path, format!("{TOPIC_MOCAP} seq {seq}: bad PoseInFrame: {e}")))?;
    let [x_m, y_m, yaw_rad] = msg
        .to_planar()
        .ok_or_else(|| SynthError::dataset(path, format!("{TOPIC_MOCAP} seq {seq}: pose missing")))?;
    if [x_m, y_m, yaw_rad].iter().any(|v| !v.is_finite()) {
        return Err(SynthError::dataset(
            path,
            format!("{TOPIC_MOCAP} seq {seq}: pose {:?} is not finite", [x_m, y_m, yaw_rad]),
        ));
    }
    Ok(MocapRecord { t_s: super::ns_to_t(ns), x_m, y_m, yaw_rad })
}

/// The `koala` metadata record of an MCAP file, read from the file's start only (koala writes
/// it before any channel); a channel or message before it is an error, as at open.
pub(crate) fn read_mcap_meta(path: &Path) -> Result<RunMeta> {
    let mut stream = RecordStream::open(path)?;
    while let Some(record) = stream.next_record() {
        match record? {
            Record::Metadata(md) if md.name == super::MCAP_METADATA_NAME => {
                return meta_from_map(path, &md.metadata);
            }
            Record::Channel(ch) => {
                return Err(SynthError::dataset(
                    path,
                    format!(
                        "channel {} appears before the `{}` metadata record",
                        ch.topic,
                        super::MCAP_METADATA_NAME
                    ),
                ));
            }
            Record::Message { .. } | Record::Chunk { .. } | Record::DataEnd(_) => break,
            _ => {}
        }
    }
    Err(SynthError::dataset(path, format!("metadata record `{}` missing", super::MCAP_METADATA_NAME)))
}

/// An opened, validated koala MCAP file.
pub(crate) struct McapRunReader {
    path: PathBuf,
    meta: RunMeta,
    mocap: Vec<MocapRecord>,
    poses: Vec<FramePoses>,
}

impl McapRunReader {
    /// Validates the whole file in one streaming pass (no image decoding) and keeps the mocap.
    pub fn open(path: &Path) -> Result<Self> {
        let mut scanner = Scanner::new(path, false, None)?;
        let mut mocap = Vec::new();
        let mut poses = Vec::new();
        while let Some(item) = scanner.next_item() {
            match item? {
                Item::Frame(mut p) => poses.push(decode_poses(path, &mut p)?),
                Item::Mocap(seq, ns, data) => mocap.push(decode_mocap(path, seq, ns, &data)?),
            }
        }
        let meta = scanner.meta.take().ok_or_else(|| {
            SynthError::dataset(path, format!("metadata record `{}` missing", super::MCAP_METADATA_NAME))
        })?;
        let present: Vec<Topic> = scanner.channels.values().copied().collect();
        for slot in [SLOT_IMAGE, SLOT_CALIBRATION, SLOT_POSE_EXACT] {
            if !present.contains(&Topic::Frame(slot)) {
                return Err(SynthError::dataset(path, format!("channel {} missing", FRAME_TOPICS[slot])));
            }
        }
        Ok(Self { path: path.to_path_buf(), meta, mocap, poses })
    }

    pub fn meta(&self) -> &RunMeta {
        &self.meta
    }

    pub fn mocap(&self) -> &[MocapRecord] {
        &self.mocap
    }

    pub fn frame_count(&self) -> usize {
        self.poses.len()
    }

    pub fn poses(&self) -> &[FramePoses] {
        &self.poses
    }

    pub fn frames(&self) -> McapFrames {
        McapFrames {
            scanner: Scanner::new(&self.path, true, None),
            path: self.path.clone(),
            meta: self.meta.clone(),
        }
    }
}

/// Streams decoded frames out of a second pass over the file.
pub(crate) struct McapFrames {
    scanner: Result<Scanner>,
    path: PathBuf,
    meta: RunMeta,
}

impl Iterator for McapFrames {
    type Item = Result<FrameRecord>;

    fn next(&mut self) -> Option<Self::Item> {
        let scanner = match &mut self.scanner {
            Ok(s) => s,
            Err(_) => {
                let failed =
                    std::mem::replace(&mut self.scanner, Err(SynthError::dataset(&self.path, "failed")));
                return failed.err().map(Err);
            }
        };
        loop {
            match scanner.next_item()? {
                Err(e) => return Some(Err(e)),
                Ok(Item::Mocap(..)) => continue,
                Ok(Item::Frame(p)) => return Some(decode_frame(&self.path, &self.meta, p)),
            }
        }
    }
}

/// Decodes (and takes) a frame's pose messages.
fn decode_poses(path: &Path, p: &mut Pending) -> Result<FramePoses> {
    let seq = p.seq;
    let pose = |slot: usize, bytes: Vec<u8>| -> Result<[f64; 3]> {
        let err =
            |what: String| SynthError::dataset(path, format!("{} seq {seq}: {what}", FRAME_TOPICS[slot]));
        let p = PoseInFrame::decode(bytes.as_slice())
            .map_err(|e| err(format!("bad PoseInFrame: {e}")))?
            .to_planar()
            .ok_or_else(|| err("pose missing".into()))?;
        if p.iter().any(|v| !v.is_finite()) {
            return Err(err(format!("pose {p:?} is not finite")));
        }
        Ok(p)
    };
    let exact = pose(SLOT_POSE_EXACT, p.parts[SLOT_POSE_EXACT].take().unwrap_or_default())?;
    let recorded = p.parts[SLOT_POSE_RECORDED].take().map(|b| pose(SLOT_POSE_RECORDED, b)).transpose()?;
    Ok(FramePoses {
        index: u64::from(seq),
        t_s: super::ns_to_t(p.ns),
        world_from_camera_exact: exact,
        world_from_camera_recorded: recorded,
    })
}

fn decode_frame(path: &Path, meta: &RunMeta, mut p: Pending) -> Result<FrameRecord> {
    let seq = p.seq;
    let err = |slot: usize, what: String| {
        SynthError::dataset(path, format!("{} seq {seq}: {what}", FRAME_TOPICS[slot]))
    };
    let FramePoses { world_from_camera_exact: exact, world_from_camera_recorded: recorded, .. } =
        decode_poses(path, &mut p)?;
    let mut take = |slot: usize| p.parts[slot].take();
    let (w, h) = (meta.calibration.width_px, meta.calibration.height_px);

    let calib_bytes = take(SLOT_CALIBRATION).unwrap_or_default();
    let calib = CameraCalibration::decode(calib_bytes.as_slice())
        .map_err(|e| err(SLOT_CALIBRATION, format!("bad CameraCalibration: {e}")))?;
    let expected = calibration_message(&meta.calibration, p.ns);
    if (calib.width, calib.height, &calib.k, &calib.d)
        != (expected.width, expected.height, &expected.k, &expected.d)
    {
        return Err(err(
            SLOT_CALIBRATION,
            format!(
                "{}x{} K={:?} D={:?} differs from the metadata calibration {w}x{h} K={:?} D={:?}",
                calib.width, calib.height, calib.k, calib.d, expected.k, expected.d
            ),
        ));
    }

    let image_bytes = take(SLOT_IMAGE).unwrap_or_default();
    let image = if meta.image_format == ImageFormat::Raw {
        let m = RawImage::decode(image_bytes.as_slice())
            .map_err(|e| err(SLOT_IMAGE, format!("bad RawImage: {e}")))?;
        if m.encoding != "rgb8" || m.step != m.width.wrapping_mul(3) {
            return Err(err(
                SLOT_IMAGE,
                format!("encoding `{}` step {}, expected rgb8 step 3*width", m.encoding, m.step),
            ));
        }
        EncodedImage { format: ImageFormat::Raw, width: m.width, height: m.height, data: m.data }
    } else {
        let m = CompressedImage::decode(image_bytes.as_slice())
            .map_err(|e| err(SLOT_IMAGE, format!("bad CompressedImage: {e}")))?;
        let want = if meta.image_format == ImageFormat::Png { "png" } else { "jpeg" };
        if m.format != want {
            return Err(err(SLOT_IMAGE, format!("format `{}`, the run's is `{want}`", m.format)));
        }
        let mut image = EncodedImage { format: meta.image_format, width: 0, height: 0, data: m.data };
        let (iw, ih) = codec::encoded_dimensions(&image).map_err(|e| err(SLOT_IMAGE, e.to_string()))?;
        image.width = iw;
        image.height = ih;
        image
    };
    codec::encoded_dimensions(&image).map_err(|e| err(SLOT_IMAGE, e.to_string()))?;
    if (image.width, image.height) != (w, h) {
        return Err(err(
            SLOT_IMAGE,
            format!("image is {}x{}, calibration says {w}x{h}", image.width, image.height),
        ));
    }

    let mask_png = |slot: usize, bytes: Vec<u8>| -> Result<Vec<u8>> {
        let m = CompressedImage::decode(bytes.as_slice())
            .map_err(|e| err(slot, format!("bad CompressedImage: {e}")))?;
        if m.format != "png" {
            return Err(err(slot, format!("format `{}`, expected png", m.format)));
        }
        Ok(m.data)
    };
    let class_mask = take(SLOT_CLASS_MASK)
        .map(|b| {
            let png = mask_png(SLOT_CLASS_MASK, b)?;
            codec::decode_class_mask(&png, w, h).map_err(|e| err(SLOT_CLASS_MASK, e.to_string()))
        })
        .transpose()?;
    let id_mask = match (take(SLOT_ID_MASK), take(SLOT_ID_TABLE)) {
        (Some(mask), Some(table)) => {
            let png = mask_png(SLOT_ID_MASK, mask)?;
            let table: IdTable =
                serde_json::from_slice(&table).map_err(|e| err(SLOT_ID_TABLE, format!("bad JSON: {e}")))?;
            if table.index != seq as u64 {
                return Err(err(SLOT_ID_TABLE, format!("table is for frame {}", table.index)));
            }
            Some(codec::decode_id_mask(&png, &table, w, h).map_err(|e| err(SLOT_ID_MASK, e.to_string()))?)
        }
        _ => None,
    };
    Ok(FrameRecord {
        index: seq as u64,
        t_s: super::ns_to_t(p.ns),
        image,
        world_from_camera_exact: exact,
        world_from_camera_recorded: recorded,
        class_mask,
        id_mask,
    })
}

#[cfg(test)]
mod tests {
    use super::super::tests::{H, W, dataset_reason, frames, meta, mocap, read_everything, write};
    use super::super::{DatasetFormat, encode_rgb};
    use super::*;

    /// What a hand-crafted file gets wrong.
    #[derive(Clone, Copy, Default)]
    struct Defect {
        no_metadata: bool,
        no_calibration: bool,
        no_pose_for_frame: Option<u32>,
        image_schema: Option<&'static str>,
        backwards_frame: bool,
        backwards_mocap: bool,
        image_px: Option<(u32, u32)>,
        calibration_fx_px: Option<f64>,
        broken_pose_payload: bool,
    }

    /// Writes a PNG run of 3 frames like [`McapRunWriter`] does, with one `defect`.
    fn craft(path: &Path, d: Defect) {
        let m = meta(ImageFormat::Png);
        let file = BufWriter::new(File::create(path).unwrap());
        let mut w = mcap::WriteOptions::new().compression(None).create(file).unwrap();
        if !d.no_metadata {
            w.write_metadata(&Metadata { name: "koala".into(), metadata: meta_to_map(&m).unwrap() }).unwrap();
        }
        let none = BTreeMap::new();
        let image_schema = d.image_schema.unwrap_or("foxglove.CompressedImage");
        let s_img = w.add_schema(image_schema, "protobuf", proto::COMPRESSED_IMAGE_FDS).unwrap();
        let s_cal =
            w.add_schema("foxglove.CameraCalibration", "protobuf", proto::CAMERA_CALIBRATION_FDS).unwrap();
        let s_pose = w.add_schema("foxglove.PoseInFrame", "protobuf", proto::POSE_IN_FRAME_FDS).unwrap();
        let c_img = w.add_channel(s_img, TOPIC_IMAGE, "protobuf", &none).unwrap();
        let c_cal = w.add_channel(s_cal, TOPIC_CALIBRATION, "protobuf", &none).unwrap();
        let c_pose = w.add_channel(s_pose, TOPIC_POSE_EXACT, "protobuf", &none).unwrap();
        let c_mocap = w.add_channel(s_pose, TOPIC_MOCAP, "protobuf", &none).unwrap();
        let mut put = |ch: u16, seq: u32, ns: u64, data: Vec<u8>| {
            let h = MessageHeader { channel_id: ch, sequence: seq, log_time: ns, publish_time: ns };
            w.write_to_known_channel(&h, &data).unwrap();
        };
        for k in 0..3u32 {
            let ns = if d.backwards_mocap && k == 2 { 1_000 } else { 1_000 + u64::from(k) * 5_000_000 };
            put(c_mocap, k, ns, PoseInFrame::planar(ns, "world", [0.0, 0.0, 0.0]).encode_to_vec());
        }
        for seq in 0..3u32 {
            let ns = if d.backwards_frame && seq == 2 {
                20_000_000
            } else {
                20_000_000 + u64::from(seq) * 16_666_667
            };
            let mut c = m.calibration.clone();
            if let Some(fx) = d.calibration_fx_px {
                c.fx_px = fx;
            }
            if !d.no_calibration {
                put(c_cal, seq, ns, calibration_message(&c, ns).encode_to_vec());
            }
            if d.no_pose_for_frame != Some(seq) {
                let pose = if d.broken_pose_payload {
                    vec![0x1a, 0x7f, 1]
                } else {
                    PoseInFrame::planar(ns, "world", [1.0, 2.0, 0.1]).encode_to_vec()
                };
                put(c_pose, seq, ns, pose);
            }
            let (iw, ih) = d.image_px.unwrap_or((W, H));
            let img = encode_rgb(&vec![77; (iw * ih * 3) as usize], iw, ih, ImageFormat::Png).unwrap();
            let msg = CompressedImage {
                timestamp: None,
                frame_id: "camera".into(),
                data: img.data,
                format: "png".into(),
            };
            put(c_img, seq, ns, msg.encode_to_vec());
        }
        w.finish().unwrap();
    }

    fn reason_for(d: Defect) -> String {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("crafted.mcap");
        craft(&path, d);
        dataset_reason(read_everything(&path))
    }

    #[test]
    fn a_crafted_file_without_defects_reads() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("crafted.mcap");
        craft(&path, Defect::default());
        let (m, mocap, frames) = read_everything(&path).unwrap();
        assert_eq!((mocap.len(), frames.len()), (3, 3));
        assert_eq!(frames[2].world_from_camera_exact[..2], [1.0, 2.0]);
        assert_eq!(super::super::read_meta(&path).unwrap(), m, "the metadata alone");
    }

    #[test]
    fn reading_the_metadata_alone_needs_it_first() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("crafted.mcap");
        craft(&path, Defect { no_metadata: true, ..Default::default() });
        let reason = dataset_reason(super::super::read_meta(&path).map(|_| ()));
        assert!(reason.contains("before the `koala` metadata"), "{reason}");
    }

    #[test]
    fn inconsistent_files_name_what_is_wrong() {
        let cases: [(Defect, &str); 9] = [
            (Defect { no_metadata: true, ..Default::default() }, "before the `koala` metadata"),
            (Defect { no_calibration: true, ..Default::default() }, "no /camera/calibration message"),
            (
                Defect { no_pose_for_frame: Some(1), ..Default::default() },
                "frame seq 1: no /camera/pose_exact",
            ),
            (
                Defect { image_schema: Some("foxglove.RawImage"), ..Default::default() },
                "channel /camera/image: schema `foxglove.RawImage`",
            ),
            (Defect { backwards_frame: true, ..Default::default() }, "non-monotonic"),
            (Defect { backwards_mocap: true, ..Default::default() }, "/mocap/pose seq 2"),
            (
                Defect { image_px: Some((W + 1, H)), ..Default::default() },
                "/camera/image seq 0: image is 25x16, calibration says 24x16",
            ),
            (Defect { calibration_fx_px: Some(1.0), ..Default::default() }, "/camera/calibration seq 0"),
            (
                Defect { broken_pose_payload: true, ..Default::default() },
                "/camera/pose_exact seq 0: bad PoseInFrame",
            ),
        ];
        for (defect, want) in cases {
            let reason = reason_for(defect);
            assert!(reason.contains(want), "expected `{want}` in `{reason}`");
        }
    }

    #[test]
    fn metadata_keys_are_checked() {
        let m = meta(ImageFormat::Png);
        let map = meta_to_map(&m).unwrap();
        assert_eq!(meta_from_map(Path::new("x"), &map).unwrap(), m);
        for key in ["fps", "calibration", "run_kind"] {
            let mut bad = map.clone();
            bad.remove(key);
            let reason = dataset_reason(meta_from_map(Path::new("x"), &bad));
            assert!(reason.contains(&format!("key `{key}` missing")), "{reason}");
        }
        let mut bad = map.clone();
        bad.insert("fps".into(), "-3".into());
        assert!(dataset_reason(meta_from_map(Path::new("x"), &bad)).contains("meta.fps"));
    }

    #[test]
    fn frames_stream_from_a_second_pass() {
        // The open pass keeps no payloads; the frames pass yields frames one at a time.
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("stream.mcap");
        write(
            &path,
            DatasetFormat::Mcap,
            &meta(ImageFormat::Png),
            &mocap(5),
            &frames(ImageFormat::Png, 4, false),
        );
        let reader = McapRunReader::open(&path).unwrap();
        assert_eq!(reader.frame_count(), 4);
        let mut it = reader.frames();
        assert_eq!(it.next().unwrap().unwrap().index, 3);
        assert_eq!(it.next().unwrap().unwrap().index, 5);
        assert_eq!(it.count(), 2);
    }
}

//! Reads an MCAP run as a stream of records: its metadata, then frames and mocap samples in
//! log order, through a small buffer (never the whole file).

use std::collections::HashMap;
use std::fs::File;
use std::io::{BufReader, Read};
use std::path::{Path, PathBuf};

use mcap::records::{MessageHeader, Record};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};
use prost::Message as _;

use super::{
    FRAME_TOPICS, SLOT_CALIBRATION, SLOT_CLASS_MASK, SLOT_ID_MASK, SLOT_ID_TABLE, SLOT_IMAGE,
    SLOT_POSE_EXACT, SLOT_POSE_RECORDED, TOPIC_ID_MASK, TOPIC_ID_TABLE, TOPIC_MOCAP, calibration_message,
    expected_schema, mcap_err, meta_from_map,
};
use crate::dataset::codec::{self, IdTable};
use crate::dataset::proto::{CameraCalibration, CompressedImage, PoseInFrame, RawImage};
use crate::dataset::{EncodedImage, FramePoses, FrameRecord, ImageFormat, MocapRecord, RunMeta};
use crate::error::{Result, SynthError};

/// A streaming MCAP record source: the file is read through a small buffer, never whole.
pub(crate) struct RecordStream {
    pub(crate) path: PathBuf,
    file: BufReader<File>,
    reader: LinearReader,
}

impl RecordStream {
    pub(crate) fn open(path: &Path) -> Result<Self> {
        let mut file = File::open(path).map_err(|e| SynthError::io(path, e))?;
        let len = file.metadata().map_err(|e| SynthError::io(path, e))?.len();
        check_magic(path, &mut file, len)?;
        let options = LinearReaderOptions::default()
            .with_prevalidate_chunk_crcs(true)
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true)
            .with_check_finishes_after_end_magic(true)
            // No record is longer than the file, but a compressed chunk (rosbag2's zstd) opens
            // to more: allow what zstd reaches on images, and never less than 256 MiB.
            .with_record_length_limit(
                usize::try_from(len.saturating_mul(64).max(1 << 28)).unwrap_or(usize::MAX),
            );
        Ok(Self {
            path: path.to_path_buf(),
            file: BufReader::with_capacity(1 << 16, file),
            reader: LinearReader::new_with_options(options),
        })
    }

    pub(crate) fn next_record(&mut self) -> Option<Result<Record<'static>>> {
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
                crate::dataset::MCAP_METADATA_NAME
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
                Record::Metadata(md) if md.name == crate::dataset::MCAP_METADATA_NAME => {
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
    Ok(MocapRecord { t_s: crate::dataset::ns_to_t(ns), x_m, y_m, yaw_rad })
}

/// The `koala` metadata record of an MCAP file, read from the file's start only (koala writes
/// it before any channel); a channel or message before it is an error, as at open.
pub(crate) fn read_mcap_meta(path: &Path) -> Result<RunMeta> {
    match scan_meta(path)? {
        (Some(meta), _) => Ok(meta),
        (None, Some(topic)) => Err(SynthError::dataset(
            path,
            format!(
                "channel {topic} appears before the `{}` metadata record",
                crate::dataset::MCAP_METADATA_NAME
            ),
        )),
        (None, None) => Err(SynthError::dataset(
            path,
            format!("metadata record `{}` missing", crate::dataset::MCAP_METADATA_NAME),
        )),
    }
}

/// [`read_mcap_meta`], with `None` when the file has no `koala` metadata record before its
/// first channel or message (a file koala did not write).
pub(crate) fn read_mcap_meta_if_any(path: &Path) -> Result<Option<RunMeta>> {
    Ok(scan_meta(path)?.0)
}

/// The `koala` metadata record at the file's start, or the topic of the channel found first.
fn scan_meta(path: &Path) -> Result<(Option<RunMeta>, Option<String>)> {
    let mut stream = RecordStream::open(path)?;
    while let Some(record) = stream.next_record() {
        match record? {
            Record::Metadata(md) if md.name == crate::dataset::MCAP_METADATA_NAME => {
                return Ok((Some(meta_from_map(path, &md.metadata)?), None));
            }
            Record::Channel(ch) => return Ok((None, Some(ch.topic))),
            Record::Message { .. } | Record::Chunk { .. } | Record::DataEnd(_) => break,
            _ => {}
        }
    }
    Ok((None, None))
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
            SynthError::dataset(
                path,
                format!("metadata record `{}` missing", crate::dataset::MCAP_METADATA_NAME),
            )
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
        t_s: crate::dataset::ns_to_t(p.ns),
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
        t_s: crate::dataset::ns_to_t(p.ns),
        image,
        world_from_camera_exact: exact,
        world_from_camera_recorded: recorded,
        class_mask,
        id_mask,
    })
}

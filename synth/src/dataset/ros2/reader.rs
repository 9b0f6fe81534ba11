//! Reads a ROS 2 bag (one MCAP file) as a run, in two streaming passes as koala's own MCAP: the
//! open pass validates the file and keeps the calibration, the poses and the motion capture;
//! [`Ros2RunReader::frames`] then streams the images.
//!
//! A bag with the `koala` metadata record (written by `--format ros2`) is read by koala's topic
//! names and frame sequence numbers, exactly. Any other bag is read through its
//! [`Ros2Import`] file: frames are the image topic's messages in order, times are header stamps
//! from the earliest stamp read, and each frame's recorded pose comes from the pose (or mocap)
//! stream at the frame's stamp.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use mcap::records::Record;

use super::cdr::CdrReader;
use super::decode::{Msg, PoseTrack, Role, Stream, calibration_of, decode_image};
use super::msgs::{self, CameraInfo, Header, PoseStamped};
use super::{
    Ros2Import, TOPIC_CAMERA_INFO, TOPIC_CLASS_MASK, TOPIC_ID_MASK, TOPIC_ID_TABLE, TOPIC_IMAGE_COMPRESSED,
    TOPIC_IMAGE_RAW, TOPIC_MOCAP, TOPIC_POSE_EXACT, TOPIC_POSE_RECORDED, compose, yaw_of,
};
use crate::dataset::mcap_io::{RecordStream, pinhole_matrices, read_mcap_meta_if_any};
use crate::dataset::{EncodedImage, FramePoses, ImageFormat, MocapRecord, RunMeta};
use crate::error::{Result, SynthError};

/// Which topic plays which role, and whose bag it is.
#[derive(Clone, Debug)]
pub(super) struct Layout {
    topics: Vec<(String, Role)>,
    source: Source,
}

/// Whose bag, and so how its frames are numbered and timed.
#[derive(Clone, Debug)]
enum Source {
    /// koala's own: frames numbered by MCAP sequence, times the stamps as written.
    Koala(RunMeta),
    /// A robot's, read through its import file: frames in order, times from the first stamp.
    Import(Ros2Import),
}

impl Layout {
    fn koala(meta: RunMeta) -> Self {
        let image =
            if meta.image_format == ImageFormat::Raw { TOPIC_IMAGE_RAW } else { TOPIC_IMAGE_COMPRESSED };
        let topics = [
            (image, Role::Image),
            (TOPIC_CAMERA_INFO, Role::CameraInfo),
            (TOPIC_POSE_EXACT, Role::PoseExact),
            (TOPIC_POSE_RECORDED, Role::PoseRecorded),
            (TOPIC_MOCAP, Role::Mocap),
            (TOPIC_CLASS_MASK, Role::ClassMask),
            (TOPIC_ID_MASK, Role::IdMask),
            (TOPIC_ID_TABLE, Role::IdTable),
        ];
        Self {
            topics: topics.iter().map(|(t, r)| (t.to_string(), *r)).collect(),
            source: Source::Koala(meta),
        }
    }

    fn import(import: Ros2Import) -> Self {
        let mut topics =
            vec![(import.image.clone(), Role::Image), (import.camera_info.clone(), Role::CameraInfo)];
        topics.extend(import.pose.clone().map(|t| (t, Role::PoseRecorded)));
        topics.extend(import.mocap.clone().map(|t| (t, Role::Mocap)));
        Self { topics, source: Source::Import(import) }
    }

    fn role(&self, topic: &str) -> Option<Role> {
        self.topics.iter().find(|(t, _)| t == topic).map(|(_, r)| *r)
    }

    pub(super) fn topic(&self, role: Role) -> &str {
        self.topics.iter().find(|(_, r)| *r == role).map(|(t, _)| t.as_str()).unwrap_or("?")
    }
}

/// Walks the records of a bag, checking each known channel's schema and encoding.
pub(super) struct Scanner {
    stream: RecordStream,
    layout: Layout,
    schemas: HashMap<u16, (String, String)>,
    channels: HashMap<u16, (Role, bool, u8)>,
    seen: Vec<Role>,
}

impl Scanner {
    pub(super) fn new(path: &Path, layout: Layout) -> Result<Self> {
        Ok(Self {
            stream: RecordStream::open(path)?,
            layout,
            schemas: HashMap::new(),
            channels: HashMap::new(),
            seen: Vec::new(),
        })
    }

    fn err(&self, reason: String) -> SynthError {
        SynthError::dataset(&self.stream.path, reason)
    }

    fn on_channel(&mut self, ch: mcap::records::Channel) -> Result<()> {
        let Some(role) = self.layout.role(&ch.topic) else { return Ok(()) };
        let (name, encoding) = self
            .schemas
            .get(&ch.schema_id)
            .ok_or_else(|| self.err(format!("channel {}: unknown schema id {}", ch.topic, ch.schema_id)))?;
        if !role.types().contains(&name.as_str()) || ch.message_encoding != "cdr" || encoding != "ros2msg" {
            return Err(self.err(format!(
                "channel {}: type `{name}` ({encoding}), messages {}; koala reads it as {} (ros2msg), messages cdr",
                ch.topic,
                ch.message_encoding,
                role.types().join(" or ")
            )));
        }
        let quality = ch.metadata.get("koala.jpeg_quality").and_then(|q| q.parse().ok()).unwrap_or(0);
        let raw = name == msgs::IMAGE;
        self.channels.insert(ch.id, (role, raw, quality));
        if !self.seen.contains(&role) {
            self.seen.push(role);
        }
        Ok(())
    }

    /// The next message of a known role; `None` at the end of the file.
    pub(super) fn next_msg(&mut self) -> Option<Result<Msg>> {
        loop {
            let record = match self.stream.next_record()? {
                Err(e) => return Some(Err(e)),
                Ok(r) => r,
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
                Record::Message { header, data } => {
                    if let Some(&(role, raw, jpeg_quality)) = self.channels.get(&header.channel_id) {
                        return Some(Ok(Msg { role, header, data: data.into_owned(), raw, jpeg_quality }));
                    }
                }
                _ => {}
            }
        }
    }
}

/// An opened, validated ROS 2 bag.
pub(crate) struct Ros2RunReader {
    pub(super) path: PathBuf,
    pub(super) layout: Layout,
    pub(super) meta: RunMeta,
    mocap: Vec<MocapRecord>,
    pub(super) poses: Vec<FramePoses>,
    /// Stamp of time 0, nanoseconds.
    pub(super) t0_ns: u64,
}

impl Ros2RunReader {
    /// Opens koala's own bag by its metadata, or a foreign one by its import file.
    pub fn open(path: &Path) -> Result<Self> {
        let layout = match read_mcap_meta_if_any(path)? {
            Some(meta) => Layout::koala(meta),
            None => match Ros2Import::find(path)? {
                Some((import, _)) => Layout::import(import),
                None => {
                    let [a, b] = Ros2Import::candidates(path);
                    return Err(SynthError::dataset(
                        path,
                        format!(
                            "a ROS 2 bag koala did not write: name its image, camera_info and pose topics and the \
                             camera's height in {} (or {} for every bag of the folder), e.g.\n  image = \
                             \"/camera/image_raw\"\n  camera_info = \"/camera/camera_info\"\n  pose = \
                             \"/mocap/camera\"\n  height_m = 0.0487\n(docs/ros2.md)",
                            a.display(),
                            b.display()
                        ),
                    ));
                }
            },
        };
        Self::scan(path, layout)
    }

    fn scan(path: &Path, layout: Layout) -> Result<Self> {
        let mut scanner = Scanner::new(path, layout.clone())?;
        let bad = |topic: &str, i: u64, why: String| {
            SynthError::dataset(path, format!("{topic} message {i}: {why}"))
        };
        let (mut images, mut exact, mut recorded, mut mocap): (Vec<(u32, u64)>, Stream, Stream, Stream) =
            Default::default();
        let mut info: Option<CameraInfo> = None;
        let mut first_image: Option<EncodedImage> = None;
        let mut counts: HashMap<Role, u64> = HashMap::new();
        while let Some(msg) = scanner.next_msg() {
            let msg = msg?;
            let i = *counts.entry(msg.role).and_modify(|n| *n += 1).or_insert(0);
            let topic = layout.topic(msg.role);
            let header = || {
                CdrReader::new(&msg.data).and_then(|mut r| Header::read(&mut r)).map_err(|e| bad(topic, i, e))
            };
            match msg.role {
                Role::Image => {
                    let stamp = header()?.stamp_ns;
                    if let Some(&(_, last)) = images.last()
                        && stamp <= last
                    {
                        return Err(bad(
                            topic,
                            i,
                            format!("stamp {stamp} ns does not follow the previous {last} ns"),
                        ));
                    }
                    if first_image.is_none() {
                        first_image = Some(decode_image(&msg).map_err(|e| bad(topic, i, e))?.0);
                    }
                    images.push((msg.header.sequence, stamp));
                }
                Role::CameraInfo => {
                    let m = CameraInfo::decode(&msg.data).map_err(|e| bad(topic, i, e))?;
                    match &info {
                        None => info = Some(m),
                        Some(first)
                            if (first.width, first.height, first.k, &first.d)
                                != (m.width, m.height, m.k, &m.d) =>
                        {
                            return Err(bad(
                                topic,
                                i,
                                "differs from the first camera info (size, K or D)".into(),
                            ));
                        }
                        Some(_) => {}
                    }
                }
                Role::PoseExact | Role::PoseRecorded | Role::Mocap => {
                    let m = PoseStamped::decode(&msg.data).map_err(|e| bad(topic, i, e))?;
                    let p = [m.pose.t[0], m.pose.t[1], yaw_of(m.pose.q)];
                    if p.iter().any(|v| !v.is_finite()) {
                        return Err(bad(topic, i, format!("pose {p:?} is not finite")));
                    }
                    let stream = match msg.role {
                        Role::PoseExact => &mut exact,
                        Role::PoseRecorded => &mut recorded,
                        _ => &mut mocap,
                    };
                    if let Some(&(last, _)) = stream.last()
                        && m.header.stamp_ns <= last
                    {
                        return Err(bad(
                            topic,
                            i,
                            format!("stamp {} ns does not follow {last} ns", m.header.stamp_ns),
                        ));
                    }
                    stream.push((m.header.stamp_ns, p));
                }
                Role::ClassMask | Role::IdMask | Role::IdTable => {}
            }
        }
        for role in [Role::Image, Role::CameraInfo] {
            if !scanner.seen.contains(&role) {
                return Err(SynthError::dataset(path, format!("no channel {}", layout.topic(role))));
            }
        }
        let (Some(info), Some(first_image)) = (info, first_image) else {
            let topic =
                if images.is_empty() { layout.topic(Role::Image) } else { layout.topic(Role::CameraInfo) };
            return Err(SynthError::dataset(path, format!("{topic} has no message")));
        };
        match layout.source.clone() {
            Source::Koala(meta) => Self::koala(path, layout, meta, &info, images, exact, recorded, mocap),
            Source::Import(import) => {
                Self::imported(path, layout, &import, &info, first_image, images, recorded, mocap)
            }
        }
    }

    #[allow(clippy::too_many_arguments)]
    fn koala(
        path: &Path,
        layout: Layout,
        meta: RunMeta,
        info: &CameraInfo,
        images: Vec<(u32, u64)>,
        exact: Stream,
        recorded: Stream,
        mocap: Stream,
    ) -> Result<Self> {
        let c = &meta.calibration;
        let (k, _, _) = pinhole_matrices(c);
        if (info.width, info.height, info.k, info.d.as_slice())
            != (c.width_px, c.height_px, k, c.distortion.as_slice())
        {
            return Err(SynthError::dataset(
                path,
                format!("{TOPIC_CAMERA_INFO} differs from the metadata calibration"),
            ));
        }
        let exact: HashMap<u64, [f64; 3]> = exact.into_iter().collect();
        let recorded: HashMap<u64, [f64; 3]> = recorded.into_iter().collect();
        let poses = images
            .iter()
            .map(|&(seq, ns)| {
                let exact = exact.get(&ns).copied().ok_or_else(|| {
                    SynthError::dataset(
                        path,
                        format!("frame seq {seq}: no {TOPIC_POSE_EXACT} message at {ns} ns"),
                    )
                })?;
                Ok(FramePoses {
                    index: u64::from(seq),
                    t_s: crate::dataset::ns_to_t(ns),
                    world_from_camera_exact: exact,
                    world_from_camera_recorded: recorded.get(&ns).copied(),
                })
            })
            .collect::<Result<_>>()?;
        let mocap = PoseTrack::new(&mocap, 0).records();
        Ok(Self { path: path.to_path_buf(), layout, meta, mocap, poses, t0_ns: 0 })
    }

    #[allow(clippy::too_many_arguments)]
    fn imported(
        path: &Path,
        layout: Layout,
        import: &Ros2Import,
        info: &CameraInfo,
        first_image: EncodedImage,
        images: Vec<(u32, u64)>,
        recorded: Stream,
        mocap: Stream,
    ) -> Result<Self> {
        let calibration = calibration_of(path, layout.topic(Role::CameraInfo), info, import)?;
        if (first_image.width, first_image.height) != (calibration.width_px, calibration.height_px) {
            return Err(SynthError::dataset(
                path,
                format!(
                    "{}: images are {}x{}, the camera info says {}x{}",
                    import.image,
                    first_image.width,
                    first_image.height,
                    calibration.width_px,
                    calibration.height_px
                ),
            ));
        }
        let firsts = [images.first().map(|i| i.1), recorded.first().map(|p| p.0), mocap.first().map(|p| p.0)];
        let t0_ns = firsts.into_iter().flatten().min().unwrap_or(0);
        let (recorded_t, mocap_t) = (PoseTrack::new(&recorded, t0_ns), PoseTrack::new(&mocap, t0_ns));
        let poses = images
            .iter()
            .enumerate()
            .map(|(i, &(_, ns))| {
                let rec = if import.pose.is_some() {
                    recorded_t.at(ns, import.max_pose_gap_s)
                } else {
                    mocap_t.at(ns, import.max_pose_gap_s).map(|m| compose(m, import.robot_from_camera))
                };
                FramePoses {
                    index: i as u64,
                    t_s: crate::dataset::ns_to_t(ns - t0_ns),
                    world_from_camera_exact: rec.unwrap_or([f64::NAN; 3]),
                    world_from_camera_recorded: rec,
                }
            })
            .collect::<Vec<_>>();
        let rate = |n: usize, first: u64, last: u64| {
            crate::dataset::estimated_rate_hz(n, crate::dataset::ns_to_t(last - first))
        };
        let fps = rate(images.len(), images[0].1, images[images.len() - 1].1);
        let mocap_rate_hz = match (mocap.first(), mocap.last()) {
            (Some(a), Some(b)) if mocap.len() > 1 => rate(mocap.len(), a.0, b.0),
            _ => 0.0,
        };
        let meta = RunMeta {
            run_name: path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default(),
            run_kind: import.kind,
            scenario_toml: String::new(),
            koala_version: String::new(),
            seed: 0,
            fps,
            mocap_rate_hz,
            image_format: first_image.format,
            calibration,
        };
        let mocap = mocap_t.records();
        Ok(Self { path: path.to_path_buf(), layout, meta, mocap, poses, t0_ns })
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
}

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

use mcap::records::{MessageHeader, Record};

use super::cdr::CdrReader;
use super::msgs::{self, CameraInfo, CompressedImage, Header, Image, PoseStamped};
use super::{
    Ros2Import, TOPIC_CAMERA_INFO, TOPIC_CLASS_MASK, TOPIC_ID_MASK, TOPIC_ID_TABLE, TOPIC_IMAGE_COMPRESSED,
    TOPIC_IMAGE_RAW, TOPIC_MOCAP, TOPIC_POSE_EXACT, TOPIC_POSE_RECORDED, compose, yaw_of,
};
use crate::camera::Calibration;
use crate::dataset::codec::{self, IdTable};
use crate::dataset::mcap_io::{RecordStream, read_mcap_meta_if_any};
use crate::dataset::{EncodedImage, FramePoses, FrameRecord, ImageFormat, MocapRecord, RunMeta};
use crate::error::{Result, SynthError};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
enum Role {
    Image,
    CameraInfo,
    PoseExact,
    PoseRecorded,
    Mocap,
    ClassMask,
    IdMask,
    IdTable,
}

impl Role {
    /// The message types a channel of this role may carry.
    fn types(self) -> &'static [&'static str] {
        match self {
            Role::Image => &[msgs::IMAGE, msgs::COMPRESSED_IMAGE],
            Role::CameraInfo => &[msgs::CAMERA_INFO],
            Role::PoseExact | Role::PoseRecorded | Role::Mocap => &[msgs::POSE_STAMPED],
            Role::ClassMask | Role::IdMask => &[msgs::COMPRESSED_IMAGE],
            Role::IdTable => &[msgs::STRING],
        }
    }
}

/// Which topic plays which role, and how frames are numbered.
#[derive(Clone, Debug)]
struct Layout {
    topics: Vec<(String, Role)>,
    /// koala's own bag: frames are numbered by MCAP sequence, times are stamps as written.
    koala: Option<RunMeta>,
    import: Option<Ros2Import>,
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
            koala: Some(meta),
            import: None,
        }
    }

    fn import(import: Ros2Import) -> Self {
        let mut topics =
            vec![(import.image.clone(), Role::Image), (import.camera_info.clone(), Role::CameraInfo)];
        topics.extend(import.pose.clone().map(|t| (t, Role::PoseRecorded)));
        topics.extend(import.mocap.clone().map(|t| (t, Role::Mocap)));
        Self { topics, koala: None, import: Some(import) }
    }

    fn role(&self, topic: &str) -> Option<Role> {
        self.topics.iter().find(|(t, _)| t == topic).map(|(_, r)| *r)
    }

    fn topic(&self, role: Role) -> &str {
        self.topics.iter().find(|(_, r)| *r == role).map(|(t, _)| t.as_str()).unwrap_or("?")
    }
}

/// One message of a known role, as the scan hands it over.
struct Msg {
    role: Role,
    header: MessageHeader,
    data: Vec<u8>,
    /// The channel carries `sensor_msgs/msg/Image` (else `CompressedImage`), for images.
    raw: bool,
    /// The channel's `koala.jpeg_quality`, for images.
    jpeg_quality: u8,
}

/// Walks the records of a bag, checking each known channel's schema and encoding.
struct Scanner {
    stream: RecordStream,
    layout: Layout,
    schemas: HashMap<u16, (String, String)>,
    channels: HashMap<u16, (Role, bool, u8)>,
    seen: Vec<Role>,
}

impl Scanner {
    fn new(path: &Path, layout: Layout) -> Result<Self> {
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
    fn next_msg(&mut self) -> Option<Result<Msg>> {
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
    path: PathBuf,
    layout: Layout,
    meta: RunMeta,
    mocap: Vec<MocapRecord>,
    poses: Vec<FramePoses>,
    /// Stamp of time 0, nanoseconds.
    t0_ns: u64,
}

/// A pose stream, by stamp.
type Stream = Vec<(u64, [f64; 3])>;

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
        match (&layout.koala, &layout.import) {
            (Some(meta), _) => {
                Self::koala(path, layout.clone(), meta.clone(), &info, images, exact, recorded, mocap)
            }
            (None, Some(import)) => {
                let import = import.clone();
                Self::imported(path, layout, &import, &info, first_image, images, recorded, mocap)
            }
            (None, None) => unreachable!("a layout is koala's or imported"),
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
        let k = [c.fx_px, 0.0, c.cx_px, 0.0, c.fy_px, c.cy_px, 0.0, 0.0, 1.0];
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
        let mocap = mocap_records(&mocap, 0);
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
        let gap_ns = (import.max_pose_gap_s * 1e9) as u64;
        let poses = images
            .iter()
            .enumerate()
            .map(|(i, &(_, ns))| {
                let rec = if import.pose.is_some() {
                    interpolate(&recorded, ns, gap_ns)
                } else {
                    interpolate(&mocap, ns, gap_ns).map(|m| compose(m, import.robot_from_camera))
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
            if n > 1 && last > first { (n - 1) as f64 / crate::dataset::ns_to_t(last - first) } else { 1.0 }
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
        let mocap = mocap_records(&mocap, t0_ns);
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

    pub fn frames(&self) -> Ros2Frames<'_> {
        Ros2Frames {
            scanner: Some(Scanner::new(&self.path, self.layout.clone())),
            state: FrameState { reader: self, next: 0, labels: Labels::default() },
        }
    }
}

/// The calibration of a foreign bag: size, K and D from its camera info, scale from the height.
fn calibration_of(path: &Path, topic: &str, info: &CameraInfo, import: &Ros2Import) -> Result<Calibration> {
    let [fx, _, cx, _, fy, cy, ..] = info.k;
    if !(fx.is_finite() && fx > 0.0 && fy.is_finite() && fy > 0.0 && cx.is_finite() && cy.is_finite()) {
        return Err(SynthError::dataset(
            path,
            format!("{topic}: K = {:?} has no usable focal lengths", info.k),
        ));
    }
    if info.d.len() > 5 {
        return Err(SynthError::dataset(
            path,
            format!(
                "{topic}: {} distortion coefficients ({}); koala keeps plumb_bob's 5",
                info.d.len(),
                info.distortion_model
            ),
        ));
    }
    let mut distortion = [0.0; 5];
    distortion[..info.d.len()].copy_from_slice(&info.d);
    let c = Calibration {
        width_px: info.width,
        height_px: info.height,
        fx_px: fx,
        fy_px: fy,
        cx_px: cx,
        cy_px: cy,
        m_per_px_x: import.height_m / fx,
        m_per_px_y: import.height_m / fy,
        height_m: import.height_m,
        distortion,
        robot_from_camera: import.robot_from_camera,
    };
    crate::dataset::validate_calibration(&c, &format!("{}: {topic}", path.display()))?;
    Ok(c)
}

fn mocap_records(stream: &Stream, t0_ns: u64) -> Vec<MocapRecord> {
    stream
        .iter()
        .filter(|(ns, _)| *ns >= t0_ns)
        .map(|&(ns, [x_m, y_m, yaw_rad])| MocapRecord {
            t_s: crate::dataset::ns_to_t(ns - t0_ns),
            x_m,
            y_m,
            yaw_rad,
        })
        .collect()
}

/// The stream's pose at `ns`: the sample stamped `ns`, else the two around it interpolated
/// (yaw the short way round), when they are at most `max_gap_ns` apart.
fn interpolate(stream: &Stream, ns: u64, max_gap_ns: u64) -> Option<[f64; 3]> {
    let i = stream.partition_point(|(t, _)| *t < ns);
    let (tb, b) = *stream.get(i)?;
    if tb == ns {
        return Some(b);
    }
    let (ta, a) = *stream.get(i.checked_sub(1)?)?;
    if tb - ta > max_gap_ns {
        return None;
    }
    let f = (ns - ta) as f64 / (tb - ta) as f64;
    let turn = std::f64::consts::TAU;
    let dyaw = (b[2] - a[2] + std::f64::consts::PI).rem_euclid(turn) - std::f64::consts::PI;
    let mut yaw = a[2] + f * dyaw;
    if yaw > std::f64::consts::PI {
        yaw -= turn;
    } else if yaw <= -std::f64::consts::PI {
        yaw += turn;
    }
    Some([a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), yaw])
}

/// A frame's image message, decoded to the stored [`EncodedImage`] (raw images become rgb8).
fn decode_image(msg: &Msg) -> std::result::Result<(EncodedImage, u64), String> {
    if msg.raw {
        let m = Image::decode(&msg.data)?;
        let (w, h) = (m.width as usize, m.height as usize);
        let channels = match m.encoding.as_str() {
            "rgb8" | "bgr8" => 3,
            "mono8" => 1,
            other => return Err(format!("encoding `{other}`: koala reads rgb8, bgr8 and mono8")),
        };
        if (m.step as usize) < w * channels || m.data.len() < m.step as usize * h {
            return Err(format!(
                "{}x{} {} with step {} needs more than its {} bytes",
                w,
                h,
                m.encoding,
                m.step,
                m.data.len()
            ));
        }
        let mut rgb = Vec::with_capacity(w * h * 3);
        for row in m.data.chunks(m.step as usize).take(h) {
            let row = &row[..w * channels];
            match m.encoding.as_str() {
                "rgb8" => rgb.extend_from_slice(row),
                "bgr8" => row.chunks_exact(3).for_each(|p| rgb.extend_from_slice(&[p[2], p[1], p[0]])),
                _ => row.iter().for_each(|&v| rgb.extend_from_slice(&[v, v, v])),
            }
        }
        let image = EncodedImage { format: ImageFormat::Raw, width: m.width, height: m.height, data: rgb };
        return Ok((image, m.header.stamp_ns));
    }
    let m = CompressedImage::decode(&msg.data)?;
    let f = m.format.to_ascii_lowercase();
    let format = if f.contains("png") {
        ImageFormat::Png
    } else if f.contains("jpeg") || f.contains("jpg") {
        ImageFormat::Jpeg { quality: msg.jpeg_quality }
    } else {
        return Err(format!("format `{}`: koala reads PNG and JPEG", m.format));
    };
    let mut image = EncodedImage { format, width: 0, height: 0, data: m.data };
    let (w, h) = codec::encoded_dimensions(&image).map_err(|e| e.to_string())?;
    (image.width, image.height) = (w, h);
    Ok((image, m.header.stamp_ns))
}

/// The label messages of the frame being read (koala's bags write them before its image).
#[derive(Default)]
struct Labels {
    class: Option<(u64, Vec<u8>)>,
    id: Option<(u64, Vec<u8>)>,
    table: Option<(u64, String)>,
}

/// Streams decoded frames out of a second pass over the bag.
pub(crate) struct Ros2Frames<'a> {
    scanner: Option<Result<Scanner>>,
    state: FrameState<'a>,
}

/// Where the second pass is: the next frame, and the labels read for it.
struct FrameState<'a> {
    reader: &'a Ros2RunReader,
    next: usize,
    labels: Labels,
}

impl FrameState<'_> {
    fn frame(&mut self, msg: Msg) -> Result<FrameRecord> {
        let r = self.reader;
        let topic = r.layout.topic(Role::Image);
        let i = self.next as u64;
        let bad = |why: String| SynthError::dataset(&r.path, format!("{topic} message {i}: {why}"));
        let (image, stamp) = decode_image(&msg).map_err(bad)?;
        let poses = *r
            .poses
            .get(self.next)
            .ok_or_else(|| bad("not seen when the bag was opened (did it change?)".into()))?;
        self.next += 1;
        if crate::dataset::ns_to_t(stamp - r.t0_ns.min(stamp)) != poses.t_s {
            return Err(bad("its stamp differs from the open pass's (did the bag change?)".into()));
        }
        let c = &r.meta.calibration;
        if image.format != r.meta.image_format || (image.width, image.height) != (c.width_px, c.height_px) {
            return Err(bad(format!(
                "{:?} {}x{}, the run's first image is {:?} {}x{}",
                image.format, image.width, image.height, r.meta.image_format, c.width_px, c.height_px
            )));
        }
        let at = |l: &mut Option<(u64, Vec<u8>)>| l.take().filter(|(ns, _)| *ns == stamp).map(|(_, b)| b);
        let class_mask = at(&mut self.labels.class)
            .map(|png| {
                codec::decode_class_mask(&png, c.width_px, c.height_px).map_err(|e| bad(e.to_string()))
            })
            .transpose()?;
        let id_png = at(&mut self.labels.id);
        let table = self.labels.table.take().filter(|(ns, _)| *ns == stamp).map(|(_, t)| t);
        let id_mask = match (id_png, table) {
            (Some(png), Some(table)) => {
                let table: IdTable = serde_json::from_str(&table)
                    .map_err(|e| bad(format!("{TOPIC_ID_TABLE}: bad JSON: {e}")))?;
                Some(
                    codec::decode_id_mask(&png, &table, c.width_px, c.height_px)
                        .map_err(|e| bad(e.to_string()))?,
                )
            }
            _ => None,
        };
        Ok(FrameRecord {
            index: poses.index,
            t_s: poses.t_s,
            image,
            world_from_camera_exact: poses.world_from_camera_exact,
            world_from_camera_recorded: poses.world_from_camera_recorded,
            class_mask,
            id_mask,
        })
    }

    fn label(&mut self, msg: Msg) -> Result<()> {
        let topic = self.reader.layout.topic(msg.role);
        let bad = |e: String| {
            SynthError::dataset(&self.reader.path, format!("{topic} seq {}: {e}", msg.header.sequence))
        };
        if msg.role == Role::IdTable {
            let text = msgs::decode_string(&msg.data).map_err(bad)?;
            self.labels.table = Some((msg.header.log_time, text));
            return Ok(());
        }
        let m = CompressedImage::decode(&msg.data).map_err(bad)?;
        if !m.format.contains("png") {
            return Err(bad(format!("format `{}`, expected PNG", m.format)));
        }
        let slot = if msg.role == Role::ClassMask { &mut self.labels.class } else { &mut self.labels.id };
        *slot = Some((m.header.stamp_ns, m.data));
        Ok(())
    }
}

impl Iterator for Ros2Frames<'_> {
    type Item = Result<FrameRecord>;

    fn next(&mut self) -> Option<Self::Item> {
        let scanner = match self.scanner.as_mut()? {
            Ok(s) => s,
            Err(_) => return self.scanner.take().and_then(|s| s.err()).map(Err),
        };
        let state = &mut self.state;
        loop {
            let msg = match scanner.next_msg() {
                None => {
                    self.scanner = None;
                    return (state.next < state.reader.poses.len()).then(|| {
                        Err(SynthError::dataset(
                            &state.reader.path,
                            "the bag ended before its last frame (did it change?)",
                        ))
                    });
                }
                Some(Err(e)) => return Some(Err(e)),
                Some(Ok(m)) => m,
            };
            let koala = state.reader.layout.koala.is_some();
            let item = match msg.role {
                Role::Image => Some(state.frame(msg)),
                Role::ClassMask | Role::IdMask | Role::IdTable if koala => state.label(msg).err().map(Err),
                _ => None,
            };
            if let Some(item) = item {
                return Some(item);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::interpolate;

    #[test]
    fn poses_interpolate_the_short_way_round_and_not_across_gaps() {
        let s = vec![(0, [0.0, 0.0, 3.0]), (10, [1.0, 2.0, -3.0]), (1000, [5.0, 5.0, 0.0])];
        assert_eq!(interpolate(&s, 10, 5), Some([1.0, 2.0, -3.0]));
        let mid = interpolate(&s, 5, 20).unwrap();
        assert!((mid[0] - 0.5).abs() < 1e-12 && (mid[1] - 1.0).abs() < 1e-12);
        assert!((mid[2].abs() - std::f64::consts::PI).abs() < 1e-12, "{mid:?}");
        assert_eq!(interpolate(&s, 500, 20), None);
        assert_eq!(interpolate(&s, 1001, 20), None);
    }
}

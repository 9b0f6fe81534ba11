//! Writes one run as a ROS 2 bag: an MCAP file with profile `ros2`, `ros2msg` schemas and CDR
//! messages, which `ros2 bag play`, rosbags and Foxglove read. A partial file, renamed when the
//! run is finished, as for koala's own MCAP.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::msgs::{
    self, CameraInfo, CompressedImage, Header, Image, PoseStamped, TfMessage, TransformStamped,
};
use super::{
    CAMERA_FRAME, MAP_FRAME, ROBOT_FRAME, TOPIC_CAMERA_INFO, TOPIC_CLASS_MASK, TOPIC_ID_MASK, TOPIC_ID_TABLE,
    TOPIC_IMAGE_COMPRESSED, TOPIC_IMAGE_RAW, TOPIC_MOCAP, TOPIC_POSE_EXACT, TOPIC_POSE_RECORDED, TOPIC_TF,
    TOPIC_TF_STATIC, camera_pose, planar_pose, robot_from_world_camera,
};
use crate::dataset::mcap_io::{MocapQueue, PartialMcap, pinhole_matrices};
use crate::dataset::{EncodedLabels, FrameRecord, ImageFormat, MocapRecord, RunMeta};
use crate::error::{Result, SynthError};

/// QoS that `ros2 bag play` offers a late subscriber of `/tf_static`: reliable, transient local.
const TF_STATIC_QOS: &str = "- history: 3\n  depth: 0\n  reliability: 1\n  durability: 1\n  deadline:\n    sec: 2147483647\n    nsec: 4294967295\n  lifespan:\n    sec: 2147483647\n    nsec: 4294967295\n  liveliness: 1\n  liveliness_lease_duration:\n    sec: 2147483647\n    nsec: 4294967295\n  avoid_ros_namespace_conventions: false\n";

/// The channel of every topic this writer uses.
#[derive(Default)]
struct Channels(BTreeMap<&'static str, u16>);

impl Channels {
    fn get(&self, topic: &str) -> u16 {
        self.0[topic]
    }
}

/// Writes one run to its own `.NAME.<pid>.<random>.partial`, renamed to NAME on
/// [`Ros2RunWriter::finish`].
pub(crate) struct Ros2RunWriter {
    file: PartialMcap,
    channels: Channels,
    meta: RunMeta,
    mocap: MocapQueue,
    wrote_static: bool,
}

impl Ros2RunWriter {
    pub fn create(path: &Path, meta: &RunMeta, mocap: &[MocapRecord]) -> Result<Self> {
        let mut file = PartialMcap::create(path, "ros2", meta)?;
        let image = match meta.image_format {
            ImageFormat::Raw => (TOPIC_IMAGE_RAW, msgs::IMAGE),
            _ => (TOPIC_IMAGE_COMPRESSED, msgs::COMPRESSED_IMAGE),
        };
        let topics = [
            (TOPIC_TF_STATIC, msgs::TF_MESSAGE),
            (TOPIC_TF, msgs::TF_MESSAGE),
            (TOPIC_MOCAP, msgs::POSE_STAMPED),
            (TOPIC_CAMERA_INFO, msgs::CAMERA_INFO),
            (TOPIC_POSE_EXACT, msgs::POSE_STAMPED),
            (TOPIC_POSE_RECORDED, msgs::POSE_STAMPED),
            (TOPIC_CLASS_MASK, msgs::COMPRESSED_IMAGE),
            (TOPIC_ID_MASK, msgs::COMPRESSED_IMAGE),
            (TOPIC_ID_TABLE, msgs::STRING),
            image,
        ];
        let mut schemas: BTreeMap<&str, u16> = BTreeMap::new();
        let mut channels = Channels::default();
        for (topic, schema) in topics {
            let schema_id = match schemas.get(schema) {
                Some(&id) => id,
                None => {
                    let id = file.add_schema(schema, "ros2msg", msgs::schema_text(schema).as_bytes())?;
                    schemas.insert(schema, id);
                    id
                }
            };
            let mut channel_meta = BTreeMap::new();
            if topic == TOPIC_TF_STATIC {
                channel_meta.insert("offered_qos_profiles".to_string(), TF_STATIC_QOS.to_string());
            }
            if let ImageFormat::Jpeg { quality } = meta.image_format
                && topic == image.0
            {
                channel_meta.insert("koala.jpeg_quality".to_string(), quality.to_string());
            }
            channels.0.insert(topic, file.add_channel(schema_id, topic, "cdr", &channel_meta)?);
        }
        Ok(Self { file, channels, meta: meta.clone(), mocap: MocapQueue::new(mocap), wrote_static: false })
    }

    fn put(&mut self, topic: &str, sequence: u32, ns: u64, data: &[u8]) -> Result<()> {
        self.file.put(self.channels.get(topic), sequence, ns, data)
    }

    /// Writes the mocap samples up to and including `until_ns` (all if `None`).
    fn flush_mocap(&mut self, until_ns: Option<u64>) -> Result<()> {
        let (file, channel) = (&mut self.file, self.channels.get(TOPIC_MOCAP));
        self.mocap.flush(until_ns, |seq, ns, m| {
            let pose = planar_pose([m.x_m, m.y_m, m.yaw_rad]);
            file.put(channel, seq, ns, &PoseStamped { header: Header::new(ns, MAP_FRAME), pose }.encode())
        })
    }

    /// `/tf_static`: the camera's mounting, once, at the first frame's time.
    fn write_static(&mut self, ns: u64) -> Result<()> {
        let c = &self.meta.calibration;
        let msg = TfMessage {
            transforms: vec![TransformStamped {
                header: Header::new(ns, ROBOT_FRAME),
                child_frame_id: CAMERA_FRAME.into(),
                transform: camera_pose(c.robot_from_camera, c.height_m),
            }],
        };
        self.put(TOPIC_TF_STATIC, 0, ns, &msg.encode())?;
        self.wrote_static = true;
        Ok(())
    }

    pub fn write_frame(&mut self, frame: &FrameRecord, labels: EncodedLabels) -> Result<()> {
        let ns = crate::dataset::t_to_ns(frame.t_s)?;
        let seq = u32::try_from(frame.index).map_err(|_| {
            SynthError::invalid(format!("frame[{}].index", frame.index), "MCAP frame indices must fit in u32")
        })?;
        self.flush_mocap(Some(ns))?;
        if !self.wrote_static {
            self.write_static(ns)?;
        }
        let c = self.meta.calibration.clone();
        let robot = robot_from_world_camera(frame.world_from_camera_exact, c.robot_from_camera);
        let tf = TfMessage {
            transforms: vec![TransformStamped {
                header: Header::new(ns, MAP_FRAME),
                child_frame_id: ROBOT_FRAME.into(),
                transform: planar_pose(robot),
            }],
        };
        self.put(TOPIC_TF, seq, ns, &tf.encode())?;
        let (k, r, p) = pinhole_matrices(&c);
        let info = CameraInfo {
            header: Header::new(ns, CAMERA_FRAME),
            height: c.height_px,
            width: c.width_px,
            distortion_model: "plumb_bob".into(),
            d: c.distortion.to_vec(),
            k,
            r,
            p,
        };
        self.put(TOPIC_CAMERA_INFO, seq, ns, &info.encode())?;
        let pose = |p: [f64; 3]| PoseStamped {
            header: Header::new(ns, MAP_FRAME),
            pose: camera_pose(p, c.height_m),
        };
        self.put(TOPIC_POSE_EXACT, seq, ns, &pose(frame.world_from_camera_exact).encode())?;
        if let Some(p) = frame.world_from_camera_recorded {
            self.put(TOPIC_POSE_RECORDED, seq, ns, &pose(p).encode())?;
        }
        let mask = |png: Vec<u8>, format: &str| {
            CompressedImage { header: Header::new(ns, CAMERA_FRAME), format: format.into(), data: png }
                .encode()
        };
        if let Some(png) = labels.class_png {
            self.put(TOPIC_CLASS_MASK, seq, ns, &mask(png, "mono8; png compressed mono8"))?;
        }
        if let Some((png, table)) = labels.id {
            self.put(TOPIC_ID_MASK, seq, ns, &mask(png, "mono16; png compressed mono16"))?;
            let json =
                serde_json::to_string(&table).map_err(|e| SynthError::invalid("id_table", e.to_string()))?;
            self.put(TOPIC_ID_TABLE, seq, ns, &msgs::encode_string(&json))?;
        }
        let header = Header::new(ns, CAMERA_FRAME);
        let (topic, image) = match frame.image.format {
            ImageFormat::Raw => (
                TOPIC_IMAGE_RAW,
                Image {
                    header,
                    height: frame.image.height,
                    width: frame.image.width,
                    encoding: "rgb8".into(),
                    is_bigendian: 0,
                    step: frame.image.width * 3,
                    data: frame.image.data.clone(),
                }
                .encode(),
            ),
            format => {
                let format = if format == ImageFormat::Png {
                    "rgb8; png compressed rgb8"
                } else {
                    "rgb8; jpeg compressed bgr8"
                };
                let msg = CompressedImage { header, format: format.into(), data: frame.image.data.clone() };
                (TOPIC_IMAGE_COMPRESSED, msg.encode())
            }
        };
        self.put(topic, seq, ns, &image)
    }

    pub fn finish(mut self) -> Result<PathBuf> {
        self.flush_mocap(None)?;
        self.file.finish()
    }
}

//! ROS 2 bags: MCAP with profile `ros2`, `ros2msg` schemas and CDR messages, written by
//! [`writer`] and read by [`reader`], koala's own (with the `koala` metadata record) or a real
//! robot's (with a [`Ros2Import`] file naming its topics).
//!
//! Frames follow REP 105 and REP 103: `map` is the world, `base_link` the robot,
//! `camera_optical` the camera (x along image columns, y along rows, z into the floor).

mod cdr;
mod decode;
mod frames;
mod import;
mod msgs;
mod reader;
#[cfg(test)]
mod tests;
mod writer;

use std::io::Read;
use std::path::Path;

pub use self::import::{FOLDER_IMPORT_FILE, Ros2Import};
use self::msgs::Rigid;
pub(crate) use self::reader::Ros2RunReader;
pub(crate) use self::writer::Ros2RunWriter;
use crate::error::{Result, SynthError};

/// Topic of raw frames (`sensor_msgs/msg/Image`, rgb8).
pub const TOPIC_IMAGE_RAW: &str = "/camera/image_raw";
/// Topic of PNG or JPEG frames (`sensor_msgs/msg/CompressedImage`).
pub const TOPIC_IMAGE_COMPRESSED: &str = "/camera/image_raw/compressed";
/// Topic of the calibration (`sensor_msgs/msg/CameraInfo`, one a frame).
pub const TOPIC_CAMERA_INFO: &str = "/camera/camera_info";
/// Topic of the exact camera pose (`geometry_msgs/msg/PoseStamped`, one a frame).
pub const TOPIC_POSE_EXACT: &str = "/camera/pose_exact";
/// Topic of the recorded camera pose (mocap interpolated; `PoseStamped`, one a frame).
pub const TOPIC_POSE_RECORDED: &str = "/camera/pose_recorded";
/// Topic of the raw motion capture of the robot marker (`PoseStamped`, 200 Hz in koala).
pub const TOPIC_MOCAP: &str = "/mocap/pose";
/// Topic of `map → base_link` (`tf2_msgs/msg/TFMessage`, one a frame, from the exact pose).
pub const TOPIC_TF: &str = "/tf";
/// Topic of `base_link → camera_optical` (`TFMessage`, once).
pub const TOPIC_TF_STATIC: &str = "/tf_static";
/// Topic of the class masks (`CompressedImage`, mono8 PNG).
pub const TOPIC_CLASS_MASK: &str = "/labels/class_mask";
/// Topic of the id masks (`CompressedImage`, 16-bit PNG of local indices).
pub const TOPIC_ID_MASK: &str = "/labels/id_mask";
/// Topic of the id tables (`std_msgs/msg/String`, JSON).
pub const TOPIC_ID_TABLE: &str = "/labels/id_table";

/// REP 105's fixed world frame.
const MAP_FRAME: &str = "map";
/// REP 105's robot frame.
const ROBOT_FRAME: &str = "base_link";
/// The camera's optical frame (REP 103's `_optical` convention).
const CAMERA_FRAME: &str = "camera_optical";

/// Whether the MCAP file at `path` says it is a ROS 2 bag (its header's profile is `ros2`).
/// Files too short to hold a header are not; the MCAP reader then says why.
pub(crate) fn is_ros2_mcap(path: &Path) -> Result<bool> {
    let mut head = Vec::with_capacity(64);
    let file = std::fs::File::open(path).map_err(|e| SynthError::io(path, e))?;
    file.take(64).read_to_end(&mut head).map_err(|e| SynthError::io(path, e))?;
    // magic (8), opcode 0x01 (1), record length (8), profile: u32 length + bytes.
    let Some(rest) = head.strip_prefix(mcap::MAGIC) else { return Ok(false) };
    if rest.first() != Some(&0x01) || rest.len() < 13 {
        return Ok(false);
    }
    let n = u32::from_le_bytes(rest[9..13].try_into().expect("4 bytes")) as usize;
    Ok(rest.get(13..13 + n) == Some(b"ros2".as_slice()))
}

/// A planar pose `[x_m, y_m, yaw_rad]` at z = 0, z up.
fn planar_pose(p: [f64; 3]) -> Rigid {
    let (s, c) = (0.5 * p[2]).sin_cos();
    Rigid { t: [p[0], p[1], 0.0], q: [0.0, 0.0, s, c] }
}

/// The optical frame of a camera at planar pose `p` (camera floor frame: x along columns, y
/// against rows, z up), `height_m` above it: the floor frame turned half a turn about x.
fn camera_pose(p: [f64; 3], height_m: f64) -> Rigid {
    // Rz(yaw) · Rx(π) as [x, y, z, w].
    let (s, c) = (0.5 * p[2]).sin_cos();
    Rigid { t: [p[0], p[1], height_m], q: [c, s, 0.0, 0.0] }
}

/// The heading of a rotation's x axis on the floor, wrapped to (−π, π]: the yaw of a planar
/// pose and of a camera's optical frame alike. Equal, bit for bit, to what the Foxglove reader
/// gives for koala's planar quaternions.
fn yaw_of(q: [f64; 4]) -> f64 {
    crate::dataset::proto::quaternion_yaw(q)
}

/// `world_from_robot` of a camera at `world_from_camera`, mounted at `robot_from_camera`.
fn robot_from_world_camera(world_from_camera: [f64; 3], robot_from_camera: [f64; 3]) -> [f64; 3] {
    compose(world_from_camera, invert(robot_from_camera))
}

fn compose(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    let (s, c) = a[2].sin_cos();
    [a[0] + c * b[0] - s * b[1], a[1] + s * b[0] + c * b[1], a[2] + b[2]]
}

fn invert(a: [f64; 3]) -> [f64; 3] {
    let (s, c) = a[2].sin_cos();
    [-(c * a[0] + s * a[1]), s * a[0] - c * a[1], -a[2]]
}

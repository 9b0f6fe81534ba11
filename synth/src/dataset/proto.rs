//! Hand-written prost messages matching the Foxglove protobuf schemas (field numbers checked
//! against the descriptor sets in `synth/schemas/`, printed by
//! `scripts/foxglove_descriptors.py --print`), and those descriptor sets.

/// `foxglove.CompressedImage` FileDescriptorSet (with google/protobuf/timestamp.proto).
pub(crate) const COMPRESSED_IMAGE_FDS: &[u8] = include_bytes!("../../schemas/foxglove.CompressedImage.bin");
/// `foxglove.RawImage` FileDescriptorSet.
pub(crate) const RAW_IMAGE_FDS: &[u8] = include_bytes!("../../schemas/foxglove.RawImage.bin");
/// `foxglove.CameraCalibration` FileDescriptorSet.
pub(crate) const CAMERA_CALIBRATION_FDS: &[u8] =
    include_bytes!("../../schemas/foxglove.CameraCalibration.bin");
/// `foxglove.PoseInFrame` FileDescriptorSet (with Pose, Vector3, Quaternion, Timestamp).
pub(crate) const POSE_IN_FRAME_FDS: &[u8] = include_bytes!("../../schemas/foxglove.PoseInFrame.bin");

/// `google.protobuf.Timestamp`.
#[derive(Clone, Copy, PartialEq, prost::Message)]
pub(crate) struct Timestamp {
    #[prost(int64, tag = "1")]
    pub seconds: i64,
    #[prost(int32, tag = "2")]
    pub nanos: i32,
}

impl Timestamp {
    pub fn from_ns(ns: u64) -> Self {
        Self { seconds: (ns / 1_000_000_000) as i64, nanos: (ns % 1_000_000_000) as i32 }
    }
}

/// `foxglove.CompressedImage`.
#[derive(Clone, PartialEq, prost::Message)]
pub(crate) struct CompressedImage {
    #[prost(message, optional, tag = "1")]
    pub timestamp: Option<Timestamp>,
    #[prost(string, tag = "4")]
    pub frame_id: String,
    #[prost(bytes = "vec", tag = "2")]
    pub data: Vec<u8>,
    #[prost(string, tag = "3")]
    pub format: String,
}

/// `foxglove.RawImage`.
#[derive(Clone, PartialEq, prost::Message)]
pub(crate) struct RawImage {
    #[prost(message, optional, tag = "1")]
    pub timestamp: Option<Timestamp>,
    #[prost(string, tag = "7")]
    pub frame_id: String,
    #[prost(fixed32, tag = "2")]
    pub width: u32,
    #[prost(fixed32, tag = "3")]
    pub height: u32,
    #[prost(string, tag = "4")]
    pub encoding: String,
    #[prost(fixed32, tag = "5")]
    pub step: u32,
    #[prost(bytes = "vec", tag = "6")]
    pub data: Vec<u8>,
}

/// `foxglove.CameraCalibration`.
#[derive(Clone, PartialEq, prost::Message)]
pub(crate) struct CameraCalibration {
    #[prost(message, optional, tag = "1")]
    pub timestamp: Option<Timestamp>,
    #[prost(string, tag = "9")]
    pub frame_id: String,
    #[prost(fixed32, tag = "2")]
    pub width: u32,
    #[prost(fixed32, tag = "3")]
    pub height: u32,
    #[prost(string, tag = "4")]
    pub distortion_model: String,
    #[prost(double, repeated, tag = "5")]
    pub d: Vec<f64>,
    #[prost(double, repeated, tag = "6")]
    pub k: Vec<f64>,
    #[prost(double, repeated, tag = "7")]
    pub r: Vec<f64>,
    #[prost(double, repeated, tag = "8")]
    pub p: Vec<f64>,
}

/// `foxglove.Vector3`.
#[derive(Clone, Copy, PartialEq, prost::Message)]
pub(crate) struct Vector3 {
    #[prost(double, tag = "1")]
    pub x: f64,
    #[prost(double, tag = "2")]
    pub y: f64,
    #[prost(double, tag = "3")]
    pub z: f64,
}

/// `foxglove.Quaternion`.
#[derive(Clone, Copy, PartialEq, prost::Message)]
pub(crate) struct Quaternion {
    #[prost(double, tag = "1")]
    pub x: f64,
    #[prost(double, tag = "2")]
    pub y: f64,
    #[prost(double, tag = "3")]
    pub z: f64,
    #[prost(double, tag = "4")]
    pub w: f64,
}

/// `foxglove.Pose`.
#[derive(Clone, Copy, PartialEq, prost::Message)]
pub(crate) struct Pose {
    #[prost(message, optional, tag = "1")]
    pub position: Option<Vector3>,
    #[prost(message, optional, tag = "2")]
    pub orientation: Option<Quaternion>,
}

/// `foxglove.PoseInFrame`.
#[derive(Clone, PartialEq, prost::Message)]
pub(crate) struct PoseInFrame {
    #[prost(message, optional, tag = "1")]
    pub timestamp: Option<Timestamp>,
    #[prost(string, tag = "2")]
    pub frame_id: String,
    #[prost(message, optional, tag = "3")]
    pub pose: Option<Pose>,
}

/// Quaternion `[qx, qy, qz, qw]` of a rotation by `yaw_rad` about world z.
pub(crate) fn yaw_quaternion(yaw_rad: f64) -> [f64; 4] {
    let (s, c) = (0.5 * yaw_rad).sin_cos();
    [0.0, 0.0, s, c]
}

/// Yaw of a quaternion about z, wrapped to (−π, π].
pub(crate) fn quaternion_yaw(q: [f64; 4]) -> f64 {
    let [x, y, z, w] = q;
    let yaw = (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z));
    if yaw <= -std::f64::consts::PI { yaw + 2.0 * std::f64::consts::PI } else { yaw }
}

impl PoseInFrame {
    /// A planar pose `[x_m, y_m, yaw_rad]` at z = 0 in `frame_id`.
    pub fn planar(ns: u64, frame_id: &str, pose: [f64; 3]) -> Self {
        let [qx, qy, qz, qw] = yaw_quaternion(pose[2]);
        Self {
            timestamp: Some(Timestamp::from_ns(ns)),
            frame_id: frame_id.to_string(),
            pose: Some(Pose {
                position: Some(Vector3 { x: pose[0], y: pose[1], z: 0.0 }),
                orientation: Some(Quaternion { x: qx, y: qy, z: qz, w: qw }),
            }),
        }
    }

    /// The planar pose `[x_m, y_m, yaw_rad]`, or `None` if position or orientation is missing.
    pub fn to_planar(&self) -> Option<[f64; 3]> {
        let pose = self.pose?;
        let p = pose.position?;
        let q = pose.orientation?;
        Some([p.x, p.y, quaternion_yaw([q.x, q.y, q.z, q.w])])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use prost::Message;

    #[test]
    fn yaw_survives_the_quaternion_within_rounding() {
        for yaw in [-3.1, -1.0, 0.0, 0.3, 2.0, 3.1] {
            let back = quaternion_yaw(yaw_quaternion(yaw));
            assert!((back - yaw).abs() < 1e-14, "{yaw} -> {back}");
        }
        // Wrapped: 3π/2 comes back as −π/2.
        let back = quaternion_yaw(yaw_quaternion(1.5 * std::f64::consts::PI));
        assert!((back + 0.5 * std::f64::consts::PI).abs() < 1e-14);
    }

    #[test]
    fn field_numbers_match_the_descriptor_wire_format() {
        // RawImage.width is fixed32 tag 2: key byte (2 << 3) | 5 = 0x15, then 4 LE bytes.
        let msg = RawImage { width: 7, ..Default::default() };
        assert_eq!(msg.encode_to_vec(), vec![0x15, 7, 0, 0, 0]);
        // CompressedImage.format is string tag 3: key 0x1a.
        let msg = CompressedImage { format: "png".into(), ..Default::default() };
        assert_eq!(msg.encode_to_vec(), vec![0x1a, 3, b'p', b'n', b'g']);
        // The descriptor sets name their message and the timestamp dependency.
        for (fds, name) in [
            (COMPRESSED_IMAGE_FDS, &b"CompressedImage"[..]),
            (RAW_IMAGE_FDS, b"RawImage"),
            (CAMERA_CALIBRATION_FDS, b"CameraCalibration"),
            (POSE_IN_FRAME_FDS, b"PoseInFrame"),
        ] {
            assert!(fds.windows(name.len()).any(|w| w == name));
            assert!(fds.windows(31).any(|w| w == b"google/protobuf/timestamp.proto"));
        }
    }

    #[test]
    fn timestamp_splits_ns() {
        assert_eq!(Timestamp::from_ns(3_000_000_007), Timestamp { seconds: 3, nanos: 7 });
    }
}

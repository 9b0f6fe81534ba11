//! The ROS 2 messages koala writes and reads, their `ros2msg` schema texts (the main definition,
//! then each dependency after a line of 80 `=` and `MSG: pkg/Name`, as rosbag2 stores them), and
//! their CDR encoders and decoders.

use super::cdr::{CdrError, CdrReader, CdrWriter};

const SEPARATOR: &str = "================================================================================\n";

const TIME: &str = "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n";
const HEADER: &str = "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n";
const POSE: &str =
    "MSG: geometry_msgs/Pose\ngeometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n";
const POINT: &str = "MSG: geometry_msgs/Point\nfloat64 x\nfloat64 y\nfloat64 z\n";
const VECTOR3: &str = "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n";
const QUATERNION: &str = "MSG: geometry_msgs/Quaternion\nfloat64 x\nfloat64 y\nfloat64 z\nfloat64 w\n";
const TRANSFORM: &str =
    "MSG: geometry_msgs/Transform\ngeometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n";
const TRANSFORM_STAMPED: &str = "MSG: geometry_msgs/TransformStamped\nstd_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n";
const ROI: &str = "MSG: sensor_msgs/RegionOfInterest\nuint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n";

/// `sensor_msgs/msg/Image`.
pub(crate) const IMAGE: &str = "sensor_msgs/msg/Image";
/// `sensor_msgs/msg/CompressedImage`.
pub(crate) const COMPRESSED_IMAGE: &str = "sensor_msgs/msg/CompressedImage";
/// `sensor_msgs/msg/CameraInfo`.
pub(crate) const CAMERA_INFO: &str = "sensor_msgs/msg/CameraInfo";
/// `geometry_msgs/msg/PoseStamped`.
pub(crate) const POSE_STAMPED: &str = "geometry_msgs/msg/PoseStamped";
/// `tf2_msgs/msg/TFMessage`.
pub(crate) const TF_MESSAGE: &str = "tf2_msgs/msg/TFMessage";
/// `std_msgs/msg/String`.
pub(crate) const STRING: &str = "std_msgs/msg/String";

/// The `ros2msg` schema text of one of the types above.
pub(crate) fn schema_text(name: &str) -> String {
    let (main, deps): (&str, &[&str]) = match name {
        IMAGE => (
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n",
            &[HEADER, TIME],
        ),
        COMPRESSED_IMAGE => ("std_msgs/Header header\nstring format\nuint8[] data\n", &[HEADER, TIME]),
        CAMERA_INFO => (
            "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nsensor_msgs/RegionOfInterest roi\n",
            &[HEADER, TIME, ROI],
        ),
        POSE_STAMPED => {
            ("std_msgs/Header header\ngeometry_msgs/Pose pose\n", &[HEADER, TIME, POSE, POINT, QUATERNION])
        }
        TF_MESSAGE => (
            "geometry_msgs/TransformStamped[] transforms\n",
            &[TRANSFORM_STAMPED, HEADER, TIME, TRANSFORM, VECTOR3, QUATERNION],
        ),
        STRING => ("string data\n", &[]),
        other => unreachable!("no schema text for {other}"),
    };
    let mut text = main.to_string();
    for dep in deps {
        text.push_str(SEPARATOR);
        text.push_str(dep);
    }
    text
}

/// `std_msgs/Header`, with the stamp in nanoseconds.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Header {
    pub stamp_ns: u64,
    pub frame_id: String,
}

impl Header {
    pub fn new(stamp_ns: u64, frame_id: &str) -> Self {
        Self { stamp_ns, frame_id: frame_id.into() }
    }

    fn write(&self, w: &mut CdrWriter) {
        // builtin_interfaces/Time holds i32 seconds: koala's times (≤ 1e10 s) need the u32 range,
        // which every ROS 2 reader takes as the two's-complement bits.
        w.i32((self.stamp_ns / 1_000_000_000) as u32 as i32);
        w.u32((self.stamp_ns % 1_000_000_000) as u32);
        w.string(&self.frame_id);
    }

    pub fn read(r: &mut CdrReader<'_>) -> Result<Self, CdrError> {
        let sec = r.i32("header.stamp.sec")?;
        let nanosec = r.u32("header.stamp.nanosec")?;
        if sec < 0 || nanosec >= 1_000_000_000 {
            return Err(format!("header.stamp {sec} s {nanosec} ns is not a time koala can hold (≥ 0)"));
        }
        let frame_id = r.string("header.frame_id")?;
        Ok(Self { stamp_ns: sec as u64 * 1_000_000_000 + u64::from(nanosec), frame_id })
    }
}

/// `sensor_msgs/Image`.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Image {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub encoding: String,
    pub is_bigendian: u8,
    pub step: u32,
    pub data: Vec<u8>,
}

impl Image {
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.header.write(&mut w);
        w.u32(self.height);
        w.u32(self.width);
        w.string(&self.encoding);
        w.u8(self.is_bigendian);
        w.u32(self.step);
        w.bytes(&self.data);
        w.finish()
    }

    pub fn decode(data: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(data)?;
        Ok(Self {
            header: Header::read(&mut r)?,
            height: r.u32("height")?,
            width: r.u32("width")?,
            encoding: r.string("encoding")?,
            is_bigendian: r.u8("is_bigendian")?,
            step: r.u32("step")?,
            data: r.bytes("data")?,
        })
    }
}

/// `sensor_msgs/CompressedImage`.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct CompressedImage {
    pub header: Header,
    pub format: String,
    pub data: Vec<u8>,
}

impl CompressedImage {
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.header.write(&mut w);
        w.string(&self.format);
        w.bytes(&self.data);
        w.finish()
    }

    pub fn decode(data: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(data)?;
        Ok(Self { header: Header::read(&mut r)?, format: r.string("format")?, data: r.bytes("data")? })
    }
}

/// `sensor_msgs/CameraInfo` (binning and ROI are written as zeros, and not read).
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct CameraInfo {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub distortion_model: String,
    pub d: Vec<f64>,
    pub k: [f64; 9],
    pub r: [f64; 9],
    pub p: [f64; 12],
}

impl CameraInfo {
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.header.write(&mut w);
        w.u32(self.height);
        w.u32(self.width);
        w.string(&self.distortion_model);
        w.f64s(&self.d, true);
        w.f64s(&self.k, false);
        w.f64s(&self.r, false);
        w.f64s(&self.p, false);
        for _ in 0..6 {
            w.u32(0); // binning_x, binning_y, roi.x_offset, y_offset, height, width
        }
        w.u8(0); // roi.do_rectify
        w.finish()
    }

    pub fn decode(data: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(data)?;
        let header = Header::read(&mut r)?;
        let height = r.u32("height")?;
        let width = r.u32("width")?;
        let distortion_model = r.string("distortion_model")?;
        let d = r.f64s(None, "d")?;
        let fixed = |r: &mut CdrReader<'_>, n: usize, what: &str| r.f64s(Some(n), what);
        let k = fixed(&mut r, 9, "k")?.try_into().expect("9");
        let rr = fixed(&mut r, 9, "r")?.try_into().expect("9");
        let p = fixed(&mut r, 12, "p")?.try_into().expect("12");
        Ok(Self { header, height, width, distortion_model, d, k, r: rr, p })
    }
}

/// A rigid transform or pose: translation and unit quaternion `[x, y, z, w]`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Rigid {
    pub t: [f64; 3],
    pub q: [f64; 4],
}

impl Rigid {
    fn write(&self, w: &mut CdrWriter) {
        w.f64s(&self.t, false);
        w.f64s(&self.q, false);
    }

    fn read(r: &mut CdrReader<'_>, what: &str) -> Result<Self, CdrError> {
        let t = r.f64s(Some(3), what)?.try_into().expect("3");
        let q = r.f64s(Some(4), what)?.try_into().expect("4");
        Ok(Self { t, q })
    }
}

/// `geometry_msgs/PoseStamped`.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct PoseStamped {
    pub header: Header,
    pub pose: Rigid,
}

impl PoseStamped {
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        self.header.write(&mut w);
        self.pose.write(&mut w);
        w.finish()
    }

    pub fn decode(data: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(data)?;
        Ok(Self { header: Header::read(&mut r)?, pose: Rigid::read(&mut r, "pose")? })
    }
}

/// `geometry_msgs/TransformStamped`.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub transform: Rigid,
}

/// `tf2_msgs/TFMessage`.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct TfMessage {
    pub transforms: Vec<TransformStamped>,
}

impl TfMessage {
    pub fn encode(&self) -> Vec<u8> {
        let mut w = CdrWriter::new();
        w.len(self.transforms.len());
        for t in &self.transforms {
            t.header.write(&mut w);
            w.string(&t.child_frame_id);
            t.transform.write(&mut w);
        }
        w.finish()
    }

    #[cfg(test)]
    pub fn decode(data: &[u8]) -> Result<Self, CdrError> {
        let mut r = CdrReader::new(data)?;
        let n = r.count(4 + 4 + 4 + 4 + 56, "transforms")?;
        let transforms = (0..n)
            .map(|_| {
                Ok(TransformStamped {
                    header: Header::read(&mut r)?,
                    child_frame_id: r.string("child_frame_id")?,
                    transform: Rigid::read(&mut r, "transform")?,
                })
            })
            .collect::<Result<_, CdrError>>()?;
        Ok(Self { transforms })
    }
}

/// `std_msgs/String`.
pub(crate) fn encode_string(s: &str) -> Vec<u8> {
    let mut w = CdrWriter::new();
    w.string(s);
    w.finish()
}

/// `std_msgs/String`.
pub(crate) fn decode_string(data: &[u8]) -> Result<String, CdrError> {
    CdrReader::new(data)?.string("data")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_round_trip() {
        let header = Header::new(3_000_000_007, "camera_optical");
        let image = Image {
            header: header.clone(),
            height: 2,
            width: 3,
            encoding: "rgb8".into(),
            is_bigendian: 0,
            step: 9,
            data: (0..18).collect(),
        };
        assert_eq!(Image::decode(&image.encode()).unwrap(), image);
        let c = CompressedImage { header: header.clone(), format: "png".into(), data: vec![1, 2, 3] };
        assert_eq!(CompressedImage::decode(&c.encode()).unwrap(), c);
        let info = CameraInfo {
            header: header.clone(),
            height: 480,
            width: 632,
            distortion_model: "plumb_bob".into(),
            d: vec![0.1, 0.2, 0.0, 0.0, 0.3],
            k: [1.0, 0.0, 2.0, 0.0, 3.0, 4.0, 0.0, 0.0, 1.0],
            r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            p: [1.0, 0.0, 2.0, 0.0, 0.0, 3.0, 4.0, 0.0, 0.0, 0.0, 1.0, 0.0],
        };
        assert_eq!(CameraInfo::decode(&info.encode()).unwrap(), info);
        let pose = PoseStamped {
            header: header.clone(),
            pose: Rigid { t: [1.0, 2.0, 3.0], q: [0.0, 0.0, 0.6, 0.8] },
        };
        assert_eq!(PoseStamped::decode(&pose.encode()).unwrap(), pose);
        let tf = TfMessage {
            transforms: vec![
                TransformStamped {
                    header: header.clone(),
                    child_frame_id: "base_link".into(),
                    transform: pose.pose,
                },
                TransformStamped { header, child_frame_id: "x".into(), transform: pose.pose },
            ],
        };
        assert_eq!(TfMessage::decode(&tf.encode()).unwrap(), tf);
        assert_eq!(decode_string(&encode_string("{\"a\":1}")).unwrap(), "{\"a\":1}");
    }

    #[test]
    fn schema_texts_name_every_dependency_once() {
        for name in [IMAGE, COMPRESSED_IMAGE, CAMERA_INFO, POSE_STAMPED, TF_MESSAGE, STRING] {
            let text = schema_text(name);
            for line in text.lines().filter(|l| l.starts_with("MSG: ")) {
                assert_eq!(text.lines().filter(|l| l == &line).count(), 1, "{name}: {line}");
            }
        }
        assert!(schema_text(TF_MESSAGE).contains("MSG: geometry_msgs/Transform\n"));
    }
}

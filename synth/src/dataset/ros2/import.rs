//! What koala needs to know about a ROS 2 bag it did not write: which topics hold the images,
//! the camera info, the ground truth and the motion capture, and the camera's height (a
//! `CameraInfo` has no scale). Read from a small TOML beside the bag (see [`Ros2Import::find`]).

use std::path::{Path, PathBuf};

use serde::Deserialize;

use crate::dataset::RunKind;
use crate::error::{Result, SynthError};

/// Name of the import file shared by every bag of a folder.
pub const FOLDER_IMPORT_FILE: &str = "koala-ros2.toml";

/// The import settings of a foreign ROS 2 bag.
///
/// ```toml
/// image = "/camera/image_raw"          # sensor_msgs/Image or CompressedImage
/// camera_info = "/camera/camera_info"  # sensor_msgs/CameraInfo (its first message is used)
/// pose = "/mocap/camera"               # geometry_msgs/PoseStamped: the camera's ground truth
/// mocap = "/mocap/robot"               # geometry_msgs/PoseStamped: the robot marker (optional)
/// height_m = 0.0487                    # lens height above the floor
/// robot_from_camera = [0.0, 0.0, 0.0]  # the camera's mounting, [x_m, y_m, yaw_rad]
/// kind = "evaluation"                  # mapping, evaluation or imported (the default)
/// ```
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ros2Import {
    /// Topic of the frames: `sensor_msgs/msg/Image` (rgb8, bgr8 or mono8) or
    /// `sensor_msgs/msg/CompressedImage` (PNG or JPEG).
    pub image: String,
    /// Topic of `sensor_msgs/msg/CameraInfo`; its first message gives the size, K and D.
    pub camera_info: String,
    /// Topic of the camera's ground-truth pose (`geometry_msgs/msg/PoseStamped`), read as the
    /// recorded pose of each frame: the message with the frame's stamp, else interpolated
    /// between the two around it. Yaw is the heading of the pose's x axis, so a planar z-up
    /// pose and an optical-frame pose (z into the floor) both read right.
    #[serde(default)]
    pub pose: Option<String>,
    /// Topic of the robot marker's motion capture (`geometry_msgs/msg/PoseStamped`): the stream
    /// the map's outlier test reads, and the frames' recorded pose (composed with
    /// `robot_from_camera`) when there is no `pose`.
    #[serde(default)]
    pub mocap: Option<String>,
    /// Lens height above the floor, metres: with the focal lengths it gives the floor's metres
    /// per pixel (`height_m / fx`, `height_m / fy`).
    pub height_m: f64,
    /// The camera's mounting on the robot, `[x_m, y_m, yaw_rad]`.
    #[serde(default)]
    pub robot_from_camera: [f64; 3],
    /// What the run is for.
    #[serde(default = "imported")]
    pub kind: RunKind,
    /// The largest gap between two ground-truth samples a frame's pose is interpolated across,
    /// seconds; a frame in a wider gap (or outside the stream) has no recorded pose.
    #[serde(default = "default_max_gap")]
    pub max_pose_gap_s: f64,
}

fn imported() -> RunKind {
    RunKind::Imported
}

fn default_max_gap() -> f64 {
    0.1
}

impl Ros2Import {
    /// Parses an import file; errors name the file and the field.
    pub fn from_toml(text: &str, path: &Path) -> Result<Self> {
        let this: Self = toml::from_str(text).map_err(|e| {
            SynthError::dataset(path, format!("ROS 2 import settings: {}", e.message().trim_end()))
        })?;
        let bad = |field: &str, why: String| SynthError::dataset(path, format!("`{field}`: {why}"));
        if !(this.height_m.is_finite() && this.height_m > 0.0) {
            return Err(bad("height_m", format!("{} must be finite and > 0", this.height_m)));
        }
        if !(this.max_pose_gap_s.is_finite() && this.max_pose_gap_s > 0.0) {
            return Err(bad("max_pose_gap_s", format!("{} must be finite and > 0", this.max_pose_gap_s)));
        }
        if this.robot_from_camera.iter().any(|v| !v.is_finite()) {
            return Err(bad("robot_from_camera", format!("{:?} must be finite", this.robot_from_camera)));
        }
        for (field, topic) in [("image", Some(&this.image)), ("camera_info", Some(&this.camera_info))]
            .into_iter()
            .chain([("pose", this.pose.as_ref()), ("mocap", this.mocap.as_ref())])
        {
            if topic.is_some_and(|t| t.is_empty()) {
                return Err(bad(field, "an empty topic name".into()));
            }
        }
        Ok(this)
    }

    /// The import file of the bag at `bag`: `NAME.koala.toml` beside `NAME.mcap`, else
    /// [`FOLDER_IMPORT_FILE`] in the same folder; `None` when neither exists.
    pub fn find(bag: &Path) -> Result<Option<(Self, PathBuf)>> {
        for candidate in Self::candidates(bag) {
            match std::fs::read_to_string(&candidate) {
                Ok(text) => return Ok(Some((Self::from_toml(&text, &candidate)?, candidate))),
                Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
                Err(e) => return Err(SynthError::io(&candidate, e)),
            }
        }
        Ok(None)
    }

    /// Where [`Self::find`] looks, in order.
    pub fn candidates(bag: &Path) -> [PathBuf; 2] {
        let dir = bag.parent().unwrap_or(Path::new("."));
        [bag.with_extension("koala.toml"), dir.join(FOLDER_IMPORT_FILE)]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_minimal_file_gets_the_defaults_and_bad_fields_are_named() {
        let p = Path::new("bag.koala.toml");
        let ok = Ros2Import::from_toml("image = \"/i\"\ncamera_info = \"/c\"\nheight_m = 0.05\n", p).unwrap();
        assert_eq!((ok.kind, ok.pose.as_deref(), ok.robot_from_camera), (RunKind::Imported, None, [0.0; 3]));
        for (text, field) in [
            ("image = \"/i\"\ncamera_info = \"/c\"\nheight_m = -1\n", "height_m"),
            ("image = \"/i\"\ncamera_info = \"/c\"\nheight_m = 0.05\npose = \"\"\n", "pose"),
            ("image = \"/i\"\ncamera_info = \"/c\"\nheight_m = 0.05\nmax_pose_gap_s = 0\n", "max_pose_gap_s"),
            ("image = \"/i\"\ncamera_info = \"/c\"\nheight_m = 0.05\ncolour = 1\n", "colour"),
            ("image = \"/i\"\nheight_m = 0.05\n", "camera_info"),
        ] {
            let e = Ros2Import::from_toml(text, p).unwrap_err().to_string();
            assert!(e.contains(field) && e.contains("bag.koala.toml"), "{text}: {e}");
        }
        assert_eq!(Ros2Import::candidates(Path::new("d/run.mcap"))[0], Path::new("d/run.koala.toml"));
    }
}

//! Decoding a bag's messages into koala's records: images, the calibration of a foreign bag,
//! and the pose streams sampled at the frames' stamps.

use std::path::Path;

use mcap::records::MessageHeader;

use super::import::Ros2Import;
use super::msgs::{self, CameraInfo, CompressedImage, Image};
use crate::camera::Calibration;
use crate::dataset::codec;
use crate::dataset::{EncodedImage, ImageFormat, MocapRecord};
use crate::error::{Result, SynthError};
use crate::mocap::MocapSample;

/// A pose stream, by stamp.
pub(super) type Stream = Vec<(u64, [f64; 3])>;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub(super) enum Role {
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
    pub(super) fn types(self) -> &'static [&'static str] {
        match self {
            Role::Image => &[msgs::IMAGE, msgs::COMPRESSED_IMAGE],
            Role::CameraInfo => &[msgs::CAMERA_INFO],
            Role::PoseExact | Role::PoseRecorded | Role::Mocap => &[msgs::POSE_STAMPED],
            Role::ClassMask | Role::IdMask => &[msgs::COMPRESSED_IMAGE],
            Role::IdTable => &[msgs::STRING],
        }
    }
}

/// One message of a known role, as the scan hands it over.
pub(super) struct Msg {
    pub role: Role,
    pub header: MessageHeader,
    pub data: Vec<u8>,
    /// The channel carries `sensor_msgs/msg/Image` (else `CompressedImage`), for images.
    pub raw: bool,
    /// The channel's `koala.jpeg_quality`, for images.
    pub jpeg_quality: u8,
}

/// The calibration of a foreign bag: size, K and D from its camera info, scale from the height.
pub(super) fn calibration_of(
    path: &Path,
    topic: &str,
    info: &CameraInfo,
    import: &Ros2Import,
) -> Result<Calibration> {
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

/// A pose stream as the motion-capture samples koala interpolates, times from `t0_ns`.
pub(super) struct PoseTrack<'a> {
    stream: &'a Stream,
    t0_ns: u64,
    samples: Vec<MocapSample>,
}

impl<'a> PoseTrack<'a> {
    /// `stream`'s samples (none is before `t0_ns`, the earliest stamp read).
    pub(super) fn new(stream: &'a Stream, t0_ns: u64) -> Self {
        let samples = stream
            .iter()
            .map(|&(ns, [x_m, y_m, yaw_rad])| MocapSample {
                t_s: crate::dataset::ns_to_t(ns - t0_ns),
                x_m,
                y_m,
                yaw_rad,
                outlier: false,
            })
            .collect();
        Self { stream, t0_ns, samples }
    }

    /// The pose at stamp `ns`: the sample stamped `ns` exactly, else the two around it
    /// interpolated by [`crate::mocap::interpolate_pose_within`] (yaw the short way round) when
    /// they are at most `max_gap_s` apart.
    pub(super) fn at(&self, ns: u64, max_gap_s: f64) -> Option<[f64; 3]> {
        let i = self.stream.partition_point(|(t, _)| *t < ns);
        if let Some(&(t, p)) = self.stream.get(i)
            && t == ns
        {
            return Some(p);
        }
        let t_s = crate::dataset::ns_to_t(ns.checked_sub(self.t0_ns)?);
        crate::mocap::interpolate_pose_within(&self.samples, t_s, max_gap_s)
            .map(|r| [r.x_m, r.y_m, r.yaw_rad])
    }

    /// The samples as a run's motion capture.
    pub(super) fn records(&self) -> Vec<MocapRecord> {
        self.samples
            .iter()
            .map(|s| MocapRecord { t_s: s.t_s, x_m: s.x_m, y_m: s.y_m, yaw_rad: s.yaw_rad })
            .collect()
    }
}

/// A frame's image message, decoded to the stored [`EncodedImage`] (raw images become rgb8).
pub(super) fn decode_image(msg: &Msg) -> std::result::Result<(EncodedImage, u64), String> {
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

#[cfg(test)]
mod tests {
    use super::PoseTrack;

    #[test]
    fn poses_interpolate_the_short_way_round_and_not_across_gaps() {
        let s = vec![(100, [0.0, 0.0, 3.0]), (110, [1.0, 2.0, -3.0]), (1100, [5.0, 5.0, 0.0])];
        let track = PoseTrack::new(&s, 100);
        let gap = |ns: u64| ns as f64 * 1e-9;
        assert_eq!(track.at(110, gap(5)), Some([1.0, 2.0, -3.0]), "a stamped sample, exactly");
        assert_eq!(track.at(1100, gap(5)), Some([5.0, 5.0, 0.0]), "the last one too");
        let mid = track.at(105, gap(20)).unwrap();
        assert!((mid[0] - 0.5).abs() < 1e-6 && (mid[1] - 1.0).abs() < 1e-6, "{mid:?}");
        assert!((mid[2].abs() - std::f64::consts::PI).abs() < 1e-6, "{mid:?}");
        assert_eq!(track.at(600, gap(20)), None, "a gap wider than allowed");
        assert_eq!(track.at(1101, gap(2000)), None, "after the stream");
        assert_eq!(track.at(99, gap(2000)), None, "before it");
        assert_eq!(track.records()[1].t_s, 10e-9);
    }
}

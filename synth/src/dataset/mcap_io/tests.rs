use super::super::tests::{H, W, dataset_reason, frames, meta, mocap, read_everything, write};
use super::super::{DatasetFormat, encode_rgb};
use std::fs::File;
use std::io::BufWriter;

use mcap::records::{MessageHeader, Metadata};
use prost::Message as _;

use super::*;
use crate::dataset::proto::{self, CompressedImage, PoseInFrame};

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
    /// Frame 1's exact pose has a NaN x.
    nan_pose: bool,
    /// Mocap sample 1 has an infinite yaw (its quaternion reads back as a NaN yaw).
    infinite_mocap: bool,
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
        let yaw = if d.infinite_mocap && k == 1 { f64::INFINITY } else { 0.0 };
        put(c_mocap, k, ns, PoseInFrame::planar(ns, "world", [0.0, 0.0, yaw]).encode_to_vec());
    }
    for seq in 0..3u32 {
        let ns =
            if d.backwards_frame && seq == 2 { 20_000_000 } else { 20_000_000 + u64::from(seq) * 16_666_667 };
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
                let x = if d.nan_pose && seq == 1 { f64::NAN } else { 1.0 };
                PoseInFrame::planar(ns, "world", [x, 2.0, 0.1]).encode_to_vec()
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
    let cases: [(Defect, &str); 11] = [
        (Defect { no_metadata: true, ..Default::default() }, "before the `koala` metadata"),
        (Defect { no_calibration: true, ..Default::default() }, "no /camera/calibration message"),
        (Defect { no_pose_for_frame: Some(1), ..Default::default() }, "frame seq 1: no /camera/pose_exact"),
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
        (Defect { nan_pose: true, ..Default::default() }, "/camera/pose_exact seq 1: pose [NaN"),
        (
            Defect { infinite_mocap: true, ..Default::default() },
            "/mocap/pose seq 1: pose [0.0, 0.0, NaN] is not finite",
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

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

use mcap::records::MessageHeader;

use super::msgs::{self, CameraInfo, Header, Image, PoseStamped};
use super::*;
use crate::dataset::tests::{H, W, dataset_reason, frames, meta, mocap, read_everything, rgb, write};
use crate::dataset::{DatasetFormat, DatasetReader, ImageFormat, RunKind, decode};

#[test]
fn koala_bags_read_back_as_the_foxglove_mcap_of_the_same_run() {
    let dir = tempfile::tempdir().unwrap();
    for (format, labels) in
        [(ImageFormat::Png, true), (ImageFormat::Raw, false), (ImageFormat::Jpeg { quality: 90 }, false)]
    {
        let m = meta(format);
        let f = frames(format, 7, labels);
        let mc = mocap(40);
        let bag = dir.path().join(format!("{}-{labels}.ros2.mcap", format.extension()));
        let fox = dir.path().join(format!("{}-{labels}.mcap", format.extension()));
        write(&bag, DatasetFormat::Ros2, &m, &mc, &f);
        write(&fox, DatasetFormat::Mcap, &m, &mc, &f);
        assert!(is_ros2_mcap(&bag).unwrap() && !is_ros2_mcap(&fox).unwrap());
        assert_eq!(DatasetReader::open(&bag).unwrap().format(), DatasetFormat::Ros2);
        let from_bag = read_everything(&bag).unwrap();
        assert_eq!(from_bag, read_everything(&fox).unwrap(), "{format:?}");
        assert_eq!(from_bag.0, m);
        assert_eq!(from_bag.2.len(), 7);
        assert_eq!(crate::dataset::read_meta(&bag).unwrap(), m);
        if labels {
            assert!(from_bag.2.iter().all(|fr| fr.class_mask.is_some() && fr.id_mask.is_some()));
        }
    }
}

#[test]
fn the_same_run_writes_the_same_bag_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.mcap"), dir.path().join("b.mcap"));
    for p in [&a, &b] {
        write(
            p,
            DatasetFormat::Ros2,
            &meta(ImageFormat::Png),
            &mocap(10),
            &frames(ImageFormat::Png, 4, true),
        );
    }
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
}

#[test]
fn a_truncated_bag_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("full.mcap");
    write(
        &path,
        DatasetFormat::Ros2,
        &meta(ImageFormat::Png),
        &mocap(10),
        &frames(ImageFormat::Png, 4, false),
    );
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    assert!(dataset_reason(DatasetReader::open(&cut).map(|_| ())).contains("truncated"));
}

/// Stamps of the foreign bag start at a real ROS time.
const EPOCH_NS: u64 = 1_734_000_000_000_000_000;

/// A bag as a robot would record it: other topic names, bgr8 frames, a 200 Hz ground truth in
/// the camera's optical frame, no koala metadata.
fn foreign_bag(path: &Path, image_type: &str, compression: Option<mcap::Compression>) {
    let file = BufWriter::new(File::create(path).unwrap());
    let mut w = mcap::WriteOptions::new().compression(compression).profile("ros2").create(file).unwrap();
    let none = BTreeMap::new();
    let schema = |w: &mut mcap::Writer<_>, name: &str| {
        w.add_schema(name, "ros2msg", msgs::schema_text(name).as_bytes()).unwrap()
    };
    let s_img = schema(&mut w, image_type);
    let s_info = schema(&mut w, msgs::CAMERA_INFO);
    let s_pose = schema(&mut w, msgs::POSE_STAMPED);
    let c_img = w.add_channel(s_img, "/robot/cam/image", "cdr", &none).unwrap();
    let c_info = w.add_channel(s_info, "/robot/cam/info", "cdr", &none).unwrap();
    let c_pose = w.add_channel(s_pose, "/vicon/cam", "cdr", &none).unwrap();
    let mut put = |ch: u16, ns: u64, data: Vec<u8>| {
        let h = MessageHeader { channel_id: ch, sequence: 0, log_time: ns + 777, publish_time: ns };
        w.write_to_known_channel(&h, &data).unwrap();
    };
    for k in 0..60u64 {
        let ns = EPOCH_NS + k * 5_000_000;
        let pose = camera_pose([k as f64 * 0.001, 0.5, 0.1 + k as f64 * 0.01], 0.05);
        put(c_pose, ns, PoseStamped { header: Header::new(ns, "map"), pose }.encode());
    }
    for i in 0..4u64 {
        let ns = EPOCH_NS + 10_000_000 + i * 16_666_667;
        let info = CameraInfo {
            header: Header::new(ns, "cam"),
            height: H,
            width: W,
            distortion_model: "plumb_bob".into(),
            d: vec![],
            k: [500.0, 0.0, 11.5, 0.0, 625.0, 7.5, 0.0, 0.0, 1.0],
            r: [0.0; 9],
            p: [0.0; 12],
        };
        put(c_info, ns, info.encode());
        let bgr: Vec<u8> = rgb(i).chunks_exact(3).flat_map(|p| [p[2], p[1], p[0]]).collect();
        let image = Image {
            header: Header::new(ns, "cam"),
            height: H,
            width: W,
            encoding: "bgr8".into(),
            is_bigendian: 0,
            step: W * 3,
            data: bgr,
        };
        put(c_img, ns, image.encode());
    }
    w.finish().unwrap();
}

#[test]
fn a_foreign_bag_reads_through_its_import_file() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("robot.mcap");
    foreign_bag(&bag, msgs::IMAGE, None);
    let why = dataset_reason(DatasetReader::open(&bag).map(|_| ()));
    assert!(why.contains("robot.koala.toml") && why.contains(FOLDER_IMPORT_FILE), "{why}");

    std::fs::write(
        dir.path().join(FOLDER_IMPORT_FILE),
        "image = \"/robot/cam/image\"\ncamera_info = \"/robot/cam/info\"\npose = \"/vicon/cam\"\nheight_m = 0.05\nkind = \"mapping\"\n",
    )
    .unwrap();
    let r = DatasetReader::open(&bag).unwrap();
    let m = r.meta();
    assert_eq!(
        (m.run_name.as_str(), m.run_kind, m.image_format),
        ("robot", RunKind::Mapping, ImageFormat::Raw)
    );
    assert_eq!((m.calibration.m_per_px_x, m.calibration.m_per_px_y), (0.05 / 500.0, 0.05 / 625.0));
    assert!((m.fps - 60.0).abs() < 1e-3, "{}", m.fps);
    let frames: Vec<_> = r.frames().collect::<crate::error::Result<_>>().unwrap();
    assert_eq!(frames.len(), 4);
    for (i, f) in frames.iter().enumerate() {
        assert_eq!(f.index, i as u64);
        assert_eq!(decode(&f.image).unwrap(), rgb(i as u64));
        // Times from the earliest stamp (the first pose, 10 ms before the first frame).
        let t = 0.010 + i as f64 * 0.016_666_667;
        assert!((f.t_s - t).abs() < 1e-9, "{} {t}", f.t_s);
        // The pose stream is linear in time: interpolation gives it back.
        let k = f.t_s / 0.005;
        let p = f.world_from_camera_recorded.unwrap();
        assert!((p[0] - k * 0.001).abs() < 1e-9 && (p[1] - 0.5).abs() < 1e-12, "{p:?}");
        assert!((p[2] - (0.1 + k * 0.01)).abs() < 1e-9, "{p:?}");
        assert_eq!(f.world_from_camera_exact, p);
    }

    // The image topic must carry an image type.
    std::fs::write(
        dir.path().join("robot.koala.toml"),
        "image = \"/vicon/cam\"\ncamera_info = \"/robot/cam/info\"\nheight_m = 0.05\n",
    )
    .unwrap();
    let why = dataset_reason(DatasetReader::open(&bag).map(|_| ()));
    assert!(why.contains("/vicon/cam") && why.contains("geometry_msgs/msg/PoseStamped"), "{why}");
}

#[test]
fn compressed_chunks_read_as_rosbag2_writes_them_by_default() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join(FOLDER_IMPORT_FILE),
        "image = \"/robot/cam/image\"\ncamera_info = \"/robot/cam/info\"\npose = \"/vicon/cam\"\nheight_m = 0.05\n",
    )
    .unwrap();
    let read = |compression| {
        let bag = dir.path().join("run.mcap");
        let _ = std::fs::remove_file(&bag);
        foreign_bag(&bag, msgs::IMAGE, compression);
        read_everything(&bag).unwrap()
    };
    let plain = read(None);
    assert_eq!(plain.2.len(), 4);
    assert_eq!(read(Some(mcap::Compression::Zstd)), plain);
    assert_eq!(read(Some(mcap::Compression::Lz4)), plain);
}

#[test]
fn a_rosbag2_folder_is_pointed_at_its_mcap_file() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("metadata.yaml"), "rosbag2_bagfile_information: {}\n").unwrap();
    std::fs::write(dir.path().join("run_0.mcap"), b"").unwrap();
    let why = dataset_reason(DatasetReader::open(dir.path()).map(|_| ()));
    assert!(why.contains("run_0.mcap"), "{why}");
}

#[test]
fn camera_poses_keep_the_planar_yaw_bit_for_bit() {
    for yaw in [-3.0, -0.4, 0.0, 0.7, 3.1] {
        let planar = crate::dataset::proto::quaternion_yaw(crate::dataset::proto::yaw_quaternion(yaw));
        assert_eq!(yaw_of(camera_pose([0.0, 0.0, yaw], 0.05).q).to_bits(), planar.to_bits());
        assert_eq!(yaw_of(planar_pose([0.0, 0.0, yaw]).q).to_bits(), planar.to_bits());
    }
    let mount = [0.1, -0.02, 0.25];
    let cam = [1.0, 2.0, 0.3];
    let back = compose(robot_from_world_camera(cam, mount), mount);
    assert!(back.iter().zip(cam).all(|(a, b)| (a - b).abs() < 1e-12), "{back:?}");
}

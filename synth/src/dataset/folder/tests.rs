use super::super::tests::{dataset_reason, frames, meta, mocap, read_everything, write};
use super::super::{DatasetFormat, DatasetReader, ImageFormat, RunKind, encode_rgb};
use super::*;

fn written(dir: &Path) -> PathBuf {
    let path = dir.join("RUN");
    write(
        &path,
        DatasetFormat::Folder,
        &meta(ImageFormat::Png),
        &mocap(20),
        &frames(ImageFormat::Png, 4, true),
    );
    path
}

fn edit(path: &Path, f: impl FnOnce(String) -> String) {
    let text = std::fs::read_to_string(path).unwrap();
    std::fs::write(path, f(text)).unwrap();
}

#[test]
fn layout_has_the_documented_files() {
    let dir = tempfile::tempdir().unwrap();
    let run = written(dir.path());
    for f in [
        "meta.json",
        "scenario.toml",
        "calibration.json",
        "frames.csv",
        "frames/000003.png",
        "exact.csv",
        "exact_tum.txt",
        "poses.csv",
        "poses_tum.txt",
        "mocap.csv",
        "mocap_tum.txt",
        "labels/class/000003.png",
        "labels/id/000003.png",
        "labels/id/000003.json",
    ] {
        assert!(run.join(f).is_file(), "{f}");
    }
    let frames_csv = std::fs::read_to_string(run.join("frames.csv")).unwrap();
    assert!(frames_csv.starts_with("index,t_s,file\n3,0.01,frames/000003.png\n"), "{frames_csv}");
    let tum = std::fs::read_to_string(run.join("mocap_tum.txt")).unwrap();
    let line: Vec<f64> = tum.lines().nth(2).unwrap().split(' ').map(|v| v.parse().unwrap()).collect();
    assert_eq!(line.len(), 8);
    assert_eq!(line[0], 0.005);
    assert!((line[6] - (0.5 * (0.5 - 0.7 * 0.005f64)).sin()).abs() < 1e-15);
}

#[test]
fn foreign_data_needs_only_calibration_frames_and_images() {
    let dir = tempfile::tempdir().unwrap();
    let run = dir.path().join("floor-recording");
    std::fs::create_dir_all(run.join("img")).unwrap();
    let c = meta(ImageFormat::Png).calibration;
    std::fs::write(run.join("calibration.json"), serde_json::to_string(&c).unwrap()).unwrap();
    let mut csv = String::from("index,t_s,file,exposure_ms\n");
    for i in 0..3u64 {
        let img = encode_rgb(
            &vec![i as u8; (c.width_px * c.height_px * 3) as usize],
            c.width_px,
            c.height_px,
            ImageFormat::Jpeg { quality: 90 },
        )
        .unwrap();
        std::fs::write(run.join(format!("img/{i}.jpg")), &img.data).unwrap();
        csv += &format!("{i},{},img/{i}.jpg,1.0\n", 0.5 + i as f64 * 0.02);
    }
    std::fs::write(run.join("frames.csv"), csv).unwrap();
    let r = DatasetReader::open(&run).unwrap();
    let m = r.meta();
    assert_eq!((m.run_kind, m.run_name.as_str()), (RunKind::Imported, "floor-recording"));
    assert_eq!(m.image_format, ImageFormat::Jpeg { quality: 0 });
    assert!((m.fps - 50.0).abs() < 1e-9, "{}", m.fps);
    assert!(r.mocap().unwrap().is_empty());
    let frames: Vec<FrameRecord> = r.frames().collect::<Result<_>>().unwrap();
    assert_eq!(frames.len(), 3);
    assert!(frames[1].world_from_camera_exact[0].is_nan());
    assert_eq!(frames[1].world_from_camera_recorded, None);
    // Recorded poses alone stand in for the exact ones.
    std::fs::write(run.join("poses.csv"), "index,t_s,x_m,y_m,yaw_rad\n1,0.52,3,4,0.5\n").unwrap();
    let r = DatasetReader::open(&run).unwrap();
    let f1 = r.frames().nth(1).unwrap().unwrap();
    assert_eq!(f1.world_from_camera_exact, [3.0, 4.0, 0.5]);
    assert_eq!(f1.world_from_camera_recorded, Some([3.0, 4.0, 0.5]));
}

/// `text` with field `col` of line `line` (0: the header) replaced by `value`.
fn set_field(text: &str, line: usize, col: usize, value: &str) -> String {
    text.lines()
        .enumerate()
        .map(|(i, l)| {
            if i != line {
                return format!("{l}\n");
            }
            let mut cols: Vec<&str> = l.split(',').collect();
            cols[col] = value;
            format!("{}\n", cols.join(","))
        })
        .collect()
}

#[test]
fn broken_folders_name_the_file_and_field() {
    type Breaker = fn(&Path);
    let cases: [(Breaker, &str); 13] = [
        (|r| std::fs::remove_file(r.join("calibration.json")).unwrap(), "calibration.json (required)"),
        (|r| std::fs::remove_file(r.join("frames.csv")).unwrap(), "frames.csv (required)"),
        (
            |r| edit(&r.join("frames.csv"), |t| t.replacen("index,t_s,file", "idx,t,file", 1)),
            "frames.csv: header",
        ),
        (
            |r| edit(&r.join("frames.csv"), |t| t.replacen("5,0.02", "5,0.001", 1)),
            "frames.csv line 3: t_s 0.0016666666666666666 is not after 0.01",
        ),
        (
            |r| edit(&r.join("exact.csv"), |t| t.lines().take(3).map(|l| format!("{l}\n")).collect()),
            "exact.csv: frame 7 has no pose",
        ),
        (
            |r| edit(&r.join("poses.csv"), |t| t.replacen("\n3,", "\n4,", 1)),
            "poses.csv line 2: index 4 is not in frames.csv",
        ),
        (
            |r| edit(&r.join("calibration.json"), |t| t.replacen("\"width_px\": 24", "\"width_px\": 25", 1)),
            "meta.json: calibration differs",
        ),
        (
            |r| std::fs::write(r.join("frames/000005.png"), b"\x89PNG\r\n").unwrap(),
            "frame 5 (`frames/000005.png`)",
        ),
        (
            |r| edit(&r.join("mocap.csv"), |t| t.replacen("\n0.005,", "\n0,", 1)),
            "mocap.csv line 3: t_s 0 is non-monotonic",
        ),
        (
            |r| edit(&r.join("exact.csv"), |t| set_field(&t, 1, 2, "NaN")),
            "exact.csv line 2: column `x_m` = `NaN` is not finite",
        ),
        (
            |r| edit(&r.join("poses.csv"), |t| set_field(&t, 1, 4, "inf")),
            "poses.csv line 2: column `yaw_rad` = `inf` is not finite",
        ),
        (
            |r| edit(&r.join("mocap.csv"), |t| set_field(&t, 2, 1, "-inf")),
            "mocap.csv line 3: column `x_m` = `-inf` is not finite",
        ),
        (
            |r| {
                edit(&r.join("calibration.json"), |t| {
                    let mut v: serde_json::Value = serde_json::from_str(&t).unwrap();
                    v["height_m"] = serde_json::json!(0.0);
                    v.to_string()
                })
            },
            "calibration.json: invalid value for `calibration.height_m`: 0 must be finite and > 0",
        ),
    ];
    for (breaker, want) in cases {
        let dir = tempfile::tempdir().unwrap();
        let run = written(dir.path());
        breaker(&run);
        let reason = dataset_reason(read_everything(&run));
        assert!(reason.contains(want), "expected `{want}` in `{reason}`");
    }
}

#[test]
fn image_size_must_match_the_calibration() {
    let dir = tempfile::tempdir().unwrap();
    let run = written(dir.path());
    let img = encode_rgb(&[9; 8 * 8 * 3], 8, 8, ImageFormat::Png).unwrap();
    std::fs::write(run.join("frames/000007.png"), &img.data).unwrap();
    let reason = dataset_reason(read_everything(&run));
    assert!(
        reason.contains("frame 7 (`frames/000007.png`): image is 8x8, calibration.json says 24x16"),
        "{reason}"
    );
}

use super::partial::tests::partials;
use super::*;
use crate::camera::Calibration;

pub(super) const W: u32 = 24;
pub(super) const H: u32 = 16;

pub(super) fn calibration() -> Calibration {
    Calibration {
        width_px: W,
        height_px: H,
        fx_px: 560.0,
        fy_px: 750.5,
        cx_px: 11.5,
        cy_px: 7.5,
        m_per_px_x: 7.83e-5,
        m_per_px_y: 5.83e-5,
        height_m: 0.044,
        distortion: [-0.1, 0.02, 1e-4, -2e-4, 0.003],
        robot_from_camera: [0.1, -0.02, 0.25],
    }
}

pub(super) fn meta(format: ImageFormat) -> RunMeta {
    RunMeta {
        run_name: "eval-test".into(),
        run_kind: RunKind::Evaluation,
        scenario_toml: "[run]\nseed = 7\nname = \"eval-test\"\n".into(),
        koala_version: "0.1.0-test".into(),
        seed: 7,
        fps: 60.0,
        mocap_rate_hz: 200.0,
        image_format: format,
        calibration: calibration(),
    }
}

pub(super) fn rgb(i: u64) -> Vec<u8> {
    (0..W * H * 3).map(|k| ((k as u64 * 13 + i * 31 + (k as u64 / 7) * i) % 256) as u8).collect()
}

pub(super) fn frames(format: ImageFormat, n: u64, labels: bool) -> Vec<FrameRecord> {
    (0..n)
        .map(|i| {
            let t_s = 0.01 + i as f64 / 60.0;
            let mut f = FrameRecord::new(
                i * 2 + 3,
                t_s,
                encode_rgb(&rgb(i), W, H, format).unwrap(),
                [0.3 * t_s + 1.0, -0.2 * t_s, 0.5 - 0.7 * t_s],
            );
            if i % 3 != 1 {
                f.world_from_camera_recorded = Some([0.3 * t_s + 1.001, -0.2 * t_s - 0.002, 0.5 - 0.7 * t_s]);
            }
            if labels {
                f.class_mask = Some((0..W * H).map(|k| ((k as u64 + i) % 4) as u8).collect());
                f.id_mask = Some(
                    (0..W * H)
                        .map(|k| if k % 5 == 0 { 0 } else { (u64::MAX - i) ^ (k as u64 / 40) })
                        .collect(),
                );
            }
            f
        })
        .collect()
}

pub(super) fn mocap(n: usize) -> Vec<MocapRecord> {
    (0..n)
        .map(|k| {
            let t_s = k as f64 * 0.005;
            MocapRecord { t_s, x_m: 1.0 + 0.3 * t_s, y_m: -0.2 * t_s, yaw_rad: 0.5 - 0.7 * t_s }
        })
        .collect()
}

pub(super) fn write(
    path: &Path,
    format: DatasetFormat,
    meta: &RunMeta,
    mocap: &[MocapRecord],
    frames: &[FrameRecord],
) {
    let mut w = DatasetWriter::create(path, format, meta, mocap).unwrap();
    let (a, b) = frames.split_at(frames.len() / 2);
    for f in a {
        w.write_frame(f).unwrap();
    }
    w.write_frames(b).unwrap();
    assert_eq!(w.finish().unwrap(), path);
}

/// Opens and reads every frame (see [`assert_poses_match`]).
fn read_all(path: &Path) -> (DatasetReader, Vec<FrameRecord>) {
    let r = DatasetReader::open(path).unwrap();
    let frames = r.frames().collect::<Result<Vec<_>>>().unwrap();
    assert_poses_match(&r, &frames, path);
    (r, frames)
}

/// The poses kept at open equal the frames' (bit for bit, NaN included).
pub(super) fn assert_poses_match(r: &DatasetReader, frames: &[FrameRecord], path: &Path) {
    let bits = |p: [f64; 3]| p.map(f64::to_bits);
    let from_frames: Vec<_> = frames
        .iter()
        .map(|f| {
            (
                f.index,
                f.t_s.to_bits(),
                bits(f.world_from_camera_exact),
                f.world_from_camera_recorded.map(bits),
            )
        })
        .collect();
    let kept: Vec<_> = r
        .poses()
        .iter()
        .map(|p| {
            (
                p.index,
                p.t_s.to_bits(),
                bits(p.world_from_camera_exact),
                p.world_from_camera_recorded.map(bits),
            )
        })
        .collect();
    assert_eq!(kept, from_frames, "{}: poses() and frames() disagree", path.display());
}

fn dir_bytes(root: &Path) -> BTreeMap<PathBuf, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![root.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.insert(p.strip_prefix(root).unwrap().to_path_buf(), std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

use std::collections::BTreeMap;

fn assert_pose_close(a: [f64; 3], b: [f64; 3], what: &str) {
    assert_eq!(a[0], b[0], "{what} x");
    assert_eq!(a[1], b[1], "{what} y");
    assert!((a[2] - b[2]).abs() < 1e-14, "{what} yaw {} vs {}", a[2], b[2]);
}

#[test]
fn mcap_round_trip_keeps_every_record() {
    let dir = tempfile::tempdir().unwrap();
    for format in [ImageFormat::Png, ImageFormat::Jpeg { quality: 90 }, ImageFormat::Raw] {
        let path = dir.path().join(format!("run-{}.mcap", format.extension()));
        let (m, mc, fr) = (meta(format), mocap(100), frames(format, 7, true));
        write(&path, DatasetFormat::Mcap, &m, &mc, &fr);
        let (r, back) = read_all(&path);
        assert_eq!(r.format(), DatasetFormat::Mcap);
        assert_eq!(r.meta(), &m);
        assert_eq!(read_meta(&path).unwrap(), m);
        assert_eq!(r.frame_count(), fr.len());
        let mocap_back = r.mocap().unwrap();
        assert_eq!(mocap_back.len(), mc.len());
        for (a, b) in mocap_back.iter().zip(&mc) {
            assert!((a.t_s - b.t_s).abs() <= 0.5e-9);
            assert_pose_close([a.x_m, a.y_m, a.yaw_rad], [b.x_m, b.y_m, b.yaw_rad], "mocap");
        }
        assert_eq!(back.len(), fr.len());
        for (a, b) in back.iter().zip(&fr) {
            assert_eq!(a.index, b.index);
            assert!((a.t_s - b.t_s).abs() <= 0.5e-9, "t {} vs {}", a.t_s, b.t_s);
            assert_eq!(a.image, b.image);
            assert_pose_close(a.world_from_camera_exact, b.world_from_camera_exact, "exact");
            assert_eq!(a.world_from_camera_recorded.is_some(), b.world_from_camera_recorded.is_some());
            if let (Some(x), Some(y)) = (a.world_from_camera_recorded, b.world_from_camera_recorded) {
                assert_pose_close(x, y, "recorded");
            }
            assert_eq!(a.class_mask, b.class_mask);
            assert_eq!(a.id_mask, b.id_mask);
        }
    }
}

#[test]
fn folder_round_trip_is_exact() {
    let dir = tempfile::tempdir().unwrap();
    for format in [ImageFormat::Png, ImageFormat::Jpeg { quality: 80 }, ImageFormat::Raw] {
        let path = dir.path().join(format!("run-{}", format.extension()));
        let (m, mc, fr) = (meta(format), mocap(50), frames(format, 6, true));
        write(&path, DatasetFormat::Folder, &m, &mc, &fr);
        let (r, back) = read_all(&path);
        assert_eq!(r.format(), DatasetFormat::Folder);
        assert_eq!(r.meta(), &m);
        assert_eq!(read_meta(&path).unwrap(), m);
        assert_eq!(r.mocap().unwrap(), mc);
        assert_eq!(back, fr);
    }
}

#[test]
fn writing_twice_gives_identical_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let (m, mc, fr) = (meta(ImageFormat::Png), mocap(40), frames(ImageFormat::Png, 5, true));
    let a = dir.path().join("a.mcap");
    let b = dir.path().join("b.mcap");
    write(&a, DatasetFormat::Mcap, &m, &mc, &fr);
    // Second copy written frame by frame on a one-thread pool.
    let pool = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
    pool.install(|| write(&b, DatasetFormat::Mcap, &m, &mc, &fr));
    assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());

    let fa = dir.path().join("fa");
    let fb = dir.path().join("fb");
    write(&fa, DatasetFormat::Folder, &m, &mc, &fr);
    pool.install(|| write(&fb, DatasetFormat::Folder, &m, &mc, &fr));
    let (da, db) = (dir_bytes(&fa), dir_bytes(&fb));
    assert!(da.contains_key(Path::new("labels/id/000003.json")));
    assert_eq!(da, db);
}

#[test]
fn mcap_messages_are_in_time_order() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("order.mcap");
    write(
        &path,
        DatasetFormat::Mcap,
        &meta(ImageFormat::Png),
        &mocap(60),
        &frames(ImageFormat::Png, 5, false),
    );
    let bytes = std::fs::read(&path).unwrap();
    let mut last = 0;
    let mut n = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        assert!(m.log_time >= last, "{} after {last} on {}", m.log_time, m.channel.topic);
        last = m.log_time;
        n += 1;
    }
    // 60 mocap + 5 frames × (calibration, exact, image) + 3 recorded (frames 0, 2, 3).
    assert_eq!(n, 60 + 5 * 3 + 3);
    let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
    assert_eq!(summary.metadata_indexes.len(), 1);
    assert!(summary.chunk_indexes.iter().all(|c| c.compression.is_empty()));
}

#[test]
fn unfinished_writers_leave_no_final_name() {
    let dir = tempfile::tempdir().unwrap();
    let fr = frames(ImageFormat::Png, 3, true);
    for (format, name) in [(DatasetFormat::Mcap, "run.mcap"), (DatasetFormat::Folder, "run")] {
        let path = dir.path().join(name);
        let mut w = DatasetWriter::create(&path, format, &meta(ImageFormat::Png), &mocap(10)).unwrap();
        w.write_frames(&fr).unwrap();
        assert_eq!(partials(&path).len(), 1, "{:?}", partials(&path));
        assert!(!is_complete(&path));
        drop(w);
        assert!(!is_complete(&path));
        assert!(partials(&path).is_empty());
        write(&path, format, &meta(ImageFormat::Png), &mocap(10), &fr);
        assert!(is_complete(&path));
        assert!(partials(&path).is_empty());
        // An existing run is not overwritten.
        assert!(matches!(
            DatasetWriter::create(&path, format, &meta(ImageFormat::Png), &[]),
            Err(SynthError::Io { .. })
        ));
    }
    assert_eq!(partial_path(Path::new("/a/b/run.mcap")).unwrap(), Path::new("/a/b/.run.mcap.partial"));
}

#[test]
fn writers_refuse_inconsistent_frames() {
    let dir = tempfile::tempdir().unwrap();
    let fr = frames(ImageFormat::Png, 3, true);
    for format in [DatasetFormat::Mcap, DatasetFormat::Folder] {
        let path = dir.path().join(format!("{format:?}"));
        let mut w = DatasetWriter::create(&path, format, &meta(ImageFormat::Png), &[]).unwrap();
        w.write_frame(&fr[1]).unwrap();
        let field = |r: Result<()>| match r {
            Err(SynthError::InvalidParameter { field, .. }) => field,
            other => panic!("{other:?}"),
        };
        assert_eq!(field(w.write_frame(&fr[0])), "frame[3].index");
        let mut f = fr[2].clone();
        f.t_s = fr[1].t_s;
        assert_eq!(field(w.write_frame(&f)), "frame[7].t_s");
        f.t_s = fr[1].t_s + 1e-10;
        assert_eq!(field(w.write_frame(&f)), "frame[7].t_s");
        let mut f = fr[2].clone();
        f.image = encode_rgb(&vec![0; (W * 2 * H * 3) as usize], W * 2, H, ImageFormat::Png).unwrap();
        assert_eq!(field(w.write_frame(&f)), "frame[7].image");
        let mut f = fr[2].clone();
        f.image = encode_rgb(&rgb(0), W, H, ImageFormat::Raw).unwrap();
        assert_eq!(field(w.write_frame(&f)), "frame[7].image.format");
        let mut f = fr[2].clone();
        f.class_mask = Some(vec![0; 3]);
        assert_eq!(field(w.write_frame(&f)), "frame[7].class_mask");
        let mut f = fr[2].clone();
        f.world_from_camera_exact[0] = f64::NAN;
        assert_eq!(field(w.write_frame(&f)), "frame[7].world_from_camera_exact");
    }
    let mut bad = meta(ImageFormat::Png);
    bad.fps = 0.0;
    let r = DatasetWriter::create(&dir.path().join("x"), DatasetFormat::Mcap, &bad, &[]);
    assert!(matches!(r, Err(SynthError::InvalidParameter { field, .. }) if field == "meta.fps"));
    let mut mc = mocap(3);
    mc[2].t_s = mc[1].t_s;
    let r = DatasetWriter::create(&dir.path().join("y"), DatasetFormat::Mcap, &meta(ImageFormat::Png), &mc);
    assert!(matches!(r, Err(SynthError::InvalidParameter { field, .. }) if field == "mocap[2].t_s"));
}

/// Runs `scripts/check_mcap.py` with the reference Python readers on one file per image
/// format. Needs the venv of `scripts/requirements.txt` at `$KOALA_PYREF` (default: the
/// workspace's `.venv`), so it is ignored by default; `.ci/run` runs it with `--ignored`, and
/// run so without the readers it fails.
#[test]
#[ignore = "needs the reference Python readers (scripts/requirements.txt) at $KOALA_PYREF; CI runs it with --ignored"]
fn python_reference_readers_decode_every_channel() {
    let default = Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python");
    let python = std::env::var("KOALA_PYREF").unwrap_or_else(|_| default.to_string_lossy().into_owned());
    assert!(Path::new(&python).exists(), "no reference Python at {python} (set KOALA_PYREF)");
    let dir = tempfile::tempdir().unwrap();
    let mut paths = Vec::new();
    for format in [ImageFormat::Png, ImageFormat::Jpeg { quality: 90 }, ImageFormat::Raw] {
        let path = dir.path().join(format!("run-{}.mcap", format.extension()));
        write(&path, DatasetFormat::Mcap, &meta(format), &mocap(30), &frames(format, 4, true));
        paths.push(path);
    }
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scripts/check_mcap.py");
    let out = std::process::Command::new(&python).arg(&script).args(&paths).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("/labels/id_table"), "{stdout}");
    assert_eq!(stdout.matches(": ok, 57 messages").count(), 3, "{stdout}");
    // And a broken file fails the check.
    let bytes = std::fs::read(&paths[0]).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let out = std::process::Command::new(&python).arg(&script).arg(&cut).output().unwrap();
    assert!(!out.status.success());
}

/// Reads a dataset completely: open, mocap and every frame.
pub(super) fn read_everything(path: &Path) -> Result<(RunMeta, Vec<MocapRecord>, Vec<FrameRecord>)> {
    let r = DatasetReader::open(path)?;
    let frames = r.frames().collect::<Result<Vec<_>>>()?;
    assert_poses_match(&r, &frames, path);
    Ok((r.meta().clone(), r.mocap()?, frames))
}

pub(super) fn dataset_reason(r: Result<impl std::fmt::Debug>) -> String {
    match r {
        Err(SynthError::Dataset { reason, .. }) => reason,
        other => panic!("expected a Dataset error, got {other:?}"),
    }
}

#[test]
fn truncated_mcap_is_refused_at_every_cut() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("full.mcap");
    write(
        &path,
        DatasetFormat::Mcap,
        &meta(ImageFormat::Png),
        &mocap(40),
        &frames(ImageFormat::Png, 4, true),
    );
    let bytes = std::fs::read(&path).unwrap();
    let cut_path = dir.path().join("cut.mcap");
    let step = (bytes.len() / 300).max(1);
    let cuts = (0..bytes.len()).step_by(step).chain(bytes.len() - 20..bytes.len());
    for cut in cuts {
        std::fs::write(&cut_path, &bytes[..cut]).unwrap();
        let reason = dataset_reason(read_everything(&cut_path));
        // Said as what it is, before any record is parsed.
        let want = if cut < 8 { "not an MCAP file" } else { "truncated or unfinished MCAP file" };
        assert!(reason.contains(want), "cut at {cut}: {reason}");
    }
}

#[test]
fn corrupt_mcap_bytes_are_detected_or_harmless() {
    use rand::Rng;
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("good.mcap");
    write(
        &path,
        DatasetFormat::Mcap,
        &meta(ImageFormat::Png),
        &mocap(40),
        &frames(ImageFormat::Png, 4, true),
    );
    let good = read_everything(&path).unwrap();
    let bytes = std::fs::read(&path).unwrap();
    let bad_path = dir.path().join("bad.mcap");
    let mut rng = crate::rng::stream_rng(11, "dataset-corruption-test", &[]);
    let mut detected = 0;
    let trials = 400;
    for _ in 0..trials {
        let mut b = bytes.clone();
        let at = rng.random_range(0..b.len());
        b[at] ^= rng.random_range(1..=255u8);
        std::fs::write(&bad_path, &b).unwrap();
        match read_everything(&bad_path) {
            Err(SynthError::Dataset { .. }) => detected += 1,
            Err(other) => panic!("byte {at}: not a Dataset error: {other:?}"),
            // Undetected corruption must not change what is read.
            Ok(read) => assert_eq!(read, good, "byte {at} corrupted silently"),
        }
    }
    assert!(detected > trials * 9 / 10, "only {detected} of {trials} corruptions detected");
}

#[test]
fn a_calibration_with_a_zero_or_non_finite_scale_is_refused_naming_the_field() {
    // Issue 14, item 9: `fx_px = 0` and friends were accepted.
    let good = calibration();
    validate_calibration(&good, "calibration").unwrap();
    type Spoil = fn(&mut Calibration);
    let cases: [(&str, Spoil); 5] = [
        ("calibration.fx_px", |c| c.fx_px = 0.0),
        ("calibration.fy_px", |c| c.fy_px = -1.0),
        ("calibration.height_m", |c| c.height_m = f64::NAN),
        ("calibration.m_per_px_x", |c| c.m_per_px_x = f64::INFINITY),
        ("calibration.cx_px", |c| c.cx_px = f64::NAN),
    ];
    for (field, spoil) in cases {
        let mut c = good.clone();
        spoil(&mut c);
        let e = validate_calibration(&c, "calibration").unwrap_err();
        assert!(matches!(&e, SynthError::InvalidParameter { field: f, .. } if f == field), "{field}: {e}");
    }
}

//! `koala render`: one frame, its masks, and the ideal floor.

use crate::util::{koala_err, koala_ok};

fn load(path: &std::path::Path) -> image::RgbImage {
    image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display())).to_rgb8()
}

#[test]
fn render_writes_the_frame_and_aligned_masks() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("frame.png");
    koala_ok(&[
        "render",
        "--scenario",
        "ci-small",
        "--pose",
        "1.5,-2.0,30",
        "--out",
        out.to_str().unwrap(),
        "--labels",
    ]);
    let frame = load(&out);
    let class = load(&dir.path().join("frame.class.png"));
    let ids = load(&dir.path().join("frame.ids.png"));
    assert_eq!(frame.dimensions(), (632, 480));
    assert_eq!(class.dimensions(), (632, 480));
    assert_eq!(ids.dimensions(), (632, 480));
    // Where the class mask says "coloured granule", the frame is brighter than on the matrix.
    let (mut on, mut n_on, mut off, mut n_off) = (0.0, 0u32, 0.0, 0u32);
    for (f, c) in frame.pixels().zip(class.pixels()) {
        let luma = f.0.iter().map(|&v| f64::from(v)).sum::<f64>();
        if c.0 == [20, 20, 20] {
            off += luma;
            n_off += 1;
        } else {
            on += luma;
            n_on += 1;
        }
    }
    assert!(n_on > 1000 && n_off > 1000, "coloured {n_on}, black {n_off}");
    assert!(on / f64::from(n_on) > 1.5 * off / f64::from(n_off), "granules are not brighter than the matrix");
}

#[test]
fn clean_render_is_noise_free_and_differs_from_the_camera_render() {
    let dir = tempfile::tempdir().unwrap();
    let a = dir.path().join("a.png");
    let b = dir.path().join("b.png");
    let real = dir.path().join("real.png");
    let render = |p: &std::path::Path, frame: &str, clean: bool| {
        let out = p.to_str().unwrap();
        let mut v =
            vec!["render", "--scenario", "ci-small", "--pose", "0.3,0.2,0", "--frame", frame, "--out", out];
        if clean {
            v.push("--clean");
        }
        koala_ok(&v);
    };
    render(&a, "0", true);
    render(&b, "1", true);
    render(&real, "0", false);
    // Clean renders have no noise: another noise stream gives the same image.
    assert_eq!(load(&a), load(&b));
    assert_ne!(load(&a), load(&real));
}

#[test]
fn bad_pose_is_refused() {
    let err = koala_err(&["render", "--scenario", "ci-small", "--pose", "1,2", "--out", "/tmp/x.png"]);
    assert!(err.contains("--pose"), "{err}");
    let err = koala_err(&["render", "--scenario", "ci-small", "--pose", "1,2,north", "--out", "/tmp/x.png"]);
    assert!(err.contains("yaw"), "{err}");
    // Far beyond the floor: an error, not an overflow panic (issue 14, item 6).
    let err = koala_err(&["render", "--scenario", "ci-small", "--pose", "1e17,0,0", "--out", "/tmp/x.png"]);
    assert!(err.contains("--pose") && err.contains("x `1e17` lies beyond the floor"), "{err}");
}

#[test]
fn the_10000_m2_hall_renders_far_from_the_origin() {
    // The floor is drawn lazily from hashed cells: a frame 97 m out costs what one at the
    // origin does, and shows granules too.
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("far.png");
    koala_ok(&[
        "render",
        "--scenario",
        "hall-10000m2",
        "--pose",
        "97.3,55.1,10",
        "--out",
        out.to_str().unwrap(),
        "--labels",
    ]);
    let class = load(&dir.path().join("far.class.png"));
    let coloured = class.pixels().filter(|p| p.0 != [20, 20, 20]).count();
    let fraction = coloured as f64 / f64::from(632 * 480);
    assert!((0.03..0.25).contains(&fraction), "coloured fraction {fraction}");
}

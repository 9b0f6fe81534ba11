use super::*;

/// Pixels of `png` within 8 levels of `c` in every channel.
fn count(png: &Path, c: RGBColor) -> usize {
    let img = image::open(png).unwrap().to_rgb8();
    img.pixels().filter(|p| p.0.iter().zip([c.0, c.1, c.2]).all(|(a, b)| a.abs_diff(b) <= 8)).count()
}

fn svg(png: &Path) -> String {
    std::fs::read_to_string(png.with_extension("svg")).unwrap()
}

#[test]
fn the_font_is_a_font() {
    assert!(ab_glyph_check(FONT_BYTES));
}

fn ab_glyph_check(bytes: &'static [u8]) -> bool {
    plotters::style::register_font("koala-test", FontStyle::Normal, bytes).is_ok()
}

#[test]
fn the_trajectory_marks_every_outcome_and_says_what_it_shows() {
    let dir = tempfile::tempdir().unwrap();
    let truth: Vec<[f64; 2]> =
        (0..100).map(|i| [f64::from(i) * 0.01, (f64::from(i) * 0.1).sin() * 0.3]).collect();
    let frames: Vec<FrameMark> = truth
        .iter()
        .enumerate()
        .map(|(i, p)| match i % 4 {
            0 => FrameMark::Missing,
            1 => FrameMark::Wrong([p[0], p[1] - 0.1]),
            3 if i > 90 => FrameMark::Wrong([50.0, 50.0]),
            _ => FrameMark::Success([p[0] + 0.002, p[1]]),
        })
        .collect();
    let t = dir.path().join("t.png");
    let written = trajectory(&t, "Trajectory of eval-a", &truth, &frames).unwrap();
    assert_eq!(written, [t.clone(), t.with_extension("svg")]);
    for c in [TRUTH, PREDICTED, WRONG, MISSING] {
        assert!(count(&t, c) > 100, "{c:?}: {}", count(&t, c));
    }
    let text = svg(&t);
    for label in
        ["Trajectory of eval-a", "x (m)", "y (m)", "ground truth", "true success (47)", "no prediction (25)"]
    {
        assert!(text.contains(label), "{label}");
    }
    assert!(text.contains("wrong prediction (28, 3 off the plot)"), "the far-off predictions are counted");
    // The same data draw the same bytes.
    let again = dir.path().join("again.png");
    trajectory(&again, "Trajectory of eval-a", &truth, &frames).unwrap();
    assert_eq!(std::fs::read(&t).unwrap(), std::fs::read(&again).unwrap());
}

#[test]
fn the_map_view_tells_keypoints_matches_and_inliers_apart() {
    let dir = tempfile::tempdir().unwrap();
    let fp = [[0.0, 0.0], [0.0495, 0.0], [0.0495, 0.028], [0.0, 0.028]];
    let frame = MapViewFrame {
        keypoints: vec![[0.01, 0.012], [0.03, 0.021]],
        matches: vec![[0.02, 0.01], [0.04, 0.02], [0.01, 0.02]],
        inliers: vec![[0.02, 0.01], [0.04, 0.02]],
        estimated_footprint: Some(fp),
        true_footprint: fp.map(|p| [p[0] + 0.001, p[1]]),
    };
    let m = dir.path().join("m.png");
    map_view(&m, "Map around eval-a frame 3", &[[0.01, 0.01], [0.03, 0.02]], &frame).unwrap();
    for c in [MATCH, TRUE_FOOTPRINT, PREDICTED, KEYPOINT, MAP_POINT] {
        assert!(count(&m, c) > 10, "{c:?}: {}", count(&m, c));
    }
    let text = svg(&m);
    for label in
        ["matched map points (3)", "RANSAC inliers (2)", "frame keypoints (2)", "estimated footprint"]
    {
        assert!(text.contains(label), "{label}");
    }
    // Without an estimate, no blue footprint and no legend line for it.
    let none = MapViewFrame { estimated_footprint: None, ..frame };
    map_view(&m, "t", &[], &none).unwrap();
    assert!(!svg(&m).contains("estimated footprint"));
}

#[test]
fn the_confidence_curve_marks_the_chosen_threshold() {
    let dir = tempfile::tempdir().unwrap();
    let c = dir.path().join("c.png");
    confidence_curve(&c, "Confidence", &[[60.0, 10.0], [20.0, 9.0], [0.5, 5.0]], Some(([0.5, 5.0], 17)))
        .unwrap();
    assert!(count(&c, PREDICTED) > 100 && count(&c, TRUTH) > 50);
    let text = svg(&c);
    assert!(text.contains("chosen threshold (17 inliers)") && text.contains("TSR (%)"));
    confidence_curve(&c, "Confidence", &[[0.0, 95.0]], None).unwrap();
    assert!(!svg(&c).contains("chosen threshold"));
}

use koala_localize::FailureReason;

use super::*;
use crate::synth::pose3;

fn row(run: &str, predicted: Option<[f64; 3]>) -> PredictionRow {
    PredictionRow {
        run: run.into(),
        index: 0,
        t_s: 0.0,
        predicted,
        keypoints: 5,
        matches: 4,
        inliers: 3,
        failure: if predicted.is_some() { None } else { Some(FailureReason::RansacFailed) },
        extract_ms: 1.0,
        knn_ms: 0.1,
        ransac_ms: 0.1,
        matched_map_points: Vec::new(),
        inlier_mask: Vec::new(),
        keypoints_in_camera_m: Vec::new(),
    }
}

fn truth(run: &str, group: &str) -> TruthRow {
    TruthRow { run: run.into(), group: group.into(), index: 0, truth: pose3([0.0; 3]) }
}

#[test]
fn predictions_with_duplicate_non_finite_or_unknown_rows_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("p.csv");
    let rows = [row("r1", Some([1.0, 2.0, 0.5])), PredictionRow { index: 1, ..row("r1", None) }];
    write_predictions(&path, &rows).unwrap();
    assert_eq!(read_predictions(&path).unwrap().len(), 2);
    let good = std::fs::read_to_string(&path).unwrap();
    let second = good.lines().nth(1).unwrap().to_owned();
    let cases = [
        (format!("{good}{second}\n"), "line 4: a second row for run `r1` frame 0 (the first is line 2)"),
        (good.replacen(",1.000000000,", ",NaN,", 1), "line 2: field `x_m` is not finite: `NaN`"),
        (good.replacen(",0.500000000,", ",inf,", 1), "line 2: field `yaw_rad` is not finite: `inf`"),
    ];
    for (text, want) in cases {
        std::fs::write(&path, text).unwrap();
        let e = read_predictions(&path).unwrap_err().to_string();
        assert!(e.contains(want) && e.contains("p.csv"), "expected `{want}` in `{e}`");
    }
    // A prediction for a frame no dataset has is not dropped silently.
    let e = evaluate("s", "m", None, &rows, &[truth("r1", "")]).unwrap_err().to_string();
    assert!(
        e.contains("predictions: 1 have no frame in the datasets, the first for run `r1` frame 1"),
        "{e}"
    );
    // Nor are the rows of a run no dataset holds at all (predictions of another dataset).
    let other = [rows[0].clone(), PredictionRow { run: "r9".into(), ..rows[0].clone() }];
    let e = evaluate("s", "m", None, &other, &[truth("r1", "")]).unwrap_err().to_string();
    assert!(e.contains("1 have no frame in the datasets, the first for run `r9` frame 0"), "{e}");
}

#[test]
fn the_comparison_table_has_every_reports_area_groups() {
    // One method evaluated on area `a` only, the other on `a` and `b`.
    let only_a = evaluate("s", "one", None, &[row("r1", Some([0.0; 3]))], &[truth("r1", "a")]).unwrap();
    let both = evaluate(
        "s",
        "two",
        None,
        &[row("r1", None), row("r2", Some([0.0; 3]))],
        &[truth("r1", "a"), truth("r2", "b")],
    )
    .unwrap();
    let table = Report::comparison_markdown(&[only_a, both]);
    let lines: Vec<&str> = table.lines().filter(|l| l.starts_with('|')).collect();
    assert!(lines[0].ends_with("| TSR a | TSR b |"), "{table}");
    assert!(lines[2].starts_with("| one |") && lines[2].ends_with("| 100.0 % | — |"), "{table}");
    assert!(lines[3].starts_with("| two |") && lines[3].ends_with("| 0.0 % | 100.0 % |"), "{table}");
}

#[test]
fn the_report_gives_the_inlier_threshold_that_stops_wrong_answers() {
    // Four right answers (30 inliers), three wrong ones (4 inliers, 1 m off), one failure.
    let mut rows = Vec::new();
    let mut truths = Vec::new();
    for i in 0..8u64 {
        let (predicted, inliers) = match i {
            0..4 => (Some([0.0; 3]), 30),
            4..7 => (Some([1.0, 0.0, 0.0]), 4),
            _ => (None, 0),
        };
        rows.push(PredictionRow { index: i, inliers, ..row("r1", predicted) });
        truths.push(TruthRow { index: i, ..truth("r1", "a") });
    }
    let report = evaluate("s", "m", None, &rows, &truths).unwrap();
    let c = &report.confidence;
    assert_eq!((report.overall.metrics.tsr, report.overall.metrics.psr), (0.5, 0.875));
    let t = c.threshold.unwrap();
    assert_eq!((t.min_inliers, t.tsr, t.psr), (30, 0.5, 0.5));
    let md = report.to_markdown();
    assert!(
        md.contains("`[estimate] min_inliers = 30` brings PSR − TSR from 37.5 to 0.0 points (≤ 1), at 0.0 points of TSR"),
        "{md}"
    );
    assert!(md.contains("| 30 (chosen) | 50.0 % | 50.0 % | 0.0 |"), "{md}");
    // Reports written before the curve existed still read.
    let mut json: serde_json::Value = serde_json::to_value(&report).unwrap();
    json.as_object_mut().unwrap().remove("confidence");
    let old: Report = serde_json::from_value(json).unwrap();
    assert_eq!(old.confidence, Default::default());
    assert!(!old.to_markdown().contains("Confidence"));
}

/// The in-memory front end and the dataset front end give the same frames, poses and images,
/// and so the same maps (byte for byte) and predictions.
#[test]
fn rendered_runs_and_their_datasets_give_the_same_maps_and_predictions() {
    use koala_localize::{EstimateConfig, Method};

    use super::source::{DatasetRun, RenderedRun, RunSource};
    use crate::synth::{SynthOptions, World, synthesize};

    let text = include_str!("../../../tests/data/tiny-dense.toml");
    let scenario = crate::Scenario::from_toml_str(text, Path::new("tiny-dense.toml")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let options = SynthOptions {
        out_dir: dir.path().to_owned(),
        format: None,
        runs: Vec::new(),
        shard: None,
        jobs: None,
        overwrite: false,
    };
    let written = synthesize(&scenario, &options, &|_| {}).unwrap();

    // Run by run: the same frame list, and the same images for a stretch of frames.
    let world = World::new(&scenario).unwrap();
    for (plan, summary) in scenario.runs().unwrap().iter().zip(&written) {
        let rendered = RenderedRun::new(&scenario, &world, plan).unwrap();
        let stored = DatasetRun::open(&summary.path).unwrap();
        // A dataset keeps times in nanoseconds and orientations as quaternions, so the stored
        // poses are the rendered ones to within rounding.
        assert_eq!(rendered.frames().len(), stored.frames().len(), "{}", plan.name);
        for (r, s) in rendered.frames().iter().zip(stored.frames()) {
            assert_eq!(r.index, s.index);
            assert!((r.t_s - s.t_s).abs() <= 1e-9, "{r:?} {s:?}");
            for (a, b) in [(r.recorded, s.recorded), (r.exact, s.exact)] {
                let (a, b) = (a.unwrap(), b.unwrap());
                assert!((a.translation.vector - b.translation.vector).norm() < 1e-12, "{r:?} {s:?}");
                assert!((a.rotation.angle() - b.rotation.angle()).abs() < 1e-12, "{r:?} {s:?}");
            }
        }
        assert_eq!(
            (rendered.name(), rendered.seed(), rendered.group()),
            (stored.name(), stored.seed(), stored.group())
        );
        assert_eq!(rendered.calibration(), stored.calibration());
        let positions: Vec<usize> = (0..rendered.frames().len()).step_by(7).collect();
        let images = |source: &dyn RunSource| {
            let mut all = Vec::new();
            source
                .for_each_batch(&positions, &mut |(batch, rgb)| {
                    all.extend(batch.iter().copied().zip(rgb));
                    Ok(())
                })
                .unwrap();
            all
        };
        let (a, b) = (images(&rendered), images(&stored));
        assert_eq!(a.len(), positions.len());
        assert!(a == b, "{}: the rendered images differ from the stored ones", plan.name);
    }

    // The whole experiment through both front ends.
    let estimate = EstimateConfig { k: 1, ..EstimateConfig::default() };
    let run = |source| {
        run_scenario_many(
            &scenario,
            &[Method::SiftSift],
            &MapOptions::default(),
            &estimate,
            source,
            None,
            &|_| {},
        )
        .unwrap()
        .pop()
        .unwrap()
    };
    let (memory, disk) = (run(FrameSource::Synthesize), run(FrameSource::Datasets(dir.path())));
    // The same clusters and descriptors; positions to within the stored poses' rounding.
    let (a, b) = (memory.map(), disk.map());
    assert_eq!(
        (a.stats.frames, a.stats.keypoints, a.stats.clusters),
        (b.stats.frames, b.stats.keypoints, b.stats.clusters)
    );
    assert_eq!(a.descriptors, b.descriptors);
    for (p, q) in a.keypoints.iter().zip(&b.keypoints) {
        assert_eq!(p.member_count, q.member_count);
        assert!((p.position_in_world_m[0] - q.position_in_world_m[0]).abs() < 1e-12);
        assert!((p.position_in_world_m[1] - q.position_in_world_m[1]).abs() < 1e-12);
    }
    assert_eq!(memory.predictions.len(), disk.predictions.len());
    for (p, q) in memory.predictions.iter().zip(&disk.predictions) {
        assert_eq!(
            (&p.run, p.index, &p.failure, p.keypoints, p.matches, p.inliers),
            (&q.run, q.index, &q.failure, q.keypoints, q.matches, q.inliers)
        );
        assert_eq!(p.matched_map_points.len(), q.matched_map_points.len());
        for (u, v) in p.matched_map_points.iter().zip(&q.matched_map_points) {
            assert!((u[0] - v[0]).abs() < 1e-12 && (u[1] - v[1]).abs() < 1e-12, "{u:?} {v:?}");
        }
        assert!((p.t_s - q.t_s).abs() <= 1e-9);
        match (p.predicted, q.predicted) {
            (Some(x), Some(y)) => assert!(x.iter().zip(y).all(|(u, v)| (u - v).abs() < 1e-9), "{x:?} {y:?}"),
            (x, y) => assert_eq!(x, y),
        }
    }
    assert!(
        memory.predictions.iter().any(|r| r.predicted.is_some()),
        "nothing localized: the comparison is vacuous"
    );
    assert_eq!(memory.truth.len(), disk.truth.len());
    let (m, d) = (&memory.report.overall.metrics, &disk.report.overall.metrics);
    assert_eq!((m.frames, m.tsr, m.psr), (d.frames, d.tsr, d.psr));
}

/// On `ci-small`'s mapping run (its simulated motion capture: 0.4 mm noise, 3 cm jumps, flipped
/// headings), which frames each outlier test leaves out, against which frames' recorded poses
/// are truly off (by the exact poses the simulator knows). No image is rendered.
#[test]
fn the_local_motion_test_leaves_out_the_spoilt_frames_and_keeps_the_rest() {
    use koala_localize::geometry::{OutlierConfig, pose_errors};
    use koala_synth::dataset::RunKind;

    use super::mapping::frame_verdicts;
    use super::source::{RenderedRun, RunSource};
    use crate::synth::World;

    let scenario = crate::load("ci-small").unwrap();
    let world = World::new(&scenario).unwrap();
    let plan = scenario.runs().unwrap().into_iter().find(|p| p.kind == RunKind::Mapping).unwrap();
    let run = RenderedRun::new(&scenario, &world, &plan).unwrap();
    let frames: Vec<_> = run.frames().iter().filter_map(|f| Some((f.t_s, f.recorded?, f.exact?))).collect();
    let timed: Vec<(f64, koala_localize::Pose2)> = frames.iter().map(|f| (f.0, f.1)).collect();
    // Spoilt: the recorded pose is off by more than 5 mm or 5° (noise and the clock offset's
    // lag stay under about 2 mm and 0.5°).
    let spoilt: Vec<bool> = frames
        .iter()
        .map(|f| {
            let (dp, da) = pose_errors(&f.1, &f.2);
            dp > 0.005 || da > 5.0
        })
        .collect();
    let n_spoilt = spoilt.iter().filter(|s| **s).count();
    assert!(n_spoilt >= 3, "only {n_spoilt} spoilt frames: the check needs some");
    let outcome = |cfg: &OutlierConfig| {
        let v = frame_verdicts(&timed, run.mocap(), cfg).unwrap();
        let missed = (0..v.len()).filter(|&i| spoilt[i] && v[i].kept()).count();
        let lost = (0..v.len()).filter(|&i| !spoilt[i] && !v[i].kept()).count();
        (missed, lost)
    };
    let (missed, lost) = outcome(&OutlierConfig::local_motion());
    assert_eq!(missed, 0, "local motion kept {missed} of {n_spoilt} spoilt frames");
    assert!(lost * 200 <= frames.len(), "local motion lost {lost} of {} good frames", frames.len());
    // The paper's test keeps the flipped headings: it looks at positions only.
    let (missed_paper, lost_paper) = outcome(&OutlierConfig::paper());
    assert!(missed_paper > 0, "the window mean caught every spoilt frame");
    eprintln!(
        "ci-small mapping: {} posed frames, {n_spoilt} spoilt; local motion missed {missed}, lost {lost}; \
         window mean missed {missed_paper}, lost {lost_paper}",
        frames.len()
    );
}

//! Issue 12's throughput targets, each set against this run's own rows: met, or missed by
//! how much, with the measured sub-stages that take the time and where the profile is.
//!
//! The goals are the issue's. Every figure comes from the rows of the same run; a target whose
//! rows are missing (a backend not installed, OpenCV not found) or that needs a larger run
//! (the 5·10⁶-point map: `--map-points 5000000`) says so instead of a verdict.

use serde::Serialize;

use super::{BUDGET_MS, Key, Row};

/// The map size of the index and end-to-end targets: the 144 m² map.
pub const TARGET_MAP_POINTS: usize = 5_000_000;

/// A target's verdict.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum TargetStatus {
    /// The goal is met in this run.
    Met,
    /// The goal is missed in this run, by [`Target::factor`].
    Missed,
    /// Not measured in this run (the reason is in [`Target::where_time_goes`]).
    NotMeasured,
}

/// One of issue 12's targets.
#[derive(Clone, Debug, Serialize)]
pub struct Target {
    /// The item number.
    pub item: u32,
    /// What is measured.
    pub target: String,
    /// The goal, as the issue states it.
    pub goal: String,
    /// This run's figure (empty when not measured).
    pub measured: String,
    /// The verdict.
    pub status: TargetStatus,
    /// The measured cost over the goal's: above 1 the goal is missed by this factor.
    pub factor: Option<f64>,
    /// The measured stages that take the time, largest first, and the profile's document; or
    /// why the target was not measured.
    pub where_time_goes: String,
}

fn find<'a>(rows: &'a [Row], key: Key, backend: Option<&str>) -> Option<&'a Row> {
    rows.iter().find(|r| r.key == Some(key) && backend.is_none_or(|b| r.backend == b))
}

/// `parts` as "name 12.3 ms (45 %)", largest first, as shares of `total`.
fn shares(parts: &[(&str, f64)], total: f64) -> String {
    let mut parts: Vec<_> = parts.iter().filter(|(_, t)| t.is_finite()).collect();
    parts.sort_by(|a, b| b.1.total_cmp(&a.1));
    parts
        .iter()
        .map(|(name, t)| format!("{} {t:.2} ms ({:.0} %)", name.trim(), 100.0 * t / total))
        .collect::<Vec<_>>()
        .join(", ")
}

/// A cost target: `cost` (lower is better) against `goal`.
fn verdict(cost: f64, goal: f64) -> (TargetStatus, Option<f64>) {
    if !cost.is_finite() {
        return (TargetStatus::NotMeasured, None);
    }
    let factor = cost / goal;
    (if factor <= 1.0 { TargetStatus::Met } else { TargetStatus::Missed }, Some(factor))
}

/// A frames-per-second target of `row` (its backend named after `target`), against `goal_ms`
/// a frame.
fn rate(item: u32, target: &str, goal: &str, row: &Row, goal_ms: f64, where_time_goes: String) -> Target {
    let (status, factor) = verdict(row.ms_per_frame, goal_ms);
    Target {
        item,
        target: format!("{target} ({} here)", row.backend),
        goal: goal.to_owned(),
        measured: format!("{:.1} frames/s", row.frames_per_s),
        status,
        factor,
        where_time_goes,
    }
}

fn not_measured(item: u32, target: &str, goal: &str, why: String) -> Target {
    Target {
        item,
        target: target.to_owned(),
        goal: goal.to_owned(),
        measured: String::new(),
        status: TargetStatus::NotMeasured,
        factor: None,
        where_time_goes: why,
    }
}

/// Sets every target against `rows`, a run with a map of `map_points` points whose
/// multi-threaded rows (`koala synth`, map building) ran on `jobs` threads.
pub fn targets(rows: &[Row], map_points: usize, jobs: usize) -> Vec<Target> {
    let mut out = Vec::new();
    let ms_row = |key, backend| find(rows, key, backend).map(|r| r.ms_per_frame);

    // 1. The camera model on one core.
    let (target, goal) = ("camera model, full, one core", "≥ 150 frames/s");
    match find(rows, Key::Camera, None) {
        Some(camera) => {
            let stages: Vec<(&str, f64)> = rows
                .iter()
                .filter(|r| r.key == Some(Key::CameraStage))
                .map(|r| (r.stage.as_str(), r.ms_per_frame))
                .collect();
            let (status, factor) = verdict(camera.ms_per_frame, 1000.0 / 150.0);
            out.push(Target {
                item: 1,
                target: target.to_owned(),
                goal: goal.to_owned(),
                measured: format!("{:.1} frames/s", camera.frames_per_s),
                status,
                factor,
                where_time_goes: format!(
                    "{}; profile: docs/perf-camera.md",
                    shares(&stages, camera.ms_per_frame)
                ),
            });
        }
        None => out.push(not_measured(1, target, goal, "no camera row".to_owned())),
    }

    // 2. `koala synth` end to end on 2 cores.
    let (target, goal) = ("koala synth end to end, 2 cores", "≥ 250 frames/s");
    match find(rows, Key::Synth, None) {
        Some(synth) => {
            let core_ms = synth.ms_per_frame * jobs.max(1) as f64;
            let camera = ms_row(Key::Camera, None).unwrap_or(f64::NAN);
            let parts = [("the camera model", camera), ("encoding, writing and the rest", core_ms - camera)];
            let why = format!(
                "{core_ms:.1} ms of core time a frame: {}; profile: docs/perf-camera.md",
                shares(&parts, core_ms)
            );
            out.push(rate(2, target, goal, synth, 1000.0 / 250.0, why));
        }
        None => out.push(not_measured(2, target, goal, "koala synth did not run (see the notes)".to_owned())),
    }

    // 3. SEG-SIM-3 extraction on ONNX Runtime and on tract, one thread; and tract's goal on
    // the native backend, which runs the same graphs in its place when ONNX Runtime is absent.
    for (backend, goal_ms, note) in [
        ("onnxruntime", 8.0, ""),
        ("tract", 40.0, ""),
        ("native", 40.0, " (tract's goal; the default without ONNX Runtime)"),
    ] {
        let target = format!("seg-sim-3 extraction, {backend}, one thread{note}");
        let goal = format!("≤ {goal_ms:.0} ms a frame");
        match ms_row(Key::SegSim, Some(backend)) {
            Some(all) => {
                let parts = [
                    ("SEG network + argmax", ms_row(Key::SegNetwork, Some(backend)).unwrap_or(f64::NAN)),
                    ("SEG blobs", ms_row(Key::SegBlobs, Some(backend)).unwrap_or(f64::NAN)),
                    ("SIM-3 patches + network", ms_row(Key::SimNetwork, Some(backend)).unwrap_or(f64::NAN)),
                ];
                let (status, factor) = verdict(all, goal_ms);
                out.push(Target {
                    item: 3,
                    target,
                    goal,
                    measured: format!("{all:.2} ms"),
                    status,
                    factor,
                    where_time_goes: format!("{}; profile: docs/performance.md", shares(&parts, all)),
                });
            }
            None => out.push(not_measured(3, &target, &goal, format!("{backend} is not available here"))),
        }
    }

    // 4. The index: a frame's queries against the 144 m² map, compact (recall-tuned probes).
    let (target, goal) = ("kNN of a frame's ~40 queries, 5·10⁶-point map", "≤ 2 ms at recall@20 ≥ 0.95");
    match find(rows, Key::KnnCompact, None) {
        Some(knn) if map_points >= TARGET_MAP_POINTS => {
            let (status, factor) = verdict(knn.ms_per_frame, 2.0);
            out.push(Target {
                item: 4,
                target: target.to_owned(),
                goal: goal.to_owned(),
                measured: format!("{:.2} ms ({})", knn.ms_per_frame, knn.stage),
                status,
                factor,
                where_time_goes: "random descriptors here; recall and time on real SIM-3 descriptors: \
                                  `koala bench knn`, docs/compact-maps.md (the scan of the probed lists, \
                                  which grows with the map)"
                    .to_owned(),
            });
        }
        Some(knn) => out.push(not_measured(
            4,
            target,
            goal,
            format!(
                "this run's map has {map_points} points ({:.2} ms a frame); run with --map-points {TARGET_MAP_POINTS}",
                knn.ms_per_frame
            ),
        )),
        None => out.push(not_measured(4, target, goal, "no kNN row (see the notes)".to_owned())),
    }

    // 5. SIFT and CenSure + SIFT against OpenCV.
    for (key, target) in
        [(Key::Sift, "SIFT against OpenCV's"), (Key::CensureSift, "CenSure + SIFT against OpenCV's")]
    {
        let goal = "≤ 1.0× OpenCV's time";
        match find(rows, key, None).and_then(|r| r.opencv_ratio.map(|x| (r, x))) {
            Some((r, ratio)) => {
                let (status, factor) = verdict(ratio, 1.0);
                out.push(Target {
                    item: 5,
                    target: format!("{target}, one thread"),
                    goal: goal.to_owned(),
                    measured: format!("{ratio:.2}× ({:.2} ms)", r.ms_per_frame),
                    status,
                    factor,
                    where_time_goes: "profile: docs/performance.md".to_owned(),
                });
            }
            None => out.push(not_measured(5, target, goal, "OpenCV not measured (see the notes)".to_owned())),
        }
    }

    // 6. One frame end to end against the 144 m² map, and against SIFT-SIFT.
    let (target, goal) = ("localize one frame, seg-sim-3 on ONNX Runtime, 5·10⁶-point map", "≤ 16.7 ms");
    let seg = find(rows, Key::LocalizeSegSim, None);
    let sift = ms_row(Key::LocalizeSift, None);
    match seg {
        Some(e2e) if map_points >= TARGET_MAP_POINTS && e2e.backend == "onnxruntime" => {
            let parts = [
                ("extraction", ms_row(Key::SegSim, Some("onnxruntime")).unwrap_or(f64::NAN)),
                ("kNN", ms_row(Key::KnnCompact, None).unwrap_or(f64::NAN)),
                ("mode + RANSAC", ms_row(Key::Ransac, None).unwrap_or(f64::NAN)),
            ];
            let (status, factor) = verdict(e2e.ms_per_frame, BUDGET_MS);
            out.push(Target {
                item: 6,
                target: target.to_owned(),
                goal: goal.to_owned(),
                measured: format!("{:.2} ms", e2e.ms_per_frame),
                status,
                factor,
                where_time_goes: shares(&parts, e2e.ms_per_frame),
            });
        }
        Some(e2e) => out.push(not_measured(
            6,
            target,
            goal,
            format!(
                "{:.2} ms on {} against {map_points} points; the target needs ONNX Runtime and --map-points {TARGET_MAP_POINTS}",
                e2e.ms_per_frame, e2e.backend
            ),
        )),
        None => out.push(not_measured(6, target, goal, "no end-to-end row (see the notes)".to_owned())),
    }
    let (target, goal) = ("seg-sim-3 end to end over sift-sift's, same map size", "< 1× (the paper: 1.78×)");
    match (seg, sift) {
        (Some(seg), Some(sift)) => {
            let ratio = seg.ms_per_frame / sift;
            let (status, factor) = verdict(ratio, 1.0);
            let status =
                if status == TargetStatus::Met && ratio >= 1.0 { TargetStatus::Missed } else { status };
            out.push(Target {
                item: 6,
                target: target.to_owned(),
                goal: goal.to_owned(),
                measured: format!(
                    "{ratio:.2}× ({:.2} against {sift:.2} ms, {map_points} points)",
                    seg.ms_per_frame
                ),
                status,
                factor,
                where_time_goes: "the end-to-end rows above".to_owned(),
            });
        }
        _ => {
            out.push(not_measured(6, target, goal, "an end-to-end row is missing (see the notes)".to_owned()))
        }
    }

    // 7. Map building on 2 cores.
    let (target, goal) = ("map building, seg-sim-3, 2 cores", "≥ 100 frames/s");
    match find(rows, Key::Mapping, None) {
        Some(m) => {
            let why = "from frames rendered in memory, not streamed from the renderer on paper-4m2-s2; its \
                       sub-stages are the rows above";
            out.push(rate(7, target, goal, m, 10.0, why.to_owned()));
        }
        None => out.push(not_measured(7, target, goal, "map building did not run".to_owned())),
    }
    out
}

/// The targets as a Markdown table.
pub fn to_markdown(targets: &[Target]) -> String {
    let mut s = String::from(
        "\n## Issue 12's targets\n\n| # | target | goal | this run | verdict | where the time goes |\n|---:|---|---|---|---|---|\n",
    );
    for t in targets {
        let verdict = match (t.status, t.factor) {
            (TargetStatus::Met, _) => "**met**".to_owned(),
            (TargetStatus::Missed, Some(f)) => format!("missed, {f:.2}× the goal's cost"),
            (TargetStatus::Missed, None) => "missed".to_owned(),
            (TargetStatus::NotMeasured, _) => "not measured".to_owned(),
        };
        s.push_str(&format!(
            "| {} | {} | {} | {} | {verdict} | {} |\n",
            t.item, t.target, t.goal, t.measured, t.where_time_goes
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bench::row;

    fn rows() -> Vec<Row> {
        vec![
            row("camera", "1 thread", 40.0).key(Key::Camera),
            row("  exposure", "1 thread", 30.0).key(Key::CameraStage),
            row("  tiles", "1 thread", 10.0).key(Key::CameraStage),
            row("synth", "2 threads", 20.0).key(Key::Synth),
            row("seg", "onnxruntime", 6.0).key(Key::SegSim),
            row("seg", "tract", 60.0).key(Key::SegSim),
            row("knn", "-", 3.0).key(Key::KnnCompact),
            row("ransac", "-", 0.1).key(Key::Ransac),
            row("e2e", "onnxruntime", 9.1).key(Key::LocalizeSegSim),
            row("e2e sift", "-", 30.0).key(Key::LocalizeSift),
            row("map", "2 threads", 5.0).key(Key::Mapping),
        ]
    }

    fn get(t: &[Target], item: u32, target: &str) -> Target {
        t.iter().find(|x| x.item == item && x.target.contains(target)).cloned().expect(target)
    }

    #[test]
    fn verdicts_follow_the_rows() {
        let t = targets(&rows(), TARGET_MAP_POINTS, 2);
        let camera = get(&t, 1, "camera");
        assert_eq!(camera.status, TargetStatus::Missed);
        assert!((camera.factor.unwrap() - 6.0).abs() < 1e-9, "{camera:?}");
        // The largest stage comes first, with its share of the frame.
        assert!(camera.where_time_goes.starts_with("exposure 30.00 ms (75 %)"), "{}", camera.where_time_goes);
        let synth = get(&t, 2, "synth");
        assert_eq!(synth.status, TargetStatus::Missed);
        assert!(synth.where_time_goes.starts_with("40.0 ms of core time"), "{}", synth.where_time_goes);
        assert_eq!(get(&t, 3, "onnxruntime").status, TargetStatus::Met);
        assert_eq!(get(&t, 3, ", tract,").status, TargetStatus::Missed);
        assert_eq!(get(&t, 4, "kNN").status, TargetStatus::Missed);
        assert_eq!(get(&t, 6, "localize").status, TargetStatus::Met);
        assert_eq!(get(&t, 6, "over sift-sift").status, TargetStatus::Met);
        assert_eq!(get(&t, 7, "map building").status, TargetStatus::Met);
        // No OpenCV rows: not measured, never a verdict.
        assert_eq!(get(&t, 5, "SIFT against").status, TargetStatus::NotMeasured);
        let md = to_markdown(&t);
        assert!(md.contains("missed, 6.00× the goal's cost"), "{md}");
    }

    #[test]
    fn a_small_map_gives_no_verdict_on_the_map_targets() {
        let t = targets(&rows(), 100_000, 2);
        for (item, name) in [(4, "kNN"), (6, "localize")] {
            let x = get(&t, item, name);
            assert_eq!(x.status, TargetStatus::NotMeasured, "{x:?}");
            assert!(x.where_time_goes.contains("--map-points 5000000"), "{x:?}");
        }
    }

    #[test]
    fn missing_backends_are_named() {
        let rows: Vec<Row> = rows().into_iter().filter(|r| r.backend != "tract").collect();
        let t = targets(&rows, TARGET_MAP_POINTS, 2);
        let tract = get(&t, 3, ", tract,");
        assert_eq!(tract.status, TargetStatus::NotMeasured);
        assert!(tract.where_time_goes.contains("tract is not available"), "{tract:?}");
    }
}

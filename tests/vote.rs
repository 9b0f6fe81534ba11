//! `--filter vote` (pose voting, `[estimate] filter`) end to end: `koala run` and `koala
//! localize` on the same datasets give the same predictions, and both say which filter ran.

use std::path::Path;

use crate::util::{koala, koala_err, koala_ok, predictions_without_timing};

fn s(p: &Path) -> String {
    p.to_str().unwrap().to_owned()
}

#[test]
fn pose_voting_runs_the_same_from_run_and_localize_and_reports_say_so() {
    let dir = tempfile::tempdir().unwrap();
    let scenario = s(&Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/tiny-dense.toml"));
    let data = dir.path().join("data");
    koala_ok(&["synth", "--scenario", &scenario, "--out", &s(&data)]);
    let run = |filter: &str| {
        let out = dir.path().join(format!("run-{filter}"));
        let d = s(&data);
        let o = s(&out);
        let args = ["run", "--scenario", &scenario, "--data", &d, "--method", "sift-sift", "--out", &o];
        koala_ok(&[&args[..], &["--filter", filter]].concat());
        out
    };
    let (vote, mode) = (run("vote"), run("mode"));
    let report = |dir: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap()
    };
    assert_eq!(report(&vote)["filter"], "vote");
    assert!(report(&mode).get("filter").is_none(), "the paper's filter is the unnamed default");
    let md = std::fs::read_to_string(vote.join("report.md")).unwrap();
    assert!(md.contains("Matches filtered by `vote`"), "{md}");
    // The comparison table of several methods says it too.
    let reports: Vec<koala_scenarios::localization::Report> = [&vote, &mode]
        .iter()
        .map(|d| serde_json::from_str(&std::fs::read_to_string(d.join("report.json")).unwrap()).unwrap())
        .collect();
    let table = koala_scenarios::localization::Report::comparison_markdown(&reports);
    assert!(table.contains("Matches filtered by `vote`"), "{table}");
    assert!(
        !koala_scenarios::localization::Report::comparison_markdown(&reports[1..]).contains("filtered by")
    );
    let (v, m) = (
        predictions_without_timing(&vote.join("predictions.csv")),
        predictions_without_timing(&mode.join("predictions.csv")),
    );
    assert_ne!(v, m, "voting changed no prediction: the comparison is vacuous");
    assert!(v.iter().filter(|l| l.split(',').nth(3) == Some("1")).count() > 0, "voting localized nothing");

    // `koala localize` with the flag on the same map and datasets: the run's predictions.
    let pred = dir.path().join("pred.csv");
    let map = s(&vote.join("map.koalamap"));
    let eval = s(&data.join("eval.mcap"));
    let out = koala(&["localize", "--map", &map, "--dataset", &eval, "--filter", "vote", "--out", &s(&pred)]);
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && log.contains("matches filtered by `vote`"), "{log}");
    let from_run: Vec<String> = v.iter().filter(|l| l.starts_with("eval,")).cloned().collect();
    assert!(!from_run.is_empty());
    assert_eq!(predictions_without_timing(&pred), from_run);

    // A filter that does not exist is refused, naming the flag and the choices.
    let e =
        koala_err(&["localize", "--map", &map, "--dataset", &eval, "--filter", "median", "--out", &s(&pred)]);
    assert!(e.contains("--filter") && e.contains("vote"), "{e}");

    // The rolling-shutter refit runs on the same matches (the pose moves, the counts do not),
    // and a line time out of range is refused, naming the field.
    let refit = dir.path().join("refit.csv");
    let refit_out = s(&refit);
    let with_line = |line: &'static str| {
        [
            "localize",
            "--map",
            map.as_str(),
            "--dataset",
            eval.as_str(),
            "--rolling-shutter-line-s",
            line,
            "--out",
            refit_out.as_str(),
        ]
    };
    koala_ok(&with_line("9.45e-6"));
    let plain = dir.path().join("plain.csv");
    koala_ok(&["localize", "--map", &map, "--dataset", &eval, "--out", &s(&plain)]);
    // Columns run, index, t_s, predicted, x, y, yaw, keypoints, matches, inliers, failure.
    let counts = |p: &Path| -> Vec<String> {
        let keep = |(i, f): (usize, &str)| [3, 7, 8, 9, 10].contains(&i).then_some(f.to_owned());
        predictions_without_timing(p)
            .iter()
            .map(|l| l.split(',').enumerate().filter_map(keep).collect::<Vec<_>>().join(","))
            .collect()
    };
    assert_eq!(counts(&refit), counts(&plain));
    assert_ne!(
        predictions_without_timing(&refit),
        predictions_without_timing(&plain),
        "the refit moved no pose"
    );
    let e = koala_err(&with_line("0.01"));
    assert!(e.contains("rolling_shutter_line_s"), "{e}");
}

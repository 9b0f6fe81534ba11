//! `koala run`, `koala map`, `koala localize` and `koala eval` end to end.

use std::path::Path;

use crate::util::{
    blessing, golden_dir, koala, koala_err, koala_ok, predictions_without_timing, tiny_scenario,
};

fn report(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// The reviewed part of a report: rounded metrics per run, per area and overall.
fn rounded(report: &serde_json::Value) -> String {
    let mut s = String::new();
    let rows = report["runs"]
        .as_array()
        .unwrap()
        .iter()
        .chain(report["groups"].as_array().unwrap())
        .chain([&report["overall"]]);
    for r in rows {
        let m = &r["metrics"];
        let f = |v: &serde_json::Value, scale: f64, d: usize| {
            v.as_f64().map_or("-".to_owned(), |x| format!("{:.d$}", x * scale))
        };
        s += &format!(
            "{} frames={} tsr={}% psr={}% pos_err_mm={} ang_err_deg={}\n",
            r["name"].as_str().unwrap(),
            m["frames"],
            f(&m["tsr"], 100.0, 1),
            f(&m["psr"], 100.0, 1),
            f(&m["mean_position_error_m"], 1000.0, 1),
            f(&m["mean_angle_error_deg"], 1.0, 2),
        );
    }
    s
}

/// One line of [`rounded`]: its label, frame count and the four metrics (`None` for `-`).
fn parse_line(line: &str) -> (String, u64, [Option<f64>; 4]) {
    let mut fields = line.split(' ');
    let label = fields.next().unwrap().to_owned();
    let mut value = |key: &str| -> Option<f64> {
        let field = fields.next().unwrap_or_else(|| panic!("`{line}`: no {key}"));
        let text = field.strip_prefix(&format!("{key}=")).unwrap_or_else(|| panic!("`{line}`: {field}"));
        let text = text.trim_end_matches('%');
        (text != "-").then(|| text.parse::<f64>().unwrap_or_else(|e| panic!("`{line}`: {key}: {e}")))
    };
    let frames = value("frames").unwrap() as u64;
    (label, frames, [value("tsr"), value("psr"), value("pos_err_mm"), value("ang_err_deg")])
}

/// Runs `koala run --scenario ci-small --method <method>` and checks its report against
/// `golden/run-ci-small-<method>.txt`, every line (each run, each area, all) both ways: the
/// same labels and frame counts, and TSR, PSR, mean position and angle error within
/// `tolerance` (points, points, mm, degrees) of the golden. The golden TSR must exceed
/// `min_tsr`, so that it is a working localizer.
fn check_ci_small_run(method: &str, min_tsr: f64, tolerance: [f64; 4]) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    koala_ok(&["run", "--scenario", "ci-small", "--method", method, "--out", out.to_str().unwrap()]);
    for file in [
        "report.json",
        "report.md",
        "predictions.csv",
        "map.koalamap",
        "map-view.png",
        "map-view.svg",
        "trajectory-eval-a.png",
        "trajectory-eval-a.svg",
        "confidence.svg",
    ] {
        assert!(out.join(file).is_file(), "{file} missing");
    }
    let got = report(&out.join("report.json"));
    let text = rounded(&got);
    let golden = golden_dir().join(format!("run-ci-small-{method}.txt"));
    if blessing() {
        std::fs::write(&golden, &text).unwrap();
        return;
    }
    let want = std::fs::read_to_string(&golden)
        .unwrap_or_else(|e| panic!("{}: {e} (bless with KOALA_BLESS=1)", golden.display()));
    let context = format!("{method}: the report\n{text}\nagainst {}:\n{want}", golden.display());
    let (got_lines, want_lines): (Vec<_>, Vec<_>) =
        (text.lines().map(parse_line).collect(), want.lines().map(parse_line).collect());
    let labels = |lines: &[(String, u64, [Option<f64>; 4])]| -> Vec<(String, u64)> {
        lines.iter().map(|(l, n, _)| (l.clone(), *n)).collect()
    };
    assert_eq!(labels(&got_lines), labels(&want_lines), "{context}");
    const NAMES: [&str; 4] = ["tsr", "psr", "pos_err_mm", "ang_err_deg"];
    for ((label, _, got), (_, _, want)) in got_lines.iter().zip(&want_lines) {
        for k in 0..4 {
            let ok = match (got[k], want[k]) {
                (Some(g), Some(w)) => (g - w).abs() <= tolerance[k] + 1e-9,
                (g, w) => g == w,
            };
            assert!(
                ok,
                "{label} {}: {:?} against the golden's {:?}, tolerance {}\n{context}",
                NAMES[k], got[k], want[k], tolerance[k]
            );
        }
    }
    let all = want_lines.iter().find(|(l, _, _)| l == "all").expect("an `all` line");
    assert!(all.2[0].unwrap_or(0.0) > 100.0 * min_tsr, "{method}: golden TSR {:?}", all.2[0]);
}

#[test]
fn run_ci_small_sift_sift_matches_the_golden_report() {
    // Pure Rust with bit-identical SIMD copies: the same digits on every machine. With the
    // paper's k = 20 on a 0.25 m² map SIFT-SIFT localizes only about a tenth of the frames
    // (most of its poses are wrong places), as the paper's ordering has it; it must still
    // localize some.
    check_ci_small_run("sift-sift", 0.05, [0.0; 4]);
}

#[test]
fn run_ci_small_seg_sim_3_matches_the_golden_report() {
    // The shipped models (models/seg.onnx, models/sim-3.onnx), on ONNX Runtime when the
    // workspace .venv has it, else on koala's native backend. The backends' outputs differ in
    // the last bits, which may move a frame across the success thresholds: 2 points of TSR or
    // PSR (6 of a run's 301 frames), 0.2 mm, 0.1°, both ways.
    check_ci_small_run("seg-sim-3", 0.9, [2.0, 2.0, 0.2, 0.1]);
}

#[test]
fn run_several_methods_on_datasets_equals_each_method_alone_in_memory() {
    let dir = tempfile::tempdir().unwrap();
    let s = |p: &Path| p.to_str().unwrap().to_owned();
    let data = dir.path().join("data");
    let scenario = s(&Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/tiny-dense.toml"));
    koala_ok(&["synth", "--scenario", &scenario, "--out", &s(&data)]);
    let many = dir.path().join("many");
    let methods = ["sift-sift", "seg-sim-3", "seg-sift"];
    koala_ok(&[
        "run",
        "--scenario",
        &scenario,
        "--data",
        &s(&data),
        "--method",
        &methods.join(","),
        "--out",
        &s(&many),
    ]);
    let summary = std::fs::read_to_string(many.join("summary.md")).unwrap();
    let mut localized = 0;
    for m in methods {
        assert!(summary.contains(&format!("| {m} |")), "{summary}");
        let alone = dir.path().join(m);
        koala_ok(&["run", "--scenario", &scenario, "--method", m, "--out", &s(&alone)]);
        let (a, b) = (report(&alone.join("report.json")), report(&many.join(m).join("report.json")));
        assert_eq!(rounded(&a), rounded(&b), "{m}");
        assert_eq!(a["map"], b["map"], "{m}");
        let preds = predictions_without_timing(&alone.join("predictions.csv"));
        assert_eq!(preds, predictions_without_timing(&many.join(m).join("predictions.csv")), "{m}");
        localized += preds.iter().filter(|l| l.split(',').nth(3) == Some("1")).count();
        // The map of the shared pass is byte-identical to `koala map` with this method alone
        // on the same datasets (the in-memory run's recorded poses are not byte-identical to
        // the stored ones, so its map is compared through the predictions above).
        let single = dir.path().join(format!("{m}.koalamap"));
        koala_ok(&["map", "--dataset", &s(&data.join("map.mcap")), "--method", m, "--out", &s(&single)]);
        let same =
            std::fs::read(&single).unwrap() == std::fs::read(many.join(m).join("map.koalamap")).unwrap();
        assert!(same, "{m}: the shared pass built another map than `koala map`");
    }

    assert!(localized > 0, "no method localized a frame: the comparison is vacuous");

    // The estimation flags: IVF probing every list is exact search; a minimum inlier count
    // no frame reaches refuses every pose, naming the reason; a half-given IVF is refused.
    let map = s(&many.join("sift-sift").join("map.koalamap"));
    let eval = s(&data.join("eval.mcap"));
    let localize = |name: &str, extra: &[&str]| {
        let out = dir.path().join(name);
        let mut args = vec!["localize", "--map", &map, "--dataset", &eval, "--k", "1", "--out"];
        let out_s = s(&out);
        args.push(&out_s);
        args.extend_from_slice(extra);
        koala_ok(&args);
        predictions_without_timing(&out)
    };
    // `koala map` + `koala localize` on the datasets give exactly what `koala run` gave: with
    // no flags, localize takes the scenario's `[estimate]` (k = 1 here) that the datasets store.
    let stored = dir.path().join("stored.csv");
    koala_ok(&["localize", "--map", &map, "--dataset", &eval, "--out", &s(&stored)]);
    assert_eq!(
        predictions_without_timing(&stored),
        predictions_without_timing(&many.join("sift-sift").join("predictions.csv")),
        "koala localize must estimate as koala run does"
    );
    let exact = localize("exact.csv", &[]);
    assert!(exact.iter().any(|l| l.split(',').nth(3) == Some("1")), "{exact:?}");
    assert_eq!(exact, localize("ivf.csv", &["--nlist", "4", "--nprobe", "4"]));
    // i8 codes re-rank their candidates by the exact scores: the same answers here.
    assert_eq!(exact, localize("sq8.csv", &["--nlist", "4", "--nprobe", "4", "--codes", "i8"]));
    let strict = localize("strict.csv", &["--min-inliers", "100000"]);
    assert!(strict.iter().all(|l| l.split(',').nth(3) == Some("0")), "{strict:?}");
    assert!(strict.iter().any(|l| l.contains("too-few-inliers")), "{strict:?}");
    let err = koala_err(&["localize", "--map", &map, "--dataset", &eval, "--out", "x.csv", "--index", "ivf"]);
    assert!(err.contains("--nlist"), "{err}");

    // A compact map (`koala map compact`) localizes through the same command. With every list
    // probed only its i8 codes (re-ranked by their decoded scores) differ from exact search.
    let compact = s(&dir.path().join("compact.koalamap"));
    koala_ok(&["map", "compact", "--map", &map, "--out", &compact, "--nlist", "4", "--nprobe", "4"]);
    let compact_csv = s(&dir.path().join("compact.csv"));
    koala_ok(&["localize", "--map", &compact, "--dataset", &eval, "--k", "1", "--out", &compact_csv]);
    let localized = |rows: &[String]| rows.iter().filter(|l| l.split(',').nth(3) == Some("1")).count();
    let from_compact = predictions_without_timing(Path::new(&compact_csv));
    assert_eq!(from_compact.len(), exact.len());
    assert!(10 * localized(&from_compact) >= 9 * localized(&exact), "{from_compact:?}");
    let err = koala_err(&[
        "localize",
        "--map",
        &compact,
        "--dataset",
        &eval,
        "--out",
        "x.csv",
        "--nlist",
        "5",
        "--nprobe",
        "2",
    ]);
    assert!(err.contains("index.nlist") && err.contains("nlist 4"), "{err}");
    // The full map's readers name a compact map for what it is.
    let err =
        koala_err(&["map", "compact", "--map", &compact, "--out", &s(&dir.path().join("again.koalamap"))]);
    assert!(err.contains("compact map"), "{err}");

    // Datasets of another scenario, a missing run, a repeated or unknown method.
    let other = dir.path().join("other.toml");
    std::fs::write(&other, std::fs::read_to_string(&scenario).unwrap().replace("seed = 13", "seed = 14"))
        .unwrap();
    let err = koala_err(&["run", "--scenario", &s(&other), "--data", &s(&data), "--method", "sift-sift"]);
    assert!(err.contains("map.mcap") && err.contains("seed"), "{err}");
    std::fs::remove_file(data.join("eval.mcap")).unwrap();
    let err = koala_err(&["run", "--scenario", &scenario, "--data", &s(&data), "--method", "sift-sift"]);
    assert!(err.contains("eval") && err.contains("koala synth"), "{err}");
    let err = koala_err(&["run", "--scenario", &scenario, "--method", "sift-sift,sift-sift"]);
    assert!(err.contains("twice"), "{err}");
    let err = koala_err(&["run", "--scenario", &scenario, "--method", "sift-sift,orb"]);
    assert!(err.contains("orb"), "{err}");
}

#[test]
fn map_localize_eval_on_datasets_and_bad_inputs() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    let scenario = tiny_scenario();
    koala_ok(&["synth", "--scenario", scenario.to_str().unwrap(), "--out", data.to_str().unwrap()]);
    let map = dir.path().join("tiny.koalamap");
    let m0 = data.join("map-0.mcap");
    let m1 = data.join("map-1.mcap");
    let eval = data.join("eval.mcap");
    let s = |p: &Path| p.to_str().unwrap().to_owned();
    // Every 18th frame: one frame of each mapping run, and a cluster needs 4 frames.
    let out = koala(&[
        "map",
        "--dataset",
        &s(&m0),
        &s(&m1),
        "--method",
        "censure-sift",
        "--frame-step",
        "18",
        "--out",
        &s(&map),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // A map without clusters: written, but with a warning (issue 14, item 9).
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("warning:") && stderr.contains("the map has no clusters"), "{stderr}");
    let preds = dir.path().join("predictions.csv");
    koala_ok(&["localize", "--map", &s(&map), "--dataset", &s(&eval), "--out", &s(&preds)]);
    let text = std::fs::read_to_string(&preds).unwrap();
    assert_eq!(text.lines().count(), 1 + 6, "{text}");
    let json: serde_json::Value = serde_json::from_str(&koala_ok(&[
        "--json",
        "eval",
        "--predictions",
        &s(&preds),
        "--dataset",
        &s(&eval),
        "--method",
        "sift-sift",
    ]))
    .unwrap();
    assert_eq!(json["overall"]["metrics"]["frames"], 6);
    assert_eq!(json["method"], "sift-sift", "--method names the report");

    // An output onto an input is refused before anything is written (it used to turn the
    // 2.3 MB MCAP into a 629-byte CSV), for every command that writes one.
    let before = std::fs::read(&eval).unwrap();
    let map_before = std::fs::read(&map).unwrap();
    let (map_s, eval_s, m0_s, preds_s) = (s(&map), s(&eval), s(&m0), s(&preds));
    let refused: [&[&str]; 4] = [
        &["localize", "--map", &map_s, "--dataset", &eval_s, "--out", &eval_s],
        &["localize", "--map", &map_s, "--dataset", &eval_s, "--out", &map_s],
        &["map", "--dataset", &m0_s, "--method", "censure-sift", "--out", &m0_s],
        &["eval", "--predictions", &preds_s, "--dataset", &eval_s, "--out", &preds_s],
    ];
    for args in refused {
        let err = koala_err(args);
        assert!(err.contains("--out is the input"), "{args:?}: {err}");
    }
    assert_eq!(std::fs::read(&eval).unwrap(), before);
    assert_eq!(std::fs::read(&map).unwrap(), map_before);
    assert_eq!(std::fs::read_to_string(&preds).unwrap(), text);

    // A dataset given twice would count its frames twice (eval used to report 12 of 6).
    let err = koala_err(&["eval", "--predictions", &preds_s, "--dataset", &eval_s, &eval_s]);
    assert!(err.contains("twice") && err.contains("eval.mcap"), "{err}");

    // Sizes are bounded before anything is allocated (k = 10⁸ used to abort asking for 44.8 GB,
    // --jobs 100000 to hang), and a frame step of 0 is refused instead of read as 1.
    let k_csv = s(&dir.path().join("k.csv"));
    let err =
        koala_err(&["localize", "--map", &map_s, "--dataset", &eval_s, "--out", &k_csv, "--k", "100000000"]);
    assert!(err.contains("`k`") && err.contains("1000"), "{err}");
    let f_map = s(&dir.path().join("f.koalamap"));
    let err = koala_err(&[
        "map",
        "--dataset",
        &m0_s,
        "--method",
        "censure-sift",
        "--frame-step",
        "0",
        "--out",
        &f_map,
    ]);
    assert!(err.contains("--frame-step") && err.contains("at least 1"), "{err}");
    let j_out = s(&dir.path().join("j"));
    let err =
        koala_err(&["synth", "--scenario", scenario.to_str().unwrap(), "--out", &j_out, "--jobs", "100000"]);
    assert!(err.contains("--jobs") && err.contains("1024"), "{err}");

    // A corrupt map.
    let mut bytes = std::fs::read(&map).unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 0x55;
    let bad = dir.path().join("bad.koalamap");
    std::fs::write(&bad, &bytes).unwrap();
    let err = koala_err(&["localize", "--map", &s(&bad), "--dataset", &s(&eval), "--out", &s(&preds)]);
    assert!(err.contains("bad.koalamap"), "{err}");

    // A map built with another method.
    let err = koala_err(&[
        "localize",
        "--map",
        &s(&map),
        "--method",
        "sift-sift",
        "--dataset",
        &s(&eval),
        "--out",
        &s(&preds),
    ]);
    assert!(err.contains("tiny.koalamap") && err.contains("censure-sift"), "{err}");

    // A dataset without poses: an imported folder with frames only.
    let folder = dir.path().join("folder");
    koala_ok(&[
        "synth",
        "--scenario",
        scenario.to_str().unwrap(),
        "--out",
        folder.to_str().unwrap(),
        "--format",
        "folder",
        "--runs",
        "eval",
    ]);
    let run = folder.join("eval");
    for f in ["poses.csv", "poses_tum.txt", "exact.csv", "exact_tum.txt", "meta.json"] {
        let _ = std::fs::remove_file(run.join(f));
    }
    let err = koala_err(&[
        "map",
        "--dataset",
        &s(&run),
        "--method",
        "sift-sift",
        "--out",
        &s(&dir.path().join("x.koalamap")),
    ]);
    assert!(err.contains("eval") && err.contains("pose"), "{err}");

    // An unknown method.
    let err = koala_err(&["map", "--dataset", &s(&m0), "--method", "sift-surf", "--out", &s(&map)]);
    assert!(err.contains("sift-surf") && err.contains("censure-sift"), "{err}");
}

#[test]
fn methods_lists_every_method_and_its_missing_models() {
    let dir = tempfile::tempdir().unwrap();
    let s = |p: &std::path::Path| p.to_str().unwrap().to_owned();
    let list = |models: &str| -> Vec<serde_json::Value> {
        serde_json::from_str(&koala_ok(&["--json", "methods", "--models", models])).unwrap()
    };
    // An empty folder: every learned method misses exactly its files, seg.onnx first.
    let empty = list(&s(dir.path()));
    let names: Vec<&str> = empty.iter().map(|r| r["method"].as_str().unwrap()).collect();
    assert!(names.starts_with(&["sift-sift", "censure-sift"]), "{names:?}");
    assert!(names.contains(&"seg-sim-3") && names.contains(&"seg-sim-3-rgb-learned-rotation"), "{names:?}");
    for r in &empty {
        assert_eq!(r["missing"], r["models"], "{r}");
        let learned = !matches!(r["method"].as_str(), Some("sift-sift" | "censure-sift"));
        assert_eq!(
            r["models"].as_array().unwrap().first().map(|f| f == "seg.onnx").unwrap_or(false),
            learned,
            "{r}"
        );
    }
    // The shipped folder: every method is ready.
    let shipped = list(&s(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models")));
    assert_eq!(shipped.len(), empty.len());
    for r in &shipped {
        assert_eq!(r["missing"], serde_json::json!([]), "{r}");
        assert_eq!(r["invalid"], serde_json::json!([]), "{r}");
    }
    // A corrupt file, and a SIM model under SEG's name, are there but not ready.
    let bad = dir.path().join("bad");
    std::fs::create_dir_all(&bad).unwrap();
    let models = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
    std::fs::write(bad.join("seg.onnx"), b"not a model").unwrap();
    std::fs::copy(models.join("sim-1.onnx"), bad.join("sim-2.onnx")).unwrap();
    let rows = list(&s(&bad));
    let row = |m: &str| rows.iter().find(|r| r["method"] == m).unwrap().clone();
    let seg = row("seg-sift");
    assert_eq!(seg["invalid"][0]["file"], "seg.onnx", "{seg}");
    assert!(seg["invalid"][0]["reason"].as_str().unwrap().contains("not an ONNX model"), "{seg}");
    let sim2 = &row("seg-sim-2")["invalid"];
    assert!(
        sim2.as_array().unwrap().iter().any(|i| i["file"] == "sim-2.onnx"
            && i["reason"].as_str().unwrap().contains("named `sim-1`, expected a sim model named `sim-2`")),
        "{sim2}"
    );
    let text = koala_ok(&["methods", "--models", &s(&bad)]);
    assert!(text.lines().any(|l| l.starts_with("seg-sift ") && l.contains("invalid model")), "{text}");
    // The table's columns stay aligned with the longest name.
    let text = koala_ok(&["methods", "--models", &s(dir.path())]);
    let starts: Vec<usize> =
        text.lines().skip(1).map(|l| l.find(" -").or_else(|| l.find(" seg.onnx")).unwrap()).collect();
    assert!(starts.windows(2).all(|w| w[0] == w[1]), "{text}");
}

/// An error's cause is said once: koala's errors name their source in their own text, and
/// the CLI leaves out a cause the message already holds.
#[test]
fn an_error_says_its_cause_once() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.mcap");
    let map = dir.path().join("m.koalamap");
    // The operating system's own words for a missing file.
    let not_found = std::fs::metadata(&missing).unwrap_err().to_string();
    let not_found = not_found.split(" (os error").next().unwrap();
    for (args, named) in [
        (
            vec![
                "map",
                "--method",
                "sift-sift",
                "--dataset",
                missing.to_str().unwrap(),
                "--out",
                map.to_str().unwrap(),
            ],
            "missing.mcap",
        ),
        (
            vec!["eval", "--predictions", map.to_str().unwrap(), "--dataset", missing.to_str().unwrap()],
            "m.koalamap",
        ),
    ] {
        let err = koala_err(&args);
        assert_eq!(err.matches(not_found).count(), 1, "{err}");
        assert!(err.contains(named), "{err}");
    }
}

/// A report with its timing fields (`*_ms`) taken out: what must not depend on a resume.
fn without_timing(mut v: serde_json::Value) -> serde_json::Value {
    match &mut v {
        serde_json::Value::Object(m) => {
            m.retain(|k, _| !k.ends_with("_ms"));
            for x in m.values_mut() {
                *x = without_timing(x.take());
            }
        }
        serde_json::Value::Array(a) => a.iter_mut().for_each(|x| *x = without_timing(x.take())),
        _ => {}
    }
    v
}

/// Fault injection: `koala run` killed with SIGKILL at several points, then run again with the
/// same command, goes on from its checkpoints (it says so) and ends with the same map bytes,
/// predictions and report as an uninterrupted run. Checkpoints of another key are refused
/// until `--fresh`, and none are left once the reports are written.
#[test]
fn a_killed_run_resumes_from_its_checkpoints_to_the_uninterrupted_results() {
    use std::process::{Command, Stdio};
    use std::time::Instant;
    let dir = tempfile::tempdir().unwrap();
    let scenario = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/tiny-resume.toml");
    let args = |out: &Path| -> Vec<String> {
        let s = |p: &Path| p.to_str().unwrap().to_owned();
        ["run", "--scenario", &s(&scenario), "--method", "sift-sift", "--jobs", "1", "--out", &s(out)]
            .map(str::to_owned)
            .to_vec()
    };
    let run = |out: &Path, extra: &[&str]| -> std::process::Output {
        let mut a = args(out);
        a.extend(extra.iter().map(|s| s.to_string()));
        let a: Vec<&str> = a.iter().map(String::as_str).collect();
        koala(&a)
    };
    let results = |out: &Path| {
        (
            std::fs::read(out.join("map.koalamap")).unwrap(),
            predictions_without_timing(&out.join("predictions.csv")),
            without_timing(report(&out.join("report.json"))),
        )
    };
    let clean = dir.path().join("clean");
    let clock = Instant::now();
    let out = run(&clean, &[]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let took = clock.elapsed();
    let want = results(&clean);
    assert!(want.1.iter().any(|l| l.split(',').nth(3) == Some("1")), "nothing localized: vacuous");
    assert!(!clean.join("checkpoints").exists(), "checkpoints are removed once the reports are written");

    let (mut landed, mut resumed) = (0, 0);
    for (i, fraction) in [0.3, 0.55, 0.8].into_iter().enumerate() {
        let out = dir.path().join(format!("killed-{i}"));
        let mut child = Command::new(env!("CARGO_BIN_EXE_koala"))
            .args(args(&out))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(took.mul_f64(fraction));
        landed += usize::from(child.try_wait().unwrap().is_none());
        let _ = child.kill();
        child.wait().unwrap();
        if i == 0 && out.join("checkpoints/key.json").exists() {
            // Another key is refused, naming what differs, and --fresh starts over.
            let e = run(&out, &["--k", "2"]);
            let stderr = String::from_utf8_lossy(&e.stderr);
            assert!(
                !e.status.success() && stderr.contains("estimate.k") && stderr.contains("--fresh"),
                "{stderr}"
            );
        }
        let again = run(&out, &[]);
        let stderr = String::from_utf8_lossy(&again.stderr);
        assert!(again.status.success(), "{stderr}");
        resumed += usize::from(stderr.contains("resumed from its checkpoint"));
        assert!(results(&out) == want, "killed after {fraction} of the run, then resumed: other results");
        assert!(!out.join("checkpoints").exists());
    }
    assert!(landed > 0 && resumed > 0, "kills that landed: {landed}, reruns that resumed: {resumed}");
    let out = dir.path().join("fresh");
    std::fs::create_dir_all(out.join("checkpoints")).unwrap();
    std::fs::write(out.join("checkpoints/key.json"), "{}").unwrap();
    assert!(!run(&out, &[]).status.success(), "a foreign checkpoint key is refused");
    let fresh = run(&out, &["--fresh"]);
    assert!(fresh.status.success(), "{}", String::from_utf8_lossy(&fresh.stderr));
    assert!(results(&out) == want);
}

/// `koala map --shard i/N` then `koala map merge` builds the unsharded map's bytes for N = 1, 2
/// and 3 (one shard then holds no dataset); a rerun shard keeps its finished parts, a lost part
/// is rebuilt by rerunning its shard alone, and a merge with a part missing or foreign is refused.
#[test]
fn sharded_maps_merge_to_the_unsharded_bytes() {
    let dir = tempfile::tempdir().unwrap();
    let s = |p: &Path| p.to_str().unwrap().to_owned();
    let data = dir.path().join("data");
    let scenario = s(&Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/tiny-resume.toml"));
    koala_ok(&["synth", "--scenario", &scenario, "--out", &s(&data), "--runs", "map-0,map-1"]);
    let datasets = [s(&data.join("map-0.mcap")), s(&data.join("map-1.mcap"))];
    let map = |extra: &[&str]| {
        let mut a = vec!["map", "--method", "sift-sift", "--frame-step", "3", "--dataset"];
        a.extend(datasets.iter().map(String::as_str));
        a.extend_from_slice(extra);
        koala_ok(&a);
    };
    let whole = dir.path().join("whole.koalamap");
    map(&["--out", &s(&whole)]);
    let want = std::fs::read(&whole).unwrap();
    assert!(want.len() > 1000, "a map with clusters");
    for n in 1..=3 {
        let parts = dir.path().join(format!("parts-{n}"));
        for i in 0..n {
            map(&["--shard", &format!("{i}/{n}"), "--out", &s(&parts)]);
        }
        let merged = dir.path().join(format!("merged-{n}.koalamap"));
        koala_ok(&["map", "merge", "--parts", &s(&parts), "--out", &s(&merged)]);
        assert!(std::fs::read(&merged).unwrap() == want, "{n} shards merged to another map");
    }
    // A lost part: the merge names it; its shard alone rebuilds it, keeping nothing else.
    let parts = dir.path().join("parts-2");
    std::fs::remove_file(parts.join("run-00001.koalapart")).unwrap();
    let merged = s(&dir.path().join("again.koalamap"));
    let e = koala_err(&["map", "merge", "--parts", &s(&parts), "--out", &merged]);
    assert!(e.contains("datasets 1 of 2 are missing"), "{e}");
    map(&["--shard", "0/2", "--out", &s(&parts)]);
    map(&["--shard", "1/2", "--out", &s(&parts)]);
    koala_ok(&["map", "merge", "--parts", &s(&parts), "--out", &merged]);
    assert!(std::fs::read(&merged).unwrap() == want);
    // A part of another sharded map (another frame step) is refused by its shard and the merge.
    let other = s(&dir.path().join("other"));
    let mut a = vec!["map", "--method", "sift-sift", "--shard", "0/1", "--out", &other, "--dataset"];
    a.extend(datasets.iter().map(String::as_str));
    koala_ok(&a);
    std::fs::copy(Path::new(&other).join("run-00001.koalapart"), parts.join("run-00001.koalapart")).unwrap();
    let e = koala_err(&["map", "merge", "--parts", &s(&parts), "--out", &merged]);
    assert!(e.contains("run-00001.koalapart") && e.contains("refused"), "{e}");
    a.extend_from_slice(&["--frame-step", "2"]);
    let e = koala_err(&a);
    assert!(e.contains("refused"), "{e}");
}

/// An output inside an input folder (a folder dataset, a map's parts) is refused before any
/// work, naming the input, and nothing is written there.
#[test]
fn an_output_inside_an_input_folder_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let s = |p: &Path| p.to_str().unwrap().to_owned();
    let data = dir.path().join("eval");
    std::fs::create_dir_all(&data).unwrap();
    let inside = data.join("predictions.csv");
    let map = dir.path().join("m.koalamap");
    let e = koala_err(&["localize", "--map", &s(&map), "--dataset", &s(&data), "--out", &s(&inside)]);
    assert!(e.contains("lies inside the input") && e.contains("eval"), "{e}");
    let e = koala_err(&["map", "--dataset", &s(&data), "--shard", "0/2", "--out", &s(&data.join("parts"))]);
    assert!(e.contains("lies inside the input"), "{e}");
    let e = koala_err(&["map", "merge", "--parts", &s(&data), "--out", &s(&data.join("m.koalamap"))]);
    assert!(e.contains("lies inside the input"), "{e}");
    assert_eq!(std::fs::read_dir(&data).unwrap().count(), 0, "nothing is written inside the input");
}

//! `koala chart`: the paper's Figure 8 from reports already written (the study's committed
//! evaluation reports here, so nothing is rendered).

use std::path::Path;

use crate::util::{koala_err, koala_ok};

#[test]
fn chart_draws_named_reports_in_order_with_areas_ascending_and_refuses_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let s = |p: &Path| p.to_str().unwrap().to_owned();
    let study = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/experiments/paper-36m2-seg");
    let (sim, sift) = (s(&study.join("eval-seg-sim-3.json")), s(&study.join("eval-seg-sift.json")));
    let tsr = |path: &str, area: &str| -> f64 {
        let report: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
        let groups = report["groups"].as_array().unwrap();
        let group = groups.iter().find(|g| g["name"] == area).unwrap();
        group["metrics"]["tsr"].as_f64().unwrap()
    };
    let out = dir.path().join("fig8.svg");
    let table =
        koala_ok(&["chart", "--out", &s(&out), "--title", "T <1>", &format!("SEG-SIM-3={sim}"), &sift]);
    let svg = std::fs::read_to_string(&out).unwrap();
    assert!(svg.starts_with("<svg ") && svg.contains(">T &lt;1&gt;</text>"), "{svg}");
    // A bar per report and area, in the order given, each with its report's TSR.
    let bars: Vec<&str> = svg.lines().filter_map(|l| l.split("<title>").nth(1)).collect();
    let want = [("SEG-SIM-3", &sim, "4m2"), ("eval-seg-sift", &sift, "4m2"), ("SEG-SIM-3", &sim, "36m2")];
    for (bar, (name, path, area)) in bars.iter().zip(want) {
        let expect = format!("{name} {area}: {:.1} %</title>", 100.0 * tsr(path, area));
        assert!(bar.starts_with(&expect), "{bar} against {expect}");
    }
    assert_eq!(bars.len(), 4, "{svg}");
    // The table beside it, the same as printed, areas from the smallest up.
    assert_eq!(std::fs::read_to_string(out.with_extension("md")).unwrap(), table);
    assert!(table.starts_with("# T <1>\n"), "{table}");
    assert!(table.contains("| TSR 4m2 | PSR 4m2 | TSR 36m2 |"), "{table}");
    let row = table.lines().find(|l| l.starts_with("| eval-seg-sift |")).expect("a row per report");
    assert!(row.contains(&format!("| {:.1} % |", 100.0 * tsr(&sift, "36m2"))), "{row}");

    // Several reports in one file take their own names; a name for them is refused, as are
    // two reports of one name, a file that is not a report, and one that is not there.
    let both = dir.path().join("both.json");
    let reports: Vec<serde_json::Value> = [&sim, &sift]
        .iter()
        .map(|p| serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap())
        .collect();
    std::fs::write(&both, serde_json::to_string(&reports).unwrap()).unwrap();
    let chart = s(&dir.path().join("c.svg"));
    let err = koala_err(&["chart", "--out", &chart, &format!("x={}", s(&both))]);
    assert!(err.contains("both.json") && err.contains("holds 2"), "{err}");
    let err = koala_err(&["chart", "--out", &chart, &s(&both)]);
    assert!(err.contains("two reports are both named `both`"), "{err}");
    let err = koala_err(&["chart", "--out", &chart, &format!("a={sim}"), &format!("a={sift}")]);
    assert!(err.contains("both named `a`"), "{err}");
    let readme = s(&Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md"));
    let err = koala_err(&["chart", "--out", &chart, &readme]);
    assert!(err.contains("README.md") && err.contains("not JSON"), "{err}");
    let partial = dir.path().join("partial.json");
    std::fs::write(&partial, r#"{"scenario": "x", "method": "m"}"#).unwrap();
    let err = koala_err(&["chart", "--out", &chart, &s(&partial)]);
    assert!(err.contains("partial.json") && err.contains("missing field `runs`"), "{err}");
    let err = koala_err(&["chart", "--out", &chart, &s(&dir.path().join("gone.json"))]);
    assert!(err.contains("gone.json"), "{err}");
    assert!(!Path::new(&chart).exists(), "a refused chart writes nothing");
}

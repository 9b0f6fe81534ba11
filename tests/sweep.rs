//! `koala sweep` end to end: a table, JSON and a plot from the command line, and clear errors.

use crate::util::{koala_err, koala_ok, tiny_scenario};

#[test]
fn a_sweep_from_the_command_line_writes_its_table_and_plot() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("sweep");
    let scenario = tiny_scenario();
    let args = [
        "sweep",
        "--scenario",
        scenario.to_str().unwrap(),
        "--set",
        "evaluation.path.speed_m_s=0.2,0.6",
        "--method",
        "sift-sift",
        "--out",
        out.to_str().unwrap(),
    ];
    let table = koala_ok(&args);
    assert!(table.contains("| 0.2 |") && table.contains("| 0.6 |"), "{table}");
    for f in ["sweep.md", "sweep.json", "sweep.png", "sweep.svg", "values/000.json", "values/001.json"] {
        assert!(out.join(f).is_file(), "{f}");
    }
    let err = koala_err(&["sweep", "--scenario", scenario.to_str().unwrap(), "--sweep", "sped"]);
    assert!(err.contains("`sped`") && err.contains("speed"), "{err}");
    let err =
        koala_err(&["sweep", "--scenario", scenario.to_str().unwrap(), "--set", "camera.timing.exposur_s=1"]);
    assert!(err.contains("camera.timing.exposur_s"), "{err}");
}

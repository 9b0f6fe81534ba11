//! `koala scenario list|show|runs` and scenario validation errors.

use crate::util::{koala_err, koala_ok, tiny_scenario};

#[test]
fn list_names_every_builtin() {
    let out = koala_ok(&["scenario", "list"]);
    for name in ["ci-small", "paper-4m2", "paper-36m2", "paper-144m2", "hall-10000m2", "train-small"] {
        assert!(out.lines().any(|l| l.starts_with(name)), "`{name}` missing from:\n{out}");
    }
    let json: serde_json::Value = serde_json::from_str(&koala_ok(&["--json", "scenario", "list"])).unwrap();
    let paper144 = json.as_array().unwrap().iter().find(|v| v["name"] == "paper-144m2").unwrap();
    // The paper's 144 m² floor: 36 mapping cells of 2×2 m and 12 evaluation runs.
    assert_eq!(paper144["mapping_runs"], 36);
    assert_eq!(paper144["evaluation_runs"], 12);
}

#[test]
fn show_prints_resolved_toml_that_loads_back_identically() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["ci-small", "paper-36m2"] {
        let shown = koala_ok(&["scenario", "show", name]);
        // Fully resolved: defaults of nested tables are printed.
        for table in ["[camera.geometry]", "[camera.sensor]", "[camera.effects]", "[mocap]"] {
            assert!(shown.contains(table), "{table} missing:\n{shown}");
        }
        assert!(shown.contains("lane_spacing_m"), "{shown}");
        let file = dir.path().join(format!("{name}.toml"));
        std::fs::write(&file, &shown).unwrap();
        let again = koala_ok(&["scenario", "show", file.to_str().unwrap()]);
        assert_eq!(shown, again, "resolved TOML of {name} does not round-trip");
    }
}

fn write(dir: &tempfile::TempDir, name: &str, text: &str) -> String {
    let path = dir.path().join(name);
    std::fs::write(&path, text).unwrap();
    path.to_string_lossy().into_owned()
}

#[test]
fn bad_scenarios_are_refused_naming_file_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let base = std::fs::read_to_string(crate::util::tiny_scenario()).unwrap();

    // An unknown field.
    let f = write(&dir, "unknown.toml", &base.replace("labels = true", "labels = true\nlabelz = 3"));
    let err = koala_err(&["scenario", "show", &f]);
    assert!(err.contains("unknown.toml") && err.contains("labelz"), "{err}");

    // A wrong type.
    let f = write(&dir, "type.toml", &base.replace("seed = 7", "seed = \"seven\""));
    let err = koala_err(&["scenario", "show", &f]);
    assert!(err.contains("type.toml") && err.contains("seed"), "{err}");

    // Out of range, in a nested simulator table.
    let f = write(&dir, "range.toml", &format!("{base}\n[floor]\ncoloured_fraction = 1.5\n"));
    let err = koala_err(&["scenario", "show", &f]);
    assert!(err.contains("range.toml") && err.contains("floor.coloured_fraction"), "{err}");

    // Out of range, in a run.
    let f = write(&dir, "run.toml", &base.replace("frame_stride = 12", "frame_stride = 0"));
    let err = koala_err(&["synth", "--scenario", &f, "--out", dir.path().to_str().unwrap()]);
    assert!(err.contains("run.toml") && err.contains("evaluation[0].frame_stride"), "{err}");

    // A trajectory field, prefixed with its run.
    let f =
        write(&dir, "speed.toml", &base.replace("duration_s = 1.0", "duration_s = 1.0, speed_m_s = -1.0"));
    let err = koala_err(&["scenario", "show", &f]);
    assert!(err.contains("speed.toml") && err.contains("evaluation[0].path.speed_m_s"), "{err}");

    // The size bounds, at their edges: an image side above 8192 px (it would ask for
    // gigabytes a frame) and an evaluation run longer than 10^5 s.
    let f = write(&dir, "wide.toml", &format!("{base}\n[camera.geometry]\nwidth_px = 8194\n"));
    let err = koala_err(&["scenario", "show", &f]);
    assert!(
        err.contains("wide.toml") && err.contains("camera.geometry.width_px") && err.contains("8192"),
        "{err}"
    );
    let f = write(&dir, "edge.toml", &format!("{base}\n[camera.geometry]\nwidth_px = 8192\n"));
    koala_ok(&["scenario", "show", &f]);
    let f = write(&dir, "long.toml", &base.replace("duration_s = 1.0", "duration_s = 100001.0"));
    let err = koala_err(&["scenario", "show", &f]);
    assert!(err.contains("long.toml") && err.contains("evaluation[0].path.duration_s"), "{err}");

    // Binary garbage: named as not UTF-8, with the offset and line of the first bad byte.
    let garbage = dir.path().join("garbage.toml");
    std::fs::write(&garbage, b"name = \"x\"\nseed = 7\n\x89PNG\r\n\x1a\n\x00\xff").unwrap();
    let err = koala_err(&["scenario", "show", garbage.to_str().unwrap()]);
    assert!(err.contains("garbage.toml") && err.contains("offset 20") && err.contains("line 3"), "{err}");

    // Neither a built-in nor a file.
    let err = koala_err(&["scenario", "show", "no-such-scenario"]);
    assert!(err.contains("no-such-scenario") && err.contains("ci-small"), "{err}");
}

/// `koala scenario runs` lists the runs in the scenario's order, by kind, and finds their
/// datasets across several folders, naming a run found in none.
#[test]
fn scenario_runs_lists_runs_and_finds_their_datasets() {
    let s = tiny_scenario();
    let s = s.to_str().unwrap();
    let all = koala_ok(&["scenario", "runs", s]);
    let mapping = koala_ok(&["scenario", "runs", s, "--kind", "mapping"]);
    let evaluation = koala_ok(&["scenario", "runs", s, "--kind", "evaluation"]);
    assert_eq!(evaluation, "eval\n");
    assert!(mapping.lines().count() >= 2 && mapping.lines().all(|l| l.starts_with("map")), "{mapping}");
    assert_eq!(all, format!("{mapping}{evaluation}"));
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a"), dir.path().join("b"));
    std::fs::create_dir_all(&a).unwrap();
    std::fs::create_dir_all(b.join("eval")).unwrap();
    let first = mapping.lines().next().unwrap();
    std::fs::write(a.join(format!("{first}.mcap")), b"").unwrap();
    let (a, b) = (a.to_str().unwrap(), b.to_str().unwrap());
    let found = koala_ok(&["scenario", "runs", s, "--kind", "evaluation", "--data", a, "--data", b]);
    assert_eq!(found.trim(), format!("{b}/eval"));
    let e = koala_err(&["scenario", "runs", s, "--kind", "mapping", "--data", a, "--data", b]);
    let second = mapping.lines().nth(1).unwrap();
    assert!(e.contains(&format!("no dataset of run `{second}`")), "{e}");
}

use super::*;

fn tiny() -> Scenario {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/data/tiny.toml");
    crate::load(path.to_str().unwrap()).unwrap()
}

#[test]
fn sets_parse_as_toml_values_and_bad_ones_are_named() {
    let a = SweepAxis::parse("evaluation.path.speed_m_s=0.1, 0.2,1").unwrap();
    assert_eq!(a.field, "evaluation.path.speed_m_s");
    assert_eq!(a.values, [toml::Value::Float(0.1), toml::Value::Float(0.2), toml::Value::Integer(1)]);
    assert!(a.evaluation_only());
    let b = SweepAxis::parse("estimate.filter=vote,\"mode\"").unwrap();
    assert_eq!(b.values, [toml::Value::String("vote".into()), toml::Value::String("mode".into())]);
    assert!(!b.evaluation_only());
    let c = SweepAxis::parse("floor.colour_weights=[1.0, 1, 1,1],[3.0,1.0,0.5,0.5]").unwrap();
    assert_eq!(c.values.len(), 2, "an array's commas do not split values");
    assert_eq!(c.values[1], toml::Value::try_from([3.0, 1.0, 0.5, 0.5]).unwrap());
    let d = SweepAxis::parse("dataset.image=\"a,b\",png").unwrap();
    assert_eq!(d.values, [toml::Value::String("a,b".into()), toml::Value::String("png".into())]);
    for bad in ["speed", "=1,2", "a..b=1", "a.b=1,,2"] {
        let e = SweepAxis::parse(bad).unwrap_err().to_string();
        assert!(e.contains("--set"), "{bad}: {e}");
    }
}

#[test]
fn a_field_is_set_in_every_run_and_checked() {
    let s = tiny();
    let fast = set_field(&s, "evaluation.path.speed_m_s", &toml::Value::Float(0.5)).unwrap();
    assert!(fast.evaluation.iter().all(|e| e.path.speed_m_s == 0.5));
    assert_eq!(fast.mapping, s.mapping);
    let dark = set_field(&s, "camera.leds.failed", &toml::Value::Integer(3)).unwrap();
    assert_eq!(dark.camera.leds.failed, 3);
    for (field, value, says) in [
        ("evaluation.path.sped_m_s", toml::Value::Float(0.5), "unknown field"),
        ("evaluation.route.speed_m_s", toml::Value::Float(0.5), "no such field"),
        ("camera.leds", toml::Value::Integer(1), "is a table"),
        ("camera.leds.failed", toml::Value::Integer(13), "camera.leds.failed"),
        ("camera.leds.count.x", toml::Value::Integer(1), "inside a value"),
    ] {
        let e = set_field(&s, field, &value).unwrap_err().to_string();
        assert!(e.contains(field) && e.contains(says), "{field}: {e}");
    }
}

/// A sweep of `s` over `axes` with no methods and the default map options.
fn spec_of<'a>(s: &'a Scenario, axes: &'a [SweepAxis]) -> SweepSpec<'a> {
    static OPTIONS: std::sync::OnceLock<MapOptions> = std::sync::OnceLock::new();
    SweepSpec {
        scenario: s,
        axes,
        methods: &[],
        options: OPTIONS.get_or_init(MapOptions::default),
        estimate: &s.estimate,
    }
}

#[test]
fn every_builtin_sweep_sets_real_fields() {
    let s = crate::load("ci-small").unwrap();
    for b in BUILTIN_SWEEPS {
        let (_, axes) = builtin_sweep(b.name).unwrap();
        let spec = spec_of(&s, &axes);
        for i in 0..spec.len().unwrap() {
            spec.scenario_at(i).unwrap_or_else(|e| panic!("{}: {e}", b.name));
        }
    }
    assert!(builtin_sweep("speed").unwrap().1[0].evaluation_only());
    assert!(!builtin_sweep("mocap-noise").unwrap().1[0].evaluation_only());
}

/// The named speed sweep drives the same path at each value's pace: with the path's limits
/// left as they were, ci-small's 0.5 m box capped every cruise speed near 0.1 m/s.
#[test]
fn the_speed_sweep_really_drives_at_each_speed() {
    let s = crate::load("ci-small").unwrap();
    let (_, axes) = builtin_sweep("speed").unwrap();
    let spec = spec_of(&s, &axes);
    let median_speed = |i: usize| {
        let sc = spec.scenario_at(i).unwrap();
        let plan = sc.runs().unwrap().into_iter().find(|p| p.name == "eval-a").unwrap();
        let crate::scenario::RunPath::Evaluation(path) = plan.path else {
            panic!("eval-a is an evaluation run")
        };
        let traj = koala_synth::Trajectory::evaluation(
            &path,
            koala_synth::rng::derive_seed(plan.seed, "trajectory", &[]),
        )
        .unwrap();
        let mut v: Vec<f64> = traj.frame_times(60.0, 1).iter().map(|&t| traj.speed_at(t)).collect();
        v.sort_by(f64::total_cmp);
        (v[v.len() / 2], traj.path_length_m())
    };
    let (slow, slow_len) = median_speed(0);
    let (paper, paper_len) = median_speed(2);
    let (fast, _) = median_speed(9);
    assert!(fast > 2.5 * paper && paper > 2.5 * slow, "median speeds {slow} / {paper} / {fast} m/s");
    // Three times the pace covers about three times the path in the run's 10 s (a little more:
    // the slower run's start and stop ramps take longer).
    assert!((2.5..4.5).contains(&(paper_len / slow_len)), "{slow_len} / {paper_len} m");
}

#[test]
fn a_sweep_reuses_its_map_writes_its_table_and_resumes() {
    let s = tiny();
    let axes = [SweepAxis::parse("evaluation.path.speed_m_s=0.2,0.6").unwrap()];
    let spec = SweepSpec {
        scenario: &s,
        axes: &axes,
        methods: &[Method::SiftSift],
        options: &MapOptions::default(),
        estimate: &s.estimate,
    };
    let dir = tempfile::tempdir().unwrap();
    let (result, files) = run_sweep(&spec, dir.path(), &|_| {}).unwrap();
    assert!(result.map_reused);
    assert_eq!(result.points.len(), 2);
    assert_eq!(result.points.iter().map(|p| p.x).collect::<Vec<_>>(), [Some(0.2), Some(0.6)]);
    assert!(result.points.iter().all(|p| p.frames > 0 && p.method == "sift-sift"));
    for name in ["sweep.json", "sweep.md", "sweep.png", "sweep.svg"] {
        assert!(files.contains(&dir.path().join(name)), "{name}: {files:?}");
    }
    let md = std::fs::read_to_string(dir.path().join("sweep.md")).unwrap();
    assert!(md.contains("| 0.2 |") && md.contains("sift-sift TSR"), "{md}");
    // Run again: every value is read back, the same result.
    let stored = std::fs::read(dir.path().join("values/000.json")).unwrap();
    let (again, _) = run_sweep(&spec, dir.path(), &|_| {}).unwrap();
    assert_eq!(again, result);
    assert_eq!(std::fs::read(dir.path().join("values/000.json")).unwrap(), stored);
    // Another sweep into the same folder does not reuse those values.
    let other = [SweepAxis::parse("evaluation.path.speed_m_s=0.3,0.6").unwrap()];
    let (third, _) = run_sweep(&SweepSpec { axes: &other, ..spec }, dir.path(), &|_| {}).unwrap();
    assert_eq!(third.points[0].values, ["0.3"]);
    assert_eq!(third.points[1], result.points[1]);
}

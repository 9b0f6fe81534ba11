//! ROS 2 bags end to end: `koala synth --format ros2` writes bags that map and localize exactly
//! as koala's Foxglove MCAP of the same runs; the reference readers decode every channel; and a
//! bag written by rosbags' own writer, as a robot would record one, maps and localizes.

use std::path::{Path, PathBuf};

use crate::util::{koala_ok, predictions_without_timing, tiny_scenario};

fn s(p: &Path) -> String {
    p.to_str().unwrap().to_owned()
}

/// The runs of the tiny scenario in `format`, written into `dir`.
fn synth(dir: &Path, format: &str) -> (Vec<String>, String) {
    koala_ok(&["synth", "--scenario", &s(&tiny_scenario()), "--out", &s(dir), "--format", format]);
    (vec![s(&dir.join("map-0.mcap")), s(&dir.join("map-1.mcap"))], s(&dir.join("eval.mcap")))
}

/// `koala map` of `maps`, then `koala localize` of `eval`: the map's bytes and the predictions.
fn map_and_localize(dir: &Path, name: &str, maps: &[String], eval: &str) -> (Vec<u8>, PathBuf) {
    let map = dir.join(format!("{name}.koalamap"));
    let pred = dir.join(format!("{name}.csv"));
    koala_ok(
        &[&["map", "--out", &s(&map), "--dataset"][..], &maps.iter().map(String::as_str).collect::<Vec<_>>()]
            .concat(),
    );
    koala_ok(&["localize", "--map", &s(&map), "--dataset", eval, "--out", &s(&pred)]);
    (std::fs::read(&map).unwrap(), pred)
}

#[test]
fn koala_bags_map_and_localize_as_its_mcap_files() {
    let dir = tempfile::tempdir().unwrap();
    let (fox_maps, fox_eval) = synth(&dir.path().join("mcap"), "mcap");
    let (bag_maps, bag_eval) = synth(&dir.path().join("ros2"), "ros2");
    let (fox_map, fox_pred) = map_and_localize(dir.path(), "fox", &fox_maps, &fox_eval);
    let (bag_map, bag_pred) = map_and_localize(dir.path(), "bag", &bag_maps, &bag_eval);
    assert!(bag_map == fox_map, "the map from the ROS 2 bags differs from the MCAP files' map");
    let pred = predictions_without_timing(&bag_pred);
    assert!(pred.len() > 3, "{pred:?}");
    assert_eq!(pred, predictions_without_timing(&fox_pred));
    assert_ne!(std::fs::read(&bag_eval).unwrap(), std::fs::read(&fox_eval).unwrap());
}

fn reference_python() -> String {
    let default = Path::new(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python");
    let python = std::env::var("KOALA_PYREF").unwrap_or_else(|_| default.to_string_lossy().into_owned());
    assert!(Path::new(&python).exists(), "no reference Python at {python} (set KOALA_PYREF)");
    python
}

fn python(args: &[&str]) -> String {
    let out = std::process::Command::new(reference_python()).args(args).output().unwrap();
    let text = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "python {args:?}:\n{text}");
    text
}

#[test]
#[ignore = "needs the reference Python readers (scripts/requirements.txt: rosbags, mcap-ros2-support) at $KOALA_PYREF; CI runs it with --ignored"]
fn reference_readers_decode_koala_bags_and_a_rosbags_bag_maps_and_localizes() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let dir = tempfile::tempdir().unwrap();
    let (fox_maps, fox_eval) = synth(&dir.path().join("mcap"), "mcap");
    let (bag_maps, bag_eval) = synth(&dir.path().join("ros2"), "ros2");
    // rosbags and mcap-ros2-support decode every channel, and the bag holds the MCAP's run.
    let check = s(&root.join("scripts/check_ros2.py"));
    for (bag, fox) in bag_maps.iter().zip(&fox_maps).chain([(&bag_eval, &fox_eval)]) {
        let out = python(&[&check, bag, fox]);
        assert!(out.contains("ok,"), "{out}");
    }

    // Bags as a robot records them, written by rosbags from the MCAP runs.
    let robot = dir.path().join("robot");
    python(&[&s(&root.join("scripts/make_ros2_bag.py")), &s(&robot), &fox_maps[0], &fox_maps[1], &fox_eval]);
    let bag = |name: &str| s(&robot.join(name).join(format!("{name}.mcap")));
    let (fox_map, fox_pred) = map_and_localize(dir.path(), "fox", &fox_maps, &fox_eval);
    let (robot_map, robot_pred) =
        map_and_localize(dir.path(), "robot", &[bag("map-0"), bag("map-1")], &bag("eval"));
    // Same images, the same recorded poses and mocap at the same times: the same map.
    assert!(robot_map == fox_map, "the map from rosbags' bags differs from the MCAP files' map");
    // Frames are numbered in the bag's order, so RANSAC draws differently; what it is fed is
    // the same: keypoints and matches per frame.
    let counts = |p: &Path| -> Vec<(String, String)> {
        predictions_without_timing(p)
            .iter()
            .map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                (f[7].to_owned(), f[8].to_owned())
            })
            .collect()
    };
    assert_eq!(counts(&robot_pred), counts(&fox_pred));
    // Evaluation reads the bag's ground truth.
    let report = dir.path().join("robot-eval.json");
    koala_ok(&["eval", "--predictions", &s(&robot_pred), "--dataset", &bag("eval"), "--out", &s(&report)]);
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(json["overall"]["metrics"]["frames"], counts(&robot_pred).len(), "{json}");
}

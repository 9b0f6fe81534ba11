"""Frames from Python equal the CLI's, byte for byte: a still frame against `koala render`,
a run's frames against the files `koala synth` wrote, decoded here by Pillow and numpy."""

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

import koala
from conftest import TINY


def png(path):
    return np.asarray(Image.open(path))


def test_render_equals_koala_render(cli, tmp_path):
    out = tmp_path / "still.png"
    cli("render", "--scenario", TINY, "--pose", "0.03,0.02,30", "--frame", "5", "--out", out)
    frame = koala.Scenario(TINY).render(0.03, 0.02, math.radians(30.0), frame=5, labels=False)
    assert frame.classes is None and frame.ids is None
    assert frame.rgb.shape == (480, 632, 3) and frame.rgb.dtype == np.uint8
    assert np.array_equal(frame.rgb, png(out))
    other = koala.Scenario(TINY).render(0.03, 0.02, math.radians(30.0), frame=6, labels=False)
    assert not np.array_equal(frame.rgb, other.rgb), "the frame index selects the noise stream"


def test_run_frames_equal_koala_synth_bytes(cli, tiny_raw):
    scenario_path, base = tiny_raw
    out = base / "data"
    cli("synth", "--scenario", scenario_path, "--out", out, "--runs", "eval")
    run = out / "eval"
    rows = [line.split(",") for line in (run / "frames.csv").read_text().splitlines()[1:]]
    frames = list(koala.Scenario(scenario_path).frames("eval"))
    assert len(frames) == len(rows) > 5
    for frame, (index, t_s, file) in zip(frames, rows):
        assert frame.index == int(index)
        assert abs(frame.t_s - float(t_s)) < 1e-9
        assert file.endswith(".rgb")
        raw = (run / file).read_bytes()
        assert frame.rgb.tobytes() == raw, f"frame {index}: RGB bytes differ from {file}"
        assert np.array_equal(frame.classes, png(run / "labels" / "class" / f"{int(index):06}.png"))
        local = png(run / "labels" / "id" / f"{int(index):06}.png").astype(np.int64)
        table = json.loads((run / "labels" / "id" / f"{int(index):06}.json").read_text())
        ids = np.array([int(i) for i in table["ids"]], dtype=np.uint64)
        assert np.array_equal(frame.ids, ids[local])
        assert frame.recorded is not None


def test_dataset_reads_what_was_rendered(tiny_mcap):
    rendered = list(koala.Scenario(TINY).frames("eval"))
    data = koala.Dataset(tiny_mcap / "eval.mcap")
    assert data.format == "mcap" and len(data) == len(rendered)
    assert data.meta["run_name"] == "eval"
    read = list(data)
    assert len(read) == len(rendered)
    for a, b in zip(rendered, read):
        assert a.index == b.index and abs(a.t_s - b.t_s) < 1e-9, "MCAP stores times in whole ns"
        assert np.array_equal(a.rgb, b.rgb)
        assert np.array_equal(a.classes, b.classes) and np.array_equal(a.ids, b.ids)
        assert np.allclose(a.pose, b.pose, rtol=0, atol=1e-12)
        assert np.allclose(a.recorded, b.recorded, rtol=0, atol=1e-12)
    poses = data.poses()
    assert poses["exact"].shape == (len(read), 3)
    assert np.array_equal(poses["index"], [f.index for f in read])
    mocap = data.mocap()
    assert mocap.shape[1] == 4 and len(mocap) > len(read)


def test_reading_a_damaged_dataset_names_the_file(tiny_mcap, tmp_path):
    broken = tmp_path / "broken.mcap"
    data = (tiny_mcap / "eval.mcap").read_bytes()
    broken.write_bytes(data[: len(data) // 2])
    with pytest.raises(koala.KoalaError, match="broken.mcap"):
        koala.Dataset(broken)


def test_a_pose_off_the_floor_names_the_coordinate():
    with pytest.raises(koala.KoalaError, match="x_m"):
        koala.Scenario(TINY).render(float("nan"), 0.0, 0.0)
    with pytest.raises(koala.KoalaError, match="y_m"):
        koala.Scenario(TINY).render(0.0, 2e6, 0.0)


def test_a_ros2_bag_from_python_reads_back(tmp_path):
    scenario = koala.Scenario(TINY)
    written = scenario.synthesize(tmp_path, runs=["eval"], format="ros2")
    assert [w["name"] for w in written] == ["eval"] and not written[0]["skipped"]
    data = koala.Dataset(written[0]["path"])
    assert data.format == "ros2"
    first = next(iter(data))
    assert np.array_equal(first.rgb, next(iter(scenario.frames("eval"))).rgb)
    again = scenario.synthesize(tmp_path, runs=["eval"], format="ros2")
    assert again[0]["skipped"], "a complete run is kept, as `koala synth` keeps it"


def test_native_simd_off_runs_the_baseline_loops_to_the_same_bytes(tmp_path):
    script = (
        "import math, sys, koala\n"
        f"frame = koala.Scenario({str(TINY)!r}).render(0.03, 0.02, math.radians(30.0), frame=5, labels=False)\n"
        "sys.stdout.write(koala.native_simd())\n"
        "open(sys.argv[1], 'wb').write(frame.rgb.tobytes())\n"
    )
    out = {}
    for setting in ("on", "off"):
        env = dict(os.environ, KOALA_NATIVE_SIMD=setting)
        path = tmp_path / f"{setting}.rgb"
        done = subprocess.run([sys.executable, "-c", script, str(path)], env=env, capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        out[setting] = (done.stdout.strip(), path.read_bytes())
    assert out["off"][0] == "baseline"
    assert out["on"][0] in ("avx2", "baseline")
    assert out["on"][1] == out["off"][1]

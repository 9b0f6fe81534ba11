"""Map, localize and eval from Python give the CLI's results: the same map bytes, the same
predictions CSV and the same report."""

import json

import pytest

import koala
from conftest import TINY


def test_map_localize_eval_equal_the_cli(cli, tiny_mcap, tmp_path):
    mapping, evaluation = sorted(tiny_mcap.glob("map-*.mcap")), tiny_mcap / "eval.mcap"
    assert len(mapping) == 2
    datasets = [a for m in mapping for a in ("--dataset", m)]
    cli("map", *datasets, "--method", "sift-sift", "--out", tmp_path / "cli.koalamap")
    cli("localize", "--map", tmp_path / "cli.koalamap", "--dataset", evaluation, "--out", tmp_path / "cli.csv")
    cli("eval", "--predictions", tmp_path / "cli.csv", "--dataset", evaluation, "--out", tmp_path / "cli.json")

    m = koala.build_map(mapping, "sift-sift")
    assert m.method == "sift-sift" and len(m) > 0
    assert m.keypoints().shape == (len(m), 4)
    m.save(tmp_path / "py.koalamap")
    assert (tmp_path / "py.koalamap").read_bytes() == (tmp_path / "cli.koalamap").read_bytes()

    localizer = koala.Localizer(m, datasets=[evaluation])
    assert localizer.estimate["k"] == koala.Scenario(TINY).get("estimate.k")
    predictions = localizer.localize(evaluation)
    predictions.save(tmp_path / "py.csv")
    strip = lambda p: [line.split(",")[:11] for line in p.read_text().splitlines()]  # noqa: E731
    # The columns past the eleventh are timings, which differ between runs.
    assert strip(tmp_path / "py.csv") == strip(tmp_path / "cli.csv")
    arrays = predictions.arrays()
    assert arrays["pose"].shape == (len(predictions), 3)

    report = koala.evaluate(predictions, evaluation)
    expected = json.loads((tmp_path / "cli.json").read_text())
    assert report["overall"]["metrics"] == expected["overall"]["metrics"]
    assert [r["metrics"] for r in report["runs"]] == [r["metrics"] for r in expected["runs"]]

    # The same map from its file, and an estimate override that is checked.
    again = koala.Localizer(tmp_path / "py.koalamap", estimate={"k": 5})
    assert again.estimate["k"] == 5
    with pytest.raises(koala.KoalaError, match="k"):
        koala.Localizer(m, estimate={"k": 0})


def test_run_in_memory_gives_a_report():
    reports = koala.Scenario(TINY).run(["sift-sift"])
    assert len(reports) == 1
    overall = reports[0]["overall"]["metrics"]
    assert overall["frames"] > 0
    assert 0.0 <= overall["tsr"] <= overall["psr"] <= 1.0

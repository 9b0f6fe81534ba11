"""Shared fixtures: the koala CLI (to compare against) and small datasets it wrote."""

import os
import pathlib
import subprocess

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]
TINY = REPO / "tests" / "data" / "tiny.toml"


def koala_bin() -> pathlib.Path:
    """The CLI binary: $KOALA_BIN, else the workspace's dev build (cargo build first)."""
    if os.environ.get("KOALA_BIN"):
        return pathlib.Path(os.environ["KOALA_BIN"])
    target = pathlib.Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    return target / "debug" / "koala"


@pytest.fixture(scope="session")
def cli():
    """Runs the koala CLI; fails (never skips) when it has not been built."""
    exe = koala_bin()
    assert exe.is_file(), f"{exe}: build the CLI first (`cargo build`), or set KOALA_BIN"

    def run(*args):
        done = subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True, cwd=REPO)
        assert done.returncode == 0, f"koala {' '.join(map(str, args))}: {done.stderr}"
        return done

    return run


@pytest.fixture(scope="session")
def tiny_raw(tmp_path_factory):
    """tests/data/tiny.toml as a scenario whose datasets are folders of raw rgb8 frames with
    labels, and the folder the CLI synthesised into (every run)."""
    base = tmp_path_factory.mktemp("tiny-raw")
    text = TINY.read_text().replace("[dataset]\nlabels = true", '[dataset]\nlabels = true\nformat = "folder"\nimage = "raw"')
    assert 'image = "raw"' in text
    scenario = base / "tiny-raw.toml"
    scenario.write_text(text)
    return scenario, base


@pytest.fixture(scope="session")
def tiny_mcap(tmp_path_factory, cli):
    """The CLI's MCAP datasets of tests/data/tiny.toml (mapping and evaluation runs)."""
    out = tmp_path_factory.mktemp("tiny-mcap")
    cli("synth", "--scenario", TINY, "--out", out)
    return out

"""The dataset-loop example runs as shipped."""

import importlib.util
import pathlib

from conftest import TINY

EXAMPLE = pathlib.Path(__file__).resolve().parents[1] / "examples" / "dataset_loop.py"


def test_dataset_loop_example(tmp_path):
    spec = importlib.util.spec_from_file_location("dataset_loop", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert module.main(str(TINY), str(tmp_path)) > 0

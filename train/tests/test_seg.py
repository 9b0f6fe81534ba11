"""SEG: training on tiny synthetic frames, export, ONNX Runtime against JAX, the CLI."""

import json

import jax
import numpy as np
import pytest

from koala_train.augment import PAPER_MAX_SHEAR, PAPER_MAX_TRANSLATE, seg_image_tensor
from koala_train.check import compare, session
from koala_train.cli import build_parser, main
from koala_train.data import SEG_CLASSES, load_seg
from koala_train.errors import UserError
from koala_train.export import load_model, seg_model
from koala_train.models import init_seg, seg_forward
from koala_train.ops import JaxOps
from koala_train.train_seg import SegConfig, train_seg

CFG = SegConfig(steps=40, batch=4, crop=32, lr=3e-3, eval_every=20, patience=5, seed=3)


@pytest.fixture(scope="module")
def trained(seg_dir):
    return train_seg(load_seg(seg_dir), CFG)


def test_loss_falls(trained):
    losses = trained.train_losses
    assert len(losses) == CFG.steps
    assert np.mean(losses[-5:]) < 0.8 * np.mean(losses[:5])
    assert trained.best_step in (20, 40)
    assert [c["step"] for c in trained.curve] == [20, 40]
    assert set(trained.best_metrics["iou"]) == set(SEG_CLASSES)


def test_training_is_deterministic(seg_dir, trained):
    again = train_seg(load_seg(seg_dir), CFG)
    assert again.train_losses == trained.train_losses
    for k, v in trained.params.items():
        assert np.array_equal(np.asarray(v), np.asarray(again.params[k])), k


def test_onnx_matches_jax(trained, tmp_path):
    path = tmp_path / "seg.onnx"
    path.write_bytes(seg_model(trained.params, "seg", {"steps": 40}).SerializeToString())
    sess = session(path)
    forward = jax.jit(lambda p, x: seg_forward(JaxOps(), p, x))
    rng = np.random.default_rng(0)
    # the training size and the frame size koala feeds: H and W are symbolic
    for h, w in ((64, 80), (480, 632)):
        x = seg_image_tensor(rng.integers(0, 256, size=(h, w, 3), dtype=np.uint8))
        want = np.asarray(forward(trained.params, x))
        got = sess.run(["logits"], {"image": x})[0]
        assert got.shape == (1, 5, h, w)
        assert np.max(np.abs(want - got)) < 1e-5


def test_metadata_and_io(trained, tmp_path):
    model = seg_model(trained.params, "seg", {"steps": 40})
    meta = {p.key: p.value for p in model.metadata_props}
    assert meta["koala.format"] == "1"
    assert meta["koala.kind"] == "seg"
    assert meta["koala.name"] == "seg"
    assert meta["koala.classes"] == "black,red,green,blue,white"
    assert json.loads(meta["koala.training"]) == {"steps": 40}
    assert model.opset_import[0].version == 17
    (inp,) = model.graph.input
    (out,) = model.graph.output
    assert inp.name == "image" and out.name == "logits"
    dims = [d.dim_value or d.dim_param for d in inp.type.tensor_type.shape.dim]
    assert dims == [1, 3, "H", "W"]
    ops = {n.op_type for n in model.graph.node}
    assert ops <= {"Conv", "Relu", "MaxPool", "Resize", "ConvTranspose", "Add"}


def test_layouts_agree():
    params = init_seg(jax.random.PRNGKey(0))
    x = np.random.default_rng(1).random((2, 3, 32, 48), dtype=np.float32)
    a = np.asarray(jax.jit(lambda p, x: seg_forward(JaxOps("NHWC"), p, x))(params, x))
    b = np.asarray(jax.jit(lambda p, x: seg_forward(JaxOps("NCHW"), p, x))(params, x))
    assert a.shape == (2, 5, 32, 48)
    np.testing.assert_allclose(a, b, atol=1e-5)


def test_cli_trains_exports_and_checks(seg_dir, tmp_path, capsys):
    out, report = tmp_path / "seg.onnx", tmp_path / "seg.json"
    argv = [
        "seg",
        "--data",
        str(seg_dir),
        "--out",
        str(out),
        "--report",
        str(report),
        "--steps",
        "6",
        "--batch",
        "2",
        "--crop",
        "32",
        "--eval-every",
        "3",
        "--seed",
        "5",
        "--quiet",
    ]
    assert main(argv) == 0
    rep = json.loads(report.read_text())
    for key in (
        "command",
        "data_meta",
        "seed",
        "steps_run",
        "best_step",
        "best_val_loss",
        "curve",
        "wall_s",
        "backend",
        "onnx",
        "val_pixel_accuracy",
        "val_iou",
        "step_time_s",
    ):
        assert key in rep, key
    assert rep["data_meta"]["scenario"] == "synthetic"
    assert rep["steps_run"] == 6 and len(rep["curve"]) == 2
    assert set(rep["val_iou"]) == set(SEG_CLASSES)
    assert rep["backend"] in ("cpu", "gpu", "cuda")
    import hashlib

    assert rep["onnx"]["sha256"] == hashlib.sha256(out.read_bytes()).hexdigest()
    _, meta, _ = load_model(out)
    training = json.loads(meta["koala.training"])
    assert training["seed"] == 5 and training["steps_run"] == 6 and training["scenario"] == "synthetic"
    assert training["config"]["augment"] == "basic" and training["augment"]["mode"] == "basic"
    assert rep["config"]["augment"] == "basic" and rep["augment"]["mode"] == "basic"
    assert not list(tmp_path.glob(".*.tmp")), "temporary files left behind"

    first = out.read_bytes()
    assert main(argv) == 0
    assert out.read_bytes() == first, "same command and seed, different model bytes"

    assert compare(out, seg_dir)["max_abs_diff"] < 1e-5
    capsys.readouterr()
    assert main(["check", "--onnx", str(out), "--data", str(seg_dir)]) == 0
    assert "max abs diff" in capsys.readouterr().out


def test_crop_larger_than_images(seg_dir, tmp_path, capsys):
    argv = [
        "seg",
        "--data",
        str(seg_dir),
        "--out",
        str(tmp_path / "m.onnx"),
        "--report",
        str(tmp_path / "r.json"),
        "--crop",
        "128",
        "--quiet",
    ]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "--crop 128" in err and "images.npy" in err and "Traceback" not in err
    assert not (tmp_path / "m.onnx").exists()


def _tiny_argv(seg_dir, tmp_path, *extra):
    return [
        "seg",
        "--data",
        str(seg_dir),
        "--out",
        str(tmp_path / "seg.onnx"),
        "--report",
        str(tmp_path / "seg.json"),
        "--steps",
        "2",
        "--batch",
        "2",
        "--crop",
        "32",
        "--eval-every",
        "2",
        "--quiet",
        *extra,
    ]


def test_cli_augment_paper(seg_dir, tmp_path):
    assert build_parser().parse_args(_tiny_argv(seg_dir, tmp_path)).augment == "basic"
    argv = _tiny_argv(seg_dir, tmp_path, "--augment", "paper")
    assert build_parser().parse_args(argv).augment == "paper"
    assert main(argv) == 0
    rep = json.loads((tmp_path / "seg.json").read_text())
    assert rep["config"]["augment"] == "paper"
    assert rep["augment"]["mode"] == "paper" and rep["augment"]["max_shear"] == PAPER_MAX_SHEAR
    assert rep["augment"]["max_translate"] == PAPER_MAX_TRANSLATE
    _, meta, _ = load_model(tmp_path / "seg.onnx")
    training = json.loads(meta["koala.training"])
    assert training["config"]["augment"] == "paper" and training["augment"] == rep["augment"]
    assert "--augment paper" in training["command"]


def test_cli_augment_bad_value(seg_dir, tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(_tiny_argv(seg_dir, tmp_path, "--augment", "rotate"))
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "--augment" in err and "invalid choice" in err and "'rotate'" in err
    assert not (tmp_path / "seg.onnx").exists()


def test_train_seg_refuses_unknown_augment(seg_dir):
    with pytest.raises(UserError, match="--augment rotate"):
        train_seg(load_seg(seg_dir), SegConfig(steps=1, crop=32, augment="rotate"))

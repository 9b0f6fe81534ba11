"""The command line: `python -m koala_train {seg,sim,check} ...`."""

from __future__ import annotations

import argparse
import dataclasses
import platform
import shlex
import sys
import time
from pathlib import Path

from . import __version__
from .errors import UserError

EXIT_USER_ERROR = 2


def _positive_int(text: str) -> int:
    value = int(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"{text}: must be a positive integer")
    return value


def _positive_float(text: str) -> float:
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"{text}: must be a positive number")
    return value


def _common(p: argparse.ArgumentParser, steps: int, eval_every: int, patience: int, lr: float) -> None:
    p.add_argument("--data", required=True, type=Path, help="dataset folder (meta.json, train/, val/)")
    p.add_argument("--out", required=True, type=Path, help="ONNX file to write (atomically)")
    p.add_argument("--report", required=True, type=Path, help="training report JSON to write")
    p.add_argument(
        "--steps", type=_positive_int, default=steps, help=f"most optimiser steps (default {steps})"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of everything random (default 0)")
    p.add_argument("--lr", type=_positive_float, default=lr, help=f"Adam learning rate (default {lr:g})")
    p.add_argument(
        "--eval-every",
        type=_positive_int,
        default=eval_every,
        help=f"steps between validation passes (default {eval_every})",
    )
    p.add_argument(
        "--patience",
        type=_positive_int,
        default=patience,
        help=f"validation passes without improvement before stopping (default {patience})",
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (defaults come from the config dataclasses)."""
    from .augment import SEG_AUGMENT_MODES
    from .train_seg import SegConfig
    from .train_sim import SimConfig

    parser = argparse.ArgumentParser(
        prog="python -m koala_train",
        description="Train koala's SEG and SIM nets (JAX + optax) and export them as ONNX (docs/onnx-models.md).",
    )
    parser.add_argument("--version", action="version", version=f"koala_train {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    seg = sub.add_parser("seg", help="train the SEG segmentation net and export it")
    d = SegConfig()
    _common(seg, d.steps, d.eval_every, d.patience, d.lr)
    seg.add_argument("--name", default="seg", help="koala.name of the model (default seg)")
    seg.add_argument(
        "--batch", type=_positive_int, default=d.batch, help=f"crops per step (default {d.batch})"
    )
    seg.add_argument(
        "--crop", type=_positive_int, default=d.crop, help=f"crop side, px, multiple of 8 (default {d.crop})"
    )
    seg.add_argument(
        "--augment",
        choices=SEG_AUGMENT_MODES,
        default=d.augment,
        help="crop augmentation: basic (quarter turns, a flip) or paper (flips, free rotation, shear, "
        f"translation: the paper's route) (default {d.augment})",
    )

    sim = sub.add_parser("sim", help="train the SIM descriptor net and export it")
    d = SimConfig()
    _common(sim, d.steps, d.eval_every, d.patience, d.lr)
    sim.add_argument("--name", required=True, help="koala.name of the model (sim-1, sim-2, sim-3, ...)")
    sim.add_argument(
        "--clusters-per-batch",
        type=_positive_int,
        default=d.clusters_per_batch,
        help=f"clusters per batch, 4 patches each (default {d.clusters_per_batch})",
    )
    sim.add_argument(
        "--val-batches",
        type=_positive_int,
        default=d.val_batches,
        help=f"most fixed validation batches (default {d.val_batches})",
    )
    sim.add_argument(
        "--jitter-deg",
        type=float,
        default=d.jitter_deg,
        help="ellipse data: random rotation within +-this many degrees per patch (default 0: none)",
    )

    check = sub.add_parser(
        "check", help="compare ONNX Runtime with the JAX forward pass on validation samples"
    )
    check.add_argument("--onnx", required=True, type=Path, help="model to check")
    check.add_argument("--data", required=True, type=Path, help="dataset folder whose val split to use")
    check.add_argument("--samples", type=_positive_int, default=4, help="validation samples (default 4)")
    check.add_argument(
        "--tol", type=_positive_float, default=1e-4, help="largest accepted max abs diff (default 1e-4)"
    )
    return parser


def _check_output(path: Path, flag: str) -> None:
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise UserError(f"{flag} {path}: folder {parent} does not exist")


def _versions() -> dict:
    import jax
    import jaxlib
    import numpy
    import onnx
    import optax

    return {
        "koala_train": __version__,
        "python": platform.python_version(),
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "optax": optax.__version__,
        "numpy": numpy.__version__,
        "onnx": onnx.__version__,
    }


def _train(args, argv: list[str]) -> int:
    import jax

    from .export import save_model, seg_model, sha256_file, sim_model
    from .models import count_params

    _check_output(args.out, "--out")
    _check_output(args.report, "--report")
    log = None if args.quiet else (lambda line: print(line, file=sys.stderr, flush=True))
    command = shlex.join(["python", "-m", "koala_train", *argv])
    started = time.perf_counter()
    if args.command == "seg":
        from .data import load_seg
        from .train_seg import SegConfig, train_seg

        data = load_seg(args.data)
        cfg = SegConfig(
            steps=args.steps,
            batch=args.batch,
            crop=args.crop,
            lr=args.lr,
            eval_every=args.eval_every,
            patience=args.patience,
            seed=args.seed,
            augment=args.augment,
        )
        result = train_seg(data, cfg, log)
    else:
        from .data import load_sim
        from .train_sim import SimConfig, train_sim

        data = load_sim(args.data)
        cfg = SimConfig(
            steps=args.steps,
            clusters_per_batch=args.clusters_per_batch,
            lr=args.lr,
            eval_every=args.eval_every,
            patience=args.patience,
            val_batches=args.val_batches,
            jitter_deg=args.jitter_deg,
            seed=args.seed,
        )
        result = train_sim(data, cfg, log)

    # Provenance stored in the model: no wall times, so the same command gives the same bytes.
    training = {
        "trainer": f"koala_train {__version__}",
        "command": command,
        "scenario": data.meta.get("scenario"),
        "data_seed": data.meta.get("seed"),
        "seed": args.seed,
        "config": dataclasses.asdict(cfg),
        "steps_run": result.steps_run,
        "best_step": result.best_step,
        "best_val_loss": result.best_val_loss,
    }
    if args.command == "seg":
        from .augment import seg_augment_params

        training["augment"] = seg_augment_params(cfg.augment)
        model = seg_model(result.params, args.name, training)
    else:
        model = sim_model(result.params, args.name, data.meta, training)
    save_model(model, args.out)

    report = {
        "kind": args.command,
        "name": args.name,
        "command": command,
        "argv": argv,
        "data": str(args.data),
        "data_meta": data.meta,
        "seed": args.seed,
        "config": dataclasses.asdict(cfg),
        "params": count_params(result.params),
        "steps_run": result.steps_run,
        "stopped_early": result.stopped_early,
        "best_step": result.best_step,
        "best_val_loss": result.best_val_loss,
        "best_metrics": result.best_metrics,
        "curve": result.curve,
        "step_time_s": result.step_time_s,
        "train_wall_s": result.wall_s,
        "wall_s": time.perf_counter() - started,
        "backend": jax.default_backend(),
        "devices": [str(d) for d in jax.devices()],
        "versions": _versions(),
        "onnx": {"path": str(args.out), "sha256": sha256_file(args.out), "bytes": args.out.stat().st_size},
    }
    if args.command == "seg":
        report["augment"] = training["augment"]
        report["val_pixel_accuracy"] = result.best_metrics.get("pixel_accuracy")
        report["val_iou"] = result.best_metrics.get("iou")
    else:
        report["val_recall_at_1"] = result.best_metrics.get("val_recall_at_1")
    from .export import atomic_write_json

    atomic_write_json(args.report, report)
    if log:
        log(
            f"wrote {args.out} (best step {result.best_step}, val loss {result.best_val_loss:.4f}) and {args.report}"
        )
    return 0


def _check(args) -> int:
    from .check import compare

    result = compare(args.onnx, args.data, args.samples)
    print(
        f"{args.onnx}: {result['kind']}, {result['samples']} val samples {result['shape']}: "
        f"max abs diff ONNX Runtime vs JAX = {result['max_abs_diff']:.3g} "
        f"(largest output magnitude {result['max_abs_value']:.3g})"
    )
    if result["max_abs_diff"] > args.tol:
        print(f"error: max abs diff above --tol {args.tol:g}", file=sys.stderr)
        return 1
    return 0


def main(argv: list[str] | None = None) -> int:
    """Runs the CLI; returns the exit status (2 for input errors, printed once, no traceback)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    try:
        if args.command == "check":
            return _check(args)
        return _train(args, argv)
    except UserError as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_USER_ERROR
    except FloatingPointError as err:
        print(f"error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

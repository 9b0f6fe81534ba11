#!/usr/bin/env python3
"""Writes the table of models/MODELS.md from the training reports models/*.report.json.

Usage: python3 scripts/models_md.py > models/MODELS.table.md  (the README part of MODELS.md is
written by hand; this prints the generated table between its markers).
"""

import hashlib
import json
import pathlib
import sys

ORDER = ["seg", "sim-1", "sim-2", "sim-3", "sim-3-learned-rotation", "sim-3-rgb", "sim-3-rgb-learned-rotation"]


def main() -> int:
    root = pathlib.Path(__file__).resolve().parent.parent / "models"
    reports = {}
    for path in sorted(root.glob("*.report.json")):
        r = json.loads(path.read_text())
        reports[r["name"]] = (path, r)
    names = [n for n in ORDER if n in reports] + sorted(n for n in reports if n not in ORDER)
    print("| model | command | data | seed | steps (best) | validation | sha256 |")
    print("|---|---|---|---|---|---|---|")
    for name in names:
        path, r = reports[name]
        onnx = root / pathlib.Path(r["onnx"]["path"]).name
        sha = hashlib.sha256(onnx.read_bytes()).hexdigest()
        if sha != r["onnx"]["sha256"]:
            print(f"{onnx}: sha256 differs from its report", file=sys.stderr)
            return 1
        meta = r.get("data_meta", {})
        frames = sum(d.get("frames", 0) for d in meta.get("datasets", []))
        if r["kind"] == "seg":
            cmd = "koala train seg"
            data = f"train-small, {meta.get('train')} + {meta.get('val')} frames (of {frames})"
            m = r["best_metrics"]
            iou = ", ".join(f"{k} {v:.2f}" for k, v in m["iou"].items())
            val = f"loss {r['best_val_loss']:.4f}, pixel acc. {100 * m['pixel_accuracy']:.1f} %, IoU {iou}"
        else:
            src = meta.get("source", "?")
            cmd = f"koala train sim --from {src}"
            if meta.get("input") == "rgb":
                cmd += " --input rgb"
            if meta.get("rotation") == "learned":
                cmd += " --rotation learned"
            if meta.get("labels") == "oracle":
                cmd += " --labels oracle"
            floors = meta.get("floors", 1)
            if floors > 1:
                cmd += " --dataset (the recipes)"
            where = f"{floors} floor recipes (train-recipes r0–r{floors - 1})" if floors > 1 else "train-small"
            data = (
                f"{where}, {meta.get('label_count')} {meta.get('labels', 'clusters')} of "
                f"{meta.get('frames')} frames, {meta.get('train')} + {meta.get('val')} patches"
            )
            m = r["best_metrics"]
            val = f"loss {r['best_val_loss']:.4f}, recall@1 {m.get('val_recall_at_1', float('nan')):.3f}"
        steps = f"{r['steps_run']} ({r['best_step']})"
        print(f"| `{name}` | `{cmd}` | {data} | {r['seed']} | {steps} | {val} | `{sha}` |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

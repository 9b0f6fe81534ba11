#!/usr/bin/env python3
"""TSR (PSR) per floor recipe and method from `koala run` summaries (docs/experiments/train-recipes.md).

    python3 scripts/floors_table.py out/floors out/floors-recipes

Each argument is a folder of recipe folders (`default`, `fine`, ...), each holding the
`summary.json` of one `koala run`, optionally as `LABEL=FOLDER`; without a label the first is
the chain trained on one floor and the second the chain trained on the eight recipes. Prints
one Markdown row per recipe and model set.
"""

import json
import sys
from pathlib import Path

RECIPES = ["default", "fine", "coarse", "colour-mix", "dense", "unseen"]
METHODS = ["seg-sim-1", "seg-sim-2", "seg-sim-3"]


def rows(folder):
    out = {}
    for recipe in RECIPES:
        path = Path(folder) / recipe / "summary.json"
        if not path.exists():
            continue
        for entry in json.loads(path.read_text()):
            frames = sum(r["metrics"]["frames"] for r in entry["runs"])
            tsr = sum(r["metrics"]["true_successes"] for r in entry["runs"]) / frames
            psr = sum(r["metrics"]["predictions"] for r in entry["runs"]) / frames
            out[(recipe, entry["method"])] = (tsr, psr)
    return out


def main():
    args = sys.argv[1:] or ["out/floors", "out/floors-recipes"]
    defaults = ["one floor (train-small)", "eight recipes (shipped)"]
    labels = [a.split("=", 1)[0] if "=" in a else (defaults[k] if k < 2 else a) for k, a in enumerate(args)]
    folders = [a.split("=", 1)[1] if "=" in a else a for a in args]
    tables = [rows(f) for f in folders]
    print("| floor recipe | models | " + " | ".join(m.upper() for m in METHODS) + " |")
    print("|---|---|" + "---:|" * len(METHODS))
    for recipe in RECIPES:
        for label, table in zip(labels, tables):
            if not any((recipe, m) in table for m in METHODS):
                continue
            cells = []
            for m in METHODS:
                if (recipe, m) in table:
                    tsr, psr = table[(recipe, m)]
                    cells.append(f"{tsr * 100:.1f} % ({psr * 100:.1f} %)")
                else:
                    cells.append("—")
            print(f"| {recipe} | {label} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""TSR (PSR) per floor recipe and method from `koala run` summaries (docs/experiments/train-recipes.md).

    python3 scripts/floors_table.py out/floors out/floors-recipes

Each argument is a folder of recipe folders (`default`, `fine`, ...), each holding the
`summary.json` of one `koala run`; the first is labelled "shipped", the others by their
folder name. Prints one Markdown row per recipe and model set.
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
    folders = sys.argv[1:] or ["out/floors", "out/floors-recipes"]
    tables = [rows(f) for f in folders]
    print("| floor recipe | models | " + " | ".join(m.upper() for m in METHODS) + " |")
    print("|---|---|" + "---:|" * len(METHODS))
    for recipe in RECIPES:
        for k, (folder, table) in enumerate(zip(folders, tables)):
            if not any((recipe, m) in table for m in METHODS):
                continue
            label = "shipped (train-small)" if k == 0 else Path(folder).name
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

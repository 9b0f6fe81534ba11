"""Inlier shares of the 36 m² study, from the committed predictions (gzipped CSVs).

    python3 docs/experiments/paper-36m2-table1/inliers.py            # the table
    python3 docs/experiments/paper-36m2-table1/inliers.py seg-sim-1 seg-sim-3   # paired: B − A

Per method: the mean over frames of RANSAC inliers over keypoints, on the 4 m² and the 36 m²
runs, and the frames with fewer than 6 inliers. Paired: the mean difference of B's share minus
A's on the same frames, in points, with a 95 % interval, and how often B has more or fewer
inliers.
"""

import csv
import gzip
import math
import statistics as st
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
FOLDERS = [HERE, HERE.parent / "paper-36m2-seg"]
METHODS = ["censure-sift", "sift-sim-3", "seg-sim-1", "seg-sim-2", "seg-sim-3",
           "seg-sim-3-learned-rotation", "seg-sim-3-rgb-learned-rotation", "seg-sift"]


def rows(method):
    for folder in FOLDERS:
        path = folder / f"pred-{method}.csv.gz"
        if path.exists():
            with gzip.open(path, "rt") as f:
                return {(r["run"], r["index"]): r for r in csv.DictReader(f)}
    sys.exit(f"no pred-{method}.csv.gz in {', '.join(map(str, FOLDERS))}")


def share(r):
    k = int(r["keypoints"])
    return int(r["inliers"] or 0) / k if k else None


def table():
    print("| method | inliers / keypoints, 4 m² | 36 m² | frames < 6 inliers |")
    print("|---|---:|---:|---:|")
    for m in METHODS:
        by_area = {"4m2": [], "36m2": []}
        low = 0
        preds = rows(m)
        for r in preds.values():
            low += int(r["inliers"] or 0) < 6
            s = share(r)
            if s is not None:
                by_area[r["run"].split("-")[1]].append(s)
        print(f"| {m} | {st.mean(by_area['4m2']):.3f} | {st.mean(by_area['36m2']):.3f} | "
              f"{low} ({100 * low / len(preds):.2f} %) |")


def paired(a, b):
    ra, rb = rows(a), rows(b)
    d, more, fewer = [], 0, 0
    for key, x in ra.items():
        y = rb[key]
        sx, sy = share(x), share(y)
        if sx is None or sy is None:
            continue
        d.append(100 * (sy - sx))
        ix, iy = int(x["inliers"] or 0), int(y["inliers"] or 0)
        more += iy > ix
        fewer += iy < ix
    half = 1.96 * st.stdev(d) / math.sqrt(len(d))
    print(f"{b} − {a}: {st.mean(d):+.2f} ± {half:.2f} points (95 %), {len(d)} frames; "
          f"{b} more inliers on {100 * more / len(d):.0f} %, fewer on {100 * fewer / len(d):.0f} %")


if __name__ == "__main__":
    if len(sys.argv) == 3:
        paired(sys.argv[1], sys.argv[2])
    else:
        table()

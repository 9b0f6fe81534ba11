#!/usr/bin/env python3
"""Reference keypoints for koala-localize's CenSure detector (localize/src/censure/).

Runs OpenCV contrib's StarDetector with the paper's settings (responseThreshold=9, every other
parameter at its default: maxSize=45, lineThresholdProjected=10, lineThresholdBinarized=8,
suppressNonmaxSize=5) on the committed test frames, plus a few other settings (CASES), and
writes, per case,
localize/tests/data/censure-<case>.csv with one keypoint per line, in OpenCV's output order:
x,y,size,response (response printed with 9 significant digits, enough to round-trip an f32).

The frames are converted with cv2.cvtColor(rgb, COLOR_RGB2GRAY) first, as the Rust side does.
Rust tests read only the committed CSV files; this script is not run by CI.

    /tmp/pyref/bin/pip install opencv-contrib-python-headless numpy
    /tmp/pyref/bin/python scripts/opencv_star_reference.py
"""

import pathlib

import cv2
import numpy as np

ROOT = pathlib.Path(__file__).resolve().parent.parent
DATA = ROOT / "localize" / "tests" / "data"
RESPONSE_THRESHOLD = 9

# (output tag, frame, rows kept from the top (None: all), StarDetector_create keyword arguments).
# The first two are the paper's setting; the others exercise more scales, other thresholds and
# a smaller image.
CASES = [
    ("frame-a", "frame-a", None, {}),
    ("frame-b", "frame-b", None, {}),
    ("frame-a-max90", "frame-a", None, {"maxSize": 90}),
    (
        "frame-b-tuned",
        "frame-b",
        None,
        {"responseThreshold": 20, "lineThresholdProjected": 5, "lineThresholdBinarized": 12,
         "suppressNonmaxSize": 3},
    ),
    ("frame-a-rows200", "frame-a", 200, {}),
]


def main() -> None:
    for tag, name, rows, overrides in CASES:
        params = {"responseThreshold": RESPONSE_THRESHOLD, **overrides}
        star = cv2.xfeatures2d.StarDetector_create(**params)
        bgr = cv2.imread(str(DATA / f"{name}.png"), cv2.IMREAD_COLOR)
        if bgr is None:
            raise SystemExit(f"cannot read {name}.png")
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        if rows is not None:
            gray = np.ascontiguousarray(gray[:rows])
        keypoints = star.detect(gray)
        args = ", ".join(f"{k}={v}" for k, v in params.items())
        lines = [
            f"# OpenCV {cv2.__version__} xfeatures2d.StarDetector_create({args}) on {name}.png"
            f" rows 0..{gray.shape[0]} ({gray.shape[1]}x{gray.shape[0]} gray),"
            " made by scripts/opencv_star_reference.py",
            "x,y,size,response",
        ]
        for k in keypoints:
            lines.append(f"{k.pt[0]:.9g},{k.pt[1]:.9g},{k.size:.9g},{k.response:.9g}")
        out = DATA / f"censure-{tag}.csv"
        out.write_text("\n".join(lines) + "\n")
        print(f"{out.relative_to(ROOT)}: {len(keypoints)} keypoints")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Reference keypoints for koala-localize's CenSure detector (localize/src/censure/).

Runs OpenCV contrib's StarDetector with the paper's settings (responseThreshold=9, every other
parameter at its default: maxSize=45, lineThresholdProjected=10, lineThresholdBinarized=8,
suppressNonmaxSize=5) on the committed test frames and writes, per frame,
localize/tests/data/censure-<frame>.csv with one keypoint per line, in OpenCV's output order:
x,y,size,response (response printed with 9 significant digits, enough to round-trip an f32).

The frames are converted with cv2.cvtColor(rgb, COLOR_RGB2GRAY) first, as the Rust side does.
Rust tests read only the committed CSV files; this script is not run by CI.

    /tmp/pyref/bin/pip install opencv-contrib-python-headless numpy
    /tmp/pyref/bin/python scripts/opencv_star_reference.py
"""

import pathlib

import cv2

ROOT = pathlib.Path(__file__).resolve().parent.parent
DATA = ROOT / "localize" / "tests" / "data"
FRAMES = ["frame-a", "frame-b"]
RESPONSE_THRESHOLD = 9


def main() -> None:
    star = cv2.xfeatures2d.StarDetector_create(responseThreshold=RESPONSE_THRESHOLD)
    for name in FRAMES:
        bgr = cv2.imread(str(DATA / f"{name}.png"), cv2.IMREAD_COLOR)
        if bgr is None:
            raise SystemExit(f"cannot read {name}.png")
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        keypoints = star.detect(gray)
        lines = [
            f"# OpenCV {cv2.__version__} xfeatures2d.StarDetector_create(responseThreshold="
            f"{RESPONSE_THRESHOLD}) on {name}.png ({gray.shape[1]}x{gray.shape[0]}), "
            "made by scripts/opencv_star_reference.py",
            "x,y,size,response",
        ]
        for k in keypoints:
            lines.append(f"{k.pt[0]:.9g},{k.pt[1]:.9g},{k.size:.9g},{k.response:.9g}")
        out = DATA / f"censure-{name}.csv"
        out.write_text("\n".join(lines) + "\n")
        print(f"{out.relative_to(ROOT)}: {len(keypoints)} keypoints")


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Regenerate the OpenCV SIFT reference used by koala-localize's SIFT cross-check test.

For each committed test frame localize/tests/data/frame-<name>.png this writes
localize/tests/data/sift-frame-<name>.csv: OpenCV's keypoints and descriptors for
`cv2.SIFT_create(nfeatures=70, contrastThreshold=0.03)` (all other parameters at their
defaults), run on `cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)`, in OpenCV's output order; and
localize/tests/data/sift-all-frame-<name>.csv: the same with nfeatures=0 (no cap), so that the
contrast and edge thresholds are checked too (the 70 strongest keypoints of a frame are far
above the contrast threshold).

File format (parsed by localize/src/sift/reference_tests.rs):
    lines starting with '#' are comments (the OpenCV version is recorded there);
    one header line; then one line per keypoint:
    x,y,size,angle,response,octave,d0,...,d127
    floats with 9 significant digits (round-trip exact for float32), descriptor values as
    integers (OpenCV's float descriptors are whole numbers in 0..=255).

Usage (any OpenCV 4.x; the committed files were made with opencv-contrib-python-headless
4.14.0.94, whose SIFT is the float pipeline; OpenCV 5 switched to a fixed-point pipeline):
    pip install "opencv-contrib-python-headless==4.14.0.94" numpy
    python scripts/opencv_sift_reference.py
"""

import pathlib
import sys

import cv2
import numpy as np

ROOT = pathlib.Path(__file__).resolve().parent.parent
DATA = ROOT / "localize" / "tests" / "data"
FRAMES = ["a", "b"]
N_FEATURES = 70
CONTRAST_THRESHOLD = 0.03


def main() -> int:
    if not cv2.__version__.startswith("4."):
        print(f"warning: OpenCV {cv2.__version__} is not 4.x", file=sys.stderr)
    for n_features, prefix in [(N_FEATURES, "sift"), (0, "sift-all")]:
        if write_all(n_features, prefix) != 0:
            return 1
    return 0


def write_all(n_features: int, prefix: str) -> int:
    sift = cv2.SIFT_create(nfeatures=n_features, contrastThreshold=CONTRAST_THRESHOLD)
    for name in FRAMES:
        bgr = cv2.imread(str(DATA / f"frame-{name}.png"), cv2.IMREAD_COLOR)
        if bgr is None:
            print(f"cannot read frame-{name}.png", file=sys.stderr)
            return 1
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        keypoints, descriptors = sift.detectAndCompute(gray, None)
        if descriptors is None:
            descriptors = np.zeros((0, 128), np.float32)
        out = DATA / f"{prefix}-frame-{name}.csv"
        with out.open("w") as f:
            f.write(f"# cv2.SIFT_create(nfeatures={n_features}, contrastThreshold={CONTRAST_THRESHOLD})"
                    f" on COLOR_RGB2GRAY of frame-{name}.png, OpenCV {cv2.__version__}\n")
            f.write("x,y,size,angle,response,octave," + ",".join(f"d{i}" for i in range(128)) + "\n")
            for kp, d in zip(keypoints, descriptors):
                assert np.all(d == np.round(d))
                vals = [kp.pt[0], kp.pt[1], kp.size, kp.angle, kp.response]
                fields = [f"{np.float32(v):.9g}" for v in vals] + [str(kp.octave)]
                fields += [str(int(v)) for v in d]
                f.write(",".join(fields) + "\n")
        print(f"{out.relative_to(ROOT)}: {len(keypoints)} keypoints")
    return 0


if __name__ == "__main__":
    sys.exit(main())

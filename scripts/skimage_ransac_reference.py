#!/usr/bin/env python3
"""Reference RANSAC results from scikit-image for koala-localize's `ransac_euclidean`.

Writes localize/tests/data/ransac-skimage.json: several correspondence sets (camera-frame
points of one 4.95 x 2.80 cm footprint -> world points under a known rigid transform, with
0.3 mm Gaussian noise on the inliers and 30-60 % outliers scattered 5-60 mm from their true
place, as matches that survive the mode filter would be), and for each set the result of

    skimage.measure.ransac((src, dst), EuclideanTransform, min_samples=3,
                           residual_threshold=0.002, max_trials=100, rng=seed)

i.e. the final refit (rotation in rad, translation in m) and the inlier mask.

The Rust tests read only the committed JSON. Regenerate on purpose with
    /tmp/pyref/bin/python scripts/skimage_ransac_reference.py
(needs numpy and scikit-image; the versions used are written into the file).
"""

import json
import pathlib

import numpy as np
import skimage
from skimage.measure import ransac
from skimage.transform import EuclideanTransform

OUT = pathlib.Path(__file__).resolve().parent.parent / "localize/tests/data/ransac-skimage.json"
FOOTPRINT_M = (0.0495, 0.0280)
NOISE_M = 3e-4
THRESHOLD_M = 0.002

# (matches, outlier fraction)
CASES = [(20, 0.3), (30, 0.4), (40, 0.5), (60, 0.6), (80, 0.45), (100, 0.35), (50, 0.55), (25, 0.3)]


def make_case(i, n, outlier_frac, rng):
    yaw = rng.uniform(-np.pi, np.pi)
    t = rng.uniform(0.0, 12.0, size=2)
    src = np.column_stack(
        [rng.uniform(-0.5, 0.5, n) * FOOTPRINT_M[0], rng.uniform(-0.5, 0.5, n) * FOOTPRINT_M[1]]
    )
    c, s = np.cos(yaw), np.sin(yaw)
    dst = src @ np.array([[c, s], [-s, c]]) + t
    n_out = int(round(outlier_frac * n))
    is_out = np.zeros(n, dtype=bool)
    is_out[rng.choice(n, n_out, replace=False)] = True
    a = rng.uniform(0, 2 * np.pi, n)
    r = rng.uniform(0.005, 0.060, n)
    noise = rng.normal(0.0, NOISE_M, size=(n, 2))
    dst = np.where(is_out[:, None], dst + np.column_stack([r * np.cos(a), r * np.sin(a)]), dst + noise)
    model, inliers = ransac(
        (src, dst),
        EuclideanTransform,
        min_samples=3,
        residual_threshold=THRESHOLD_M,
        max_trials=100,
        rng=1000 + i,
    )
    return {
        "name": f"case-{i}",
        "true_yaw_rad": float(yaw),
        "true_translation_m": [float(t[0]), float(t[1])],
        "src_m": src.tolist(),
        "dst_m": dst.tolist(),
        "is_outlier": is_out.tolist(),
        "skimage_yaw_rad": float(model.rotation),
        "skimage_translation_m": [float(v) for v in model.translation],
        "skimage_inliers": [bool(v) for v in inliers],
    }


def main():
    rng = np.random.default_rng(20240611)
    cases = [make_case(i, n, f, rng) for i, (n, f) in enumerate(CASES)]
    doc = {
        "generator": "scripts/skimage_ransac_reference.py",
        "scikit_image": skimage.__version__,
        "numpy": np.__version__,
        "min_samples": 3,
        "residual_threshold_m": THRESHOLD_M,
        "max_trials": 100,
        "cases": cases,
    }
    OUT.write_text(json.dumps(doc, indent=1) + "\n")
    for c in cases:
        print(c["name"], len(c["src_m"]), sum(c["skimage_inliers"]), "inliers;",
              "yaw err %.4f deg" % np.degrees(c["skimage_yaw_rad"] - c["true_yaw_rad"]))


if __name__ == "__main__":
    main()

"""A training loop's data side, with no training: batches of frames and their class masks
rendered straight from a scenario, then the same from the dataset `synthesize` wrote.

    python python/examples/dataset_loop.py [SCENARIO] [OUT]
"""

import sys
import tempfile

import numpy as np

import koala


def batches(frames, size):
    """Stacks frames into (images (B, H, W, 3) float32 in [0, 1], masks (B, H, W) int64)."""
    images, masks = [], []
    for f in frames:
        images.append(f.rgb.astype(np.float32) / 255.0)
        masks.append(f.classes.astype(np.int64))
        if len(images) == size:
            yield np.stack(images), np.stack(masks)
            images, masks = [], []
    if images:
        yield np.stack(images), np.stack(masks)


def main(scenario_name="tests/data/tiny.toml", out=None):
    scenario = koala.Scenario(scenario_name)
    run = next(r["name"] for r in scenario.runs() if r["kind"] == "evaluation")
    counts = np.zeros(5, dtype=np.int64)
    seen = 0
    for images, masks in batches(scenario.frames(run, labels=True), size=4):
        counts += np.bincount(masks.ravel(), minlength=5)
        seen += len(images)
    print(f"{seen} frames rendered from `{run}`; class shares:", np.round(counts / counts.sum(), 4))

    out = out or tempfile.mkdtemp(prefix="koala-loop-")
    written = scenario.with_field("dataset.labels", True).synthesize(out, runs=[run])
    data = koala.Dataset(written[0]["path"])
    again = sum(len(images) for images, _ in batches(data, size=4))
    print(f"{again} frames read back from {data.path}")
    assert again == seen
    return seen


if __name__ == "__main__":
    main(*sys.argv[1:])

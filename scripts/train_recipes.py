#!/usr/bin/env python3
"""Writes the randomised training recipes of issue 15 item 3 (docs/experiments/train-recipes/).

Recipe r0 is the default floor and camera (train-small's recipe, on a smaller area and its own
seed); r1..r7 draw the floor's grain size, coloured coverage and colour mix, the exposure, the
read noise and the wear from the ranges below as a Latin hypercube (each range cut into seven
strata, each stratum used by one recipe, so seven draws still cover every range end to end),
with a fixed seed, so the files are reproducible:

    python3 scripts/train_recipes.py docs/experiments/train-recipes

None equals a held-out recipe of docs/experiments/floors.md (fine, coarse, colour-mix, dense,
unseen); they span the ranges those lie in, which is the claim being tested: a model trained on
randomised floors holds up on floors it never saw.
"""

import math
import random
import sys
from pathlib import Path

SEED = 20261224
COUNT = 8
SIDE_M = 0.3

RANGES = {
    "granule median diameter (mm, log-uniform)": (1.2, 3.2),
    "coloured fraction": (0.06, 0.22),
    "colour weight, each of R, G, B, W": (0.4, 3.0),
    "exposure (ms)": (0.7, 2.5),
    "read noise (e-)": (1.5, 10.0),
    "faded fraction (worn recipes)": (0.0, 0.4),
    "missing fraction (worn recipes)": (0.0, 0.06),
}


def latin_hypercube(rng, n):
    """`n` points in [0, 1)^len(RANGES): per dimension, one point in each of `n` strata."""
    cols = []
    for _ in RANGES:
        strata = list(range(n))
        rng.shuffle(strata)
        cols.append([(s + rng.random()) / n for s in strata])
    return [[c[i] for c in cols] for i in range(n)]


def draw(u, worn):
    def at(name, k):
        lo, hi = RANGES[name]
        return lo + (hi - lo) * u[k]

    lo, hi = RANGES["granule median diameter (mm, log-uniform)"]
    d_mm = math.exp(math.log(lo) + (math.log(hi) - math.log(lo)) * u[0])
    # The colour weights share one dimension of the hypercube: a rotation of R, G, B, W.
    w0 = at("colour weight, each of R, G, B, W", 2)
    lo_w, hi_w = RANGES["colour weight, each of R, G, B, W"]
    span = hi_w - lo_w
    w = [round(lo_w + ((w0 - lo_w + k * span * 0.381966) % span), 2) for k in range(4)]
    return {
        "d_m": round(d_mm, 2) * 1e-3,
        "coloured": round(at("coloured fraction", 1), 3),
        "weights": w,
        "exposure_s": round(at("exposure (ms)", 3), 2) * 1e-3,
        "read_noise_e": round(at("read noise (e-)", 4), 1),
        "worn": worn,
        "faded": round(at("faded fraction (worn recipes)", 5), 2) if worn else None,
        "missing": round(at("missing fraction (worn recipes)", 6), 3) if worn else None,
    }


def toml(i, r, seed):
    if r is None:
        what = "the default floor and camera (train-small's recipe)"
    else:
        what = (
            f"{r['d_m'] * 1e3:.2f} mm grains, {r['coloured'] * 100:.1f} % coloured, colour mix "
            f"{' : '.join(f'{x:g}' for x in r['weights'])}, {r['exposure_s'] * 1e3:.2f} ms exposure, "
            f"{r['read_noise_e']:g} e- read noise"
            + (f", mapped worn ({r['faded'] * 100:.0f} % faded, {r['missing'] * 100:.1f} % missing)" if r["worn"] else "")
        )
    lines = [
        "# Written by scripts/train_recipes.py (issue 15 item 3): one of the randomised training recipes.",
        f'name = "train-recipe-{i}"',
        f'description = "SIM training data on a randomised recipe: {what}"',
        f"seed = {seed}",
        "evaluation = []",
        "",
        "[dataset]",
        "labels = true",
        "",
        "[[mapping]]",
        'name = "train-map"',
        "frame_stride = 2",
        f"wear = {'true' if r and r['worn'] else 'false'}",
        f"path = {{ min_m = [0.0, 0.0], max_m = [{SIDE_M}, {SIDE_M}] }}",
    ]
    if r is not None:
        d = r["d_m"]
        lines += [
            "",
            "[floor]",
            f"granule_median_diameter_m = {d:.6g}",
            f"granule_sieve_min_m = {d * 0.5:.6g}",
            f"granule_sieve_max_m = {d * 1.5:.6g}",
            f"coloured_fraction = {r['coloured']}",
            f"colour_weights = [{', '.join(f'{x:g}' for x in r['weights'])}]",
            "",
            "[camera.timing]",
            f"exposure_s = {r['exposure_s']:.6g}",
            "",
            "[camera.sensor]",
            f"read_noise_e = {r['read_noise_e']}",
        ]
        if r["worn"]:
            lines += ["", "[wear]", f"faded_fraction = {r['faded']}", f"missing_fraction = {r['missing']}"]
    return "\n".join(lines) + "\n"


def main():
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "docs/experiments/train-recipes")
    out.mkdir(parents=True, exist_ok=True)
    rng = random.Random(SEED)
    points = latin_hypercube(rng, COUNT - 1)
    for i in range(COUNT):
        # Odd recipes are mapped worn, even ones new.
        r = None if i == 0 else draw(points[i - 1], worn=i % 2 == 1)
        seed = rng.randrange(1, 2**32)
        (out / f"r{i}.toml").write_text(toml(i, r, seed))
        print(f"r{i}: {toml(i, r, seed).splitlines()[2]}")


if __name__ == "__main__":
    main()

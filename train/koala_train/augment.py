"""Batch sampling and augmentation for both nets."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.ndimage import map_coordinates


SEG_AUGMENT_MODES = ("basic", "paper")
"""SEG augmentation modes: `basic` (crops, quarter turns, a horizontal flip) and `paper` (the
paper's route: flips, crop, free rotation, shear and translation; see `seg_batch_paper`)."""

PAPER_MAX_SHEAR = 0.2
"""`paper` mode: largest shear factor (x += s * y in crop coordinates, |s| uniform up to this;
0.2 is a shear angle of about 11 degrees)."""

PAPER_MAX_TRANSLATE = 0.1
"""`paper` mode: largest translation per axis, as a fraction of the crop side (uniform in +-)."""


def seg_augment_params(mode: str) -> dict:
    """What an augmentation mode does, as recorded in the training metadata and report."""
    if mode == "basic":
        return {"mode": "basic", "quarter_turns": True, "flip": "horizontal"}
    if mode == "paper":
        return {
            "mode": "paper",
            "flip": "horizontal, vertical",
            "rotation_deg": [0.0, 360.0],
            "max_shear": PAPER_MAX_SHEAR,
            "max_translate": PAPER_MAX_TRANSLATE,
            "image": "bilinear",
            "mask": "nearest",
            "outside": "reflect",
        }
    raise ValueError(f"unknown SEG augmentation mode {mode!r} (expected one of {SEG_AUGMENT_MODES})")


def seg_batch(
    rng: np.random.Generator,
    images: np.ndarray,
    masks: np.ndarray,
    batch: int,
    crop: int,
    augment: str = "basic",
):
    """`batch` random `crop`x`crop` crops, augmented as `augment` says.

    `basic`: random flips and quarter turns (this path draws from `rng` exactly as it always
    has, so a seed gives the same batches as before the `paper` mode existed). `paper`: see
    `seg_batch_paper`.

    Returns float32 images [B,3,crop,crop] in [0,1] and int32 masks [B,crop,crop].
    """
    if augment == "paper":
        return seg_batch_paper(rng, images, masks, batch, crop)
    if augment != "basic":
        raise ValueError(f"unknown SEG augmentation mode {augment!r} (expected one of {SEG_AUGMENT_MODES})")
    n, h, w = masks.shape
    out_img = np.empty((batch, crop, crop, 3), np.uint8)
    out_mask = np.empty((batch, crop, crop), np.uint8)
    for i in range(batch):
        k = int(rng.integers(n))
        y = int(rng.integers(h - crop + 1))
        x = int(rng.integers(w - crop + 1))
        img = images[k, y : y + crop, x : x + crop]
        msk = masks[k, y : y + crop, x : x + crop]
        turns = int(rng.integers(4))
        img, msk = np.rot90(img, turns, axes=(0, 1)), np.rot90(msk, turns, axes=(0, 1))
        if rng.integers(2):
            img, msk = img[:, ::-1], msk[:, ::-1]
        out_img[i] = img
        out_mask[i] = msk
    return (
        np.ascontiguousarray(out_img.transpose(0, 3, 1, 2), dtype=np.float32) / np.float32(255.0),
        out_mask.astype(np.int32),
    )


def paper_matrices(angles: np.ndarray, shears: np.ndarray, flips: np.ndarray) -> np.ndarray:
    """[B,2,2] matrices mapping a crop pixel's offset (dy, dx) from the crop centre to its offset
    in the source image: rotation @ shear @ flip.

    `angles` [B] in radians: angle pi/2 gives `np.rot90(crop, 1)` (counter-clockwise as shown).
    `shears` [B]: x += shear * y. `flips` [B,2] of +-1: (-1, 1) flips vertically, (1, -1)
    horizontally.
    """
    cos, sin = np.cos(angles), np.sin(angles)
    rot = np.stack([np.stack([cos, sin], -1), np.stack([-sin, cos], -1)], -2)
    shear = np.zeros_like(rot)
    shear[:, 0, 0] = shear[:, 1, 1] = 1.0
    shear[:, 1, 0] = shears
    flip = np.zeros_like(rot)
    flip[:, 0, 0], flip[:, 1, 1] = flips[:, 0], flips[:, 1]
    return rot @ shear @ flip


def _reflect(coord: np.ndarray, size: int) -> np.ndarray:
    """Continuous coordinates folded into [0, size-1] by mirroring about the edge pixel centres
    (numpy's `reflect` padding: the edge pixel is not repeated)."""
    if coord.min() >= 0 and coord.max() <= size - 1:
        return coord
    span = max(size - 1, 1)
    folded = np.abs(np.mod(coord, 2 * span) - span)
    return np.clip(span - folded, 0, size - 1)


def warp_crops(
    images: np.ndarray,
    masks: np.ndarray,
    frames: np.ndarray,
    centres: np.ndarray,
    matrices: np.ndarray,
    crop: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Samples `crop`x`crop` affine warps of frames `images[frames]`, `masks[frames]`.

    Crop pixel (i, j) with offset d = (i - c, j - c), c = (crop-1)/2, reads the source at
    `centres[b] + matrices[b] @ d` ((y, x) pixel-centre coordinates). Images are bilinear,
    masks nearest neighbour (class ids stay as they are); coordinates outside the frame are
    reflected about its edge pixels, for the image and the mask alike, so they stay aligned.

    Returns float32 images [B,crop,crop,3] in [0,255] and uint8 masks [B,crop,crop].
    """
    _, h, w = masks.shape
    off = np.arange(crop, dtype=np.float64) - (crop - 1) / 2.0
    dy, dx = off[None, :, None], off[None, None, :]
    a = matrices[:, :, :, None, None]
    src_y = centres[:, 0, None, None] + a[:, 0, 0] * dy + a[:, 0, 1] * dx
    src_x = centres[:, 1, None, None] + a[:, 1, 0] * dy + a[:, 1, 1] * dx
    src_y, src_x = _reflect(src_y, h), _reflect(src_x, w)
    # flat pixel indices: one gather per neighbour is much cheaper than 3-array fancy indexing
    base = np.asarray(frames, dtype=np.intp)[:, None, None] * (h * w)
    flat_img = images.reshape(-1, 3)

    near_y = np.minimum(np.floor(src_y + 0.5), h - 1).astype(np.intp)
    near_x = np.minimum(np.floor(src_x + 0.5), w - 1).astype(np.intp)
    out_mask = np.take(masks.reshape(-1), base + near_y * w + near_x)

    y0, x0 = np.floor(src_y), np.floor(src_x)
    wy = (src_y - y0).astype(np.float32)
    wx = (src_x - x0).astype(np.float32)
    y0, x0 = y0.astype(np.intp), x0.astype(np.intp)
    row0 = base + y0 * w
    row1 = base + np.minimum(y0 + 1, h - 1) * w
    x1 = np.minimum(x0 + 1, w - 1)
    out = None
    for index, weight in (
        (row0 + x0, (1 - wy) * (1 - wx)),
        (row0 + x1, (1 - wy) * wx),
        (row1 + x0, wy * (1 - wx)),
        (row1 + x1, wy * wx),
    ):
        tap = np.take(flat_img, index, axis=0).astype(np.float32)
        tap *= weight[..., None]
        if out is None:
            out = tap
        else:
            out += tap
    return out, out_mask


def seg_batch_paper(rng: np.random.Generator, images: np.ndarray, masks: np.ndarray, batch: int, crop: int):
    """The paper's SEG augmentation: per crop a random frame, horizontal and vertical flips
    (each with probability 1/2), a free rotation (uniform 0-360 deg), a shear (uniform within
    +-`PAPER_MAX_SHEAR`) and a translation (uniform within +-`PAPER_MAX_TRANSLATE` of the crop
    per axis), all about the crop centre, and a random crop position.

    The crop position is drawn (whole pixels) among those where the warped crop's footprint,
    widened by the largest translation, lies inside the frame, so no sample falls outside; a
    frame too small for that draws the position as `basic` mode does (the unwarped crop fits)
    and the few samples outside are reflected (`warp_crops`). All randomness comes from `rng`.

    Returns float32 images [B,3,crop,crop] in [0,1] and int32 masks [B,crop,crop].
    """
    n, h, w = masks.shape
    frames = rng.integers(n, size=batch)
    flips = np.where(rng.integers(2, size=(batch, 2)) == 1, -1.0, 1.0)
    angles = rng.uniform(0.0, 2.0 * np.pi, size=batch)
    shears = rng.uniform(-PAPER_MAX_SHEAR, PAPER_MAX_SHEAR, size=batch)
    shifts = rng.uniform(-PAPER_MAX_TRANSLATE, PAPER_MAX_TRANSLATE, size=(batch, 2)) * crop
    matrices = paper_matrices(angles, shears, flips)

    c = (crop - 1) / 2.0
    # half extent of the warped crop about its source centre, per axis, plus the largest shift
    reach = np.abs(matrices).sum(axis=2) * c + PAPER_MAX_TRANSLATE * crop
    size = np.array([h, w], dtype=np.float64)
    lo = np.ceil(reach - c)
    hi = np.floor(size - 1 - reach - c)
    fits = lo <= hi
    lo = np.where(fits, lo, 0).astype(np.int64)
    hi = np.where(fits, hi, size - crop).astype(np.int64)
    corners = rng.integers(lo, hi + 1)
    centres = corners + c + shifts

    img, msk = warp_crops(images, masks, frames, centres, matrices, crop)
    return (
        np.ascontiguousarray(img.transpose(0, 3, 1, 2)) / np.float32(255.0),
        msk.astype(np.int32),
    )


def seg_image_tensor(image: np.ndarray) -> np.ndarray:
    """uint8 [H,W,3] -> float32 [1,3,H,W] in [0,1], as the contract's SEG input."""
    return (image.transpose(2, 0, 1)[None].astype(np.float32)) / np.float32(255.0)


class ClusterSampler:
    """Samples SIM batches: `clusters` distinct cluster ids, `per_cluster` patches of each.

    Only ids with at least two patches are used (one patch has no positive pair). A cluster with
    fewer than `per_cluster` patches repeats some (augmentation then tells the copies apart).
    """

    def __init__(self, labels: np.ndarray, clusters: int, per_cluster: int):
        order = np.argsort(labels, kind="stable")
        ids, starts, counts = np.unique(labels[order], return_index=True, return_counts=True)
        keep = counts >= 2
        self.ids = ids[keep]
        self.members = [order[s : s + c] for s, c, k in zip(starts, counts, keep) if k]
        self.clusters = min(clusters, len(self.ids))
        self.per_cluster = per_cluster

    @property
    def usable(self) -> int:
        """Number of ids with at least two patches."""
        return len(self.ids)

    def sample(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """Patch indices [clusters*per_cluster] (sorted within a cluster) and their labels."""
        chosen = rng.choice(len(self.ids), size=self.clusters, replace=False)
        index = []
        for c in chosen:
            members = self.members[c]
            take = rng.choice(members, size=min(self.per_cluster, len(members)), replace=False)
            if len(take) < self.per_cluster:
                extra = rng.choice(members, size=self.per_cluster - len(take), replace=True)
                take = np.concatenate([take, extra])
            index.append(take)
        index = np.concatenate(index)
        return index, np.repeat(self.ids[chosen], self.per_cluster)


def gather_patches(patches: np.ndarray, index: np.ndarray) -> np.ndarray:
    """Patches at `index` as float32 in [0,1] (reads memory-mapped storage in index order)."""
    order = np.argsort(index, kind="stable")
    out = np.empty((len(index),) + patches.shape[1:], np.uint8)
    out[order] = patches[index[order]]
    return out.astype(np.float32) / np.float32(255.0)


def disc_mask(size: int) -> jnp.ndarray:
    """[P,P] 1 inside the patch disc (radius P/2 about the centre (P-1)/2), 0 outside."""
    c = (size - 1) / 2.0
    yy, xx = np.mgrid[0:size, 0:size]
    return jnp.asarray(((yy - c) ** 2 + (xx - c) ** 2 <= (size / 2.0) ** 2).astype(np.float32))


def rotate_patches(patches, angles_rad):
    """Rotates each patch [N,C,P,P] by its angle about the centre (bilinear), zero outside the disc."""
    size = patches.shape[-1]
    c = (size - 1) / 2.0
    yy, xx = jnp.meshgrid(
        jnp.arange(size, dtype=jnp.float32), jnp.arange(size, dtype=jnp.float32), indexing="ij"
    )
    dy, dx = yy - c, xx - c

    def one(patch, angle):
        cos, sin = jnp.cos(angle), jnp.sin(angle)
        src_x = cos * dx + sin * dy + c
        src_y = -sin * dx + cos * dy + c
        return jax.vmap(
            lambda plane: map_coordinates(plane, [src_y, src_x], order=1, mode="constant", cval=0.0)
        )(patch)

    return jax.vmap(one)(patches, angles_rad) * disc_mask(size)


def random_angles(key, n: int, max_deg: float | None):
    """n angles: uniform in [0, 2 pi) when max_deg is None, else uniform in [-max_deg, max_deg] degrees."""
    if max_deg is None:
        return jax.random.uniform(key, (n,), jnp.float32, 0.0, 2.0 * jnp.pi)
    limit = jnp.deg2rad(max_deg)
    return jax.random.uniform(key, (n,), jnp.float32, -limit, limit)

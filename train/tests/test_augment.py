"""SEG crop augmentation: `basic` unchanged, `paper` (flips, free rotation, shear, translation)."""

import numpy as np
import pytest

from koala_train.augment import (
    PAPER_MAX_SHEAR,
    paper_matrices,
    seg_batch,
    warp_crops,
)

# Distinct RGB per class id (0..4); an interpolated pixel between two of them is nearer to one
# of its two ends than to any third colour only roughly, hence the boundary allowance below.
PALETTE = np.array([[0, 0, 0], [250, 0, 0], [0, 250, 0], [0, 0, 250], [250, 250, 250]], np.uint8)


def _seg_batch_before(rng, images, masks, batch, crop):
    """`seg_batch` as it was before the `paper` mode (a verbatim copy, the reference of `basic`)."""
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


def _rng(seed):
    return np.random.Generator(np.random.PCG64(seed))


def _random_frames(seed, n=3, h=40, w=56):
    rng = np.random.default_rng(seed)
    images = rng.integers(0, 256, size=(n, h, w, 3), dtype=np.uint8)
    masks = rng.integers(0, 5, size=(n, h, w), dtype=np.uint8)
    return images, masks


def _blob_frames(seed, n, h, w, classes):
    """Masks of large discs of `classes` on the first of them, images the classes' colours."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w]
    masks = np.full((n, h, w), classes[0], np.uint8)
    for m in masks:
        for _ in range(h * w // 600):
            cy, cx, r = rng.uniform(0, h), rng.uniform(0, w), rng.uniform(8, 20)
            m[(yy - cy) ** 2 + (xx - cx) ** 2 <= r * r] = rng.choice(classes[1:])
    return PALETTE[masks], masks


def _boundary(masks):
    """Pixels whose 5x5 neighbourhood holds more than one class, or reaches past the crop's edge
    (a bilinear tap of an edge pixel may read a class the crop does not show)."""
    _, h, w = masks.shape
    pad = np.pad(masks, ((0, 0), (2, 2), (2, 2)), constant_values=255)
    out = np.zeros(masks.shape, bool)
    for dy in range(5):
        for dx in range(5):
            out |= pad[:, dy : dy + h, dx : dx + w] != masks
    return out


@pytest.mark.parametrize("seed,crop", [(0, 16), (7, 40), (123, 24)])
def test_basic_mode_unchanged(seed, crop):
    images, masks = _random_frames(seed)
    rng_old, rng_new, rng_default = _rng(seed), _rng(seed), _rng(seed)
    want_img, want_mask = _seg_batch_before(rng_old, images, masks, 6, crop)
    got_img, got_mask = seg_batch(rng_new, images, masks, 6, crop, "basic")
    default_img, default_mask = seg_batch(rng_default, images, masks, 6, crop)
    for img, mask in ((got_img, got_mask), (default_img, default_mask)):
        assert img.dtype == np.float32 and mask.dtype == np.int32
        assert np.array_equal(img, want_img) and np.array_equal(mask, want_mask)
    # the stream is left where it was, so the following batches are the same too
    after = rng_old.integers(1 << 62)
    assert rng_new.integers(1 << 62) == after and rng_default.integers(1 << 62) == after


def test_unknown_mode_is_refused():
    images, masks = _random_frames(0)
    with pytest.raises(ValueError, match="rotate"):
        seg_batch(_rng(0), images, masks, 2, 16, "rotate")


@pytest.mark.parametrize(
    "h,w,crop",
    [
        (160, 200, 48),  # the warped footprint fits: no sample outside the frame
        (64, 72, 64),  # too small for that: reflected samples, for the image and the mask alike
    ],
)
def test_paper_mask_classes_and_alignment(h, w, crop):
    classes = (0, 2, 4)  # an interpolated mask would show 1 or 3 between them
    images, masks = _blob_frames(5, 3, h, w, classes)
    img, mask = seg_batch(_rng(11), images, masks, 16, crop, "paper")
    assert img.shape == (16, 3, crop, crop) and img.dtype == np.float32
    assert mask.shape == (16, crop, crop) and mask.dtype == np.int32
    assert set(np.unique(mask)) <= set(classes)
    assert 0.0 <= img.min() and img.max() <= 1.0

    rgb = img.transpose(0, 2, 3, 1) * 255.0
    dist = ((rgb[..., None, :] - PALETTE[list(classes)].astype(np.float32)) ** 2).sum(-1)
    colour_class = np.asarray(classes)[np.argmin(dist, axis=-1)]
    boundary = _boundary(mask)
    assert boundary.mean() < 0.5, "too many class boundaries for the test to say anything"
    wrong = colour_class != mask
    assert not (wrong & ~boundary).any(), f"{int((wrong & ~boundary).sum())} misaligned interior pixels"
    assert wrong.mean() < 0.05
    # away from boundaries the bilinear image is the class colour itself
    interior = ~boundary
    exact = PALETTE[mask].astype(np.float32)
    assert np.abs(rgb - exact)[interior].max() < 1e-3


def test_paper_is_a_free_rotation_with_bounded_shear_inside_the_frame():
    # pixel values = source coordinates: inside the frame, bilinear sampling returns them exactly,
    # so each crop must be an exact affine function of its pixel offsets (no reflected samples)
    h, w, crop = 250, 240, 48
    yy, xx = np.mgrid[0:h, 0:w]
    image = np.stack([yy, xx, np.zeros_like(yy)], -1).astype(np.uint8)[None]
    masks = np.zeros((1, h, w), np.uint8)
    img, _ = seg_batch(_rng(3), image, masks, 64, crop, "paper")
    src = img.astype(np.float64) * 255.0
    off = np.arange(crop) - (crop - 1) / 2.0
    dy, dx = np.meshgrid(off, off, indexing="ij")
    design = np.stack([np.ones(crop * crop), dy.ravel(), dx.ravel()], 1)
    angles, shears = [], []
    for b in range(len(src)):
        rows = []
        for axis in (0, 1):
            coef, *_ = np.linalg.lstsq(design, src[b, axis].ravel(), rcond=None)
            assert np.abs(design @ coef - src[b, axis].ravel()).max() < 1e-3, "not one affine warp"
            rows.append(coef[1:])
        a = np.array(rows)
        assert abs(abs(np.linalg.det(a)) - 1.0) < 1e-6  # rotation, unit shear and flips keep area
        col0, col1 = a[:, 0], a[:, 1]
        assert abs(np.linalg.norm(col1) - 1.0) < 1e-6
        shears.append(abs(col0 @ col1))  # = |shear| for rotation @ shear @ flip
        angles.append(np.degrees(np.arctan2(col1[0], col1[1])) % 90.0)
    assert max(shears) <= PAPER_MAX_SHEAR + 1e-6 and max(shears) > PAPER_MAX_SHEAR / 2
    # free angles: modulo quarter turns they spread over the whole 0..90 range
    assert np.histogram(angles, bins=4, range=(0, 90))[0].min() >= 5


def test_paper_is_deterministic():
    images, masks = _random_frames(4, n=2, h=90, w=100)
    a_img, a_mask = seg_batch(_rng(9), images, masks, 8, 32, "paper")
    b_img, b_mask = seg_batch(_rng(9), images, masks, 8, 32, "paper")
    c_img, c_mask = seg_batch(_rng(10), images, masks, 8, 32, "paper")
    assert np.array_equal(a_img, b_img) and np.array_equal(a_mask, b_mask)
    assert not np.array_equal(a_img, c_img) and not np.array_equal(a_mask, c_mask)
    basic_img, _ = seg_batch(_rng(9), images, masks, 8, 32, "basic")
    assert not np.array_equal(a_img, basic_img)


@pytest.mark.parametrize("turns", [0, 1, 2, 3])
def test_quarter_rotation_warp_matches_rot90(turns):
    rng = np.random.default_rng(turns)
    images = rng.integers(0, 256, size=(2, 12, 15, 3), dtype=np.uint8)
    masks = rng.integers(0, 5, size=(2, 12, 15), dtype=np.uint8)
    crop, top, left = 9, 1, 3
    centre = np.array([[top + (crop - 1) / 2.0, left + (crop - 1) / 2.0]])
    matrix = paper_matrices(np.array([turns * np.pi / 2]), np.zeros(1), np.ones((1, 2)))
    img, mask = warp_crops(images, masks, np.array([1]), centre, matrix, crop)
    window = (slice(top, top + crop), slice(left, left + crop))
    np.testing.assert_allclose(img[0], np.rot90(images[1][window], turns), atol=1e-4)
    assert np.array_equal(mask[0], np.rot90(masks[1][window], turns))


def test_flip_warps_match_numpy_flips():
    rng = np.random.default_rng(2)
    images = rng.integers(0, 256, size=(1, 8, 8, 3), dtype=np.uint8)
    masks = rng.integers(0, 5, size=(1, 8, 8), dtype=np.uint8)
    centre = np.array([[3.5, 3.5]])
    for flips, axis in (((-1.0, 1.0), 0), ((1.0, -1.0), 1)):
        matrix = paper_matrices(np.zeros(1), np.zeros(1), np.array([flips]))
        img, mask = warp_crops(images, masks, np.array([0]), centre, matrix, 8)
        np.testing.assert_allclose(img[0], np.flip(images[0], axis), atol=1e-4)
        assert np.array_equal(mask[0], np.flip(masks[0], axis))


def test_outside_samples_are_reflected():
    images = np.arange(6, dtype=np.uint8).reshape(1, 1, 6, 1).repeat(3, axis=3).repeat(6, axis=1)
    masks = images[..., 0] % 5
    # a 6x6 crop shifted two pixels left: columns -2, -1 read columns 2, 1 (edge not repeated)
    img, mask = warp_crops(images, masks, np.array([0]), np.array([[2.5, 0.5]]), np.eye(2)[None], 6)
    np.testing.assert_allclose(img[0, 0, :, 0], [2, 1, 0, 1, 2, 3], atol=1e-6)
    assert mask[0, 0].tolist() == [2, 1, 0, 1, 2, 3]

"""Training the SEG net: random crops, sparse cross-entropy, Adam, early stopping on val loss."""

from __future__ import annotations

import functools
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np
import optax

from .augment import SEG_AUGMENT_MODES, seg_batch, seg_image_tensor
from .data import SEG_CLASSES, SegDataset
from .errors import UserError
from .loop import TrainResult, fit
from .losses import seg_cross_entropy
from .models import SEG_NUM_CLASSES, SEG_SIDE_MULTIPLE, init_seg, seg_forward
from .ops import JaxOps


@dataclass
class SegConfig:
    """SEG training settings (the CLI's flags)."""

    steps: int = 2000
    """Most optimiser steps; early stopping may end sooner."""
    batch: int = 8
    """Crops per step."""
    crop: int = 128
    """Crop side, px (a multiple of 8)."""
    lr: float = 1e-3
    """Adam learning rate."""
    eval_every: int = 100
    """Steps between validation passes."""
    patience: int = 8
    """Validation passes without improvement before stopping."""
    seed: int = 0
    """Seeds the initialisation (JAX) and the crops (numpy PCG64)."""
    augment: str = "basic"
    """Crop augmentation (`SEG_AUGMENT_MODES`): `basic` (quarter turns, a flip) or `paper` (the
    paper's flips, free rotation, shear and translation; `augment.seg_batch_paper`)."""


def _usable(image_hw: tuple[int, int]) -> tuple[int, int]:
    h, w = image_hw
    return h - h % SEG_SIDE_MULTIPLE, w - w % SEG_SIDE_MULTIPLE


def seg_metrics(params, images: np.ndarray, masks: np.ndarray, forward=None) -> dict:
    """Validation loss, pixel accuracy and per-class IoU over whole images.

    Images whose sides are not multiples of 8 are cropped to the largest such top-left window.
    A class absent from both truth and prediction has IoU null.
    """
    forward = forward or jax.jit(lambda p, x: seg_forward(JaxOps(), p, x))
    h, w = _usable(masks.shape[1:])
    confusion = np.zeros((SEG_NUM_CLASSES, SEG_NUM_CLASSES), np.int64)
    loss_sum = 0.0
    for image, mask in zip(images, masks):
        x = seg_image_tensor(np.ascontiguousarray(image[:h, :w]))
        truth = mask[:h, :w].astype(np.int32)
        logits = forward(params, x)
        loss_sum += float(seg_cross_entropy(logits, jnp.asarray(truth[None])))
        pred = np.asarray(jnp.argmax(logits[0], axis=0))
        confusion += np.bincount(
            truth.ravel() * SEG_NUM_CLASSES + pred.ravel(), minlength=SEG_NUM_CLASSES**2
        ).reshape(SEG_NUM_CLASSES, SEG_NUM_CLASSES)
    iou = {}
    for k, name in enumerate(SEG_CLASSES):
        union = confusion[k, :].sum() + confusion[:, k].sum() - confusion[k, k]
        iou[name] = None if union == 0 else float(confusion[k, k] / union)
    return {
        "val_loss": loss_sum / len(images),
        "pixel_accuracy": float(np.trace(confusion) / confusion.sum()),
        "iou": iou,
    }


@functools.lru_cache(maxsize=4)
def _compiled(lr: float):
    """Adam and the jitted step and forward pass for one learning rate (reused across runs)."""
    opt = optax.adam(lr)
    ops = JaxOps()

    def loss_fn(p, x, y):
        return seg_cross_entropy(seg_forward(ops, p, x), y)

    @jax.jit
    def step(p, state, x, y):
        loss, grads = jax.value_and_grad(loss_fn)(p, x, y)
        updates, state = opt.update(grads, state, p)
        return optax.apply_updates(p, updates), state, loss

    return opt, step, jax.jit(lambda p, x: seg_forward(ops, p, x))


def train_seg(data: SegDataset, cfg: SegConfig, log=None) -> TrainResult:
    """Trains the SEG net on `data` and returns the best-validation weights."""
    _, h, w = data.train.masks.shape
    if cfg.crop % SEG_SIDE_MULTIPLE != 0 or cfg.crop <= 0:
        raise UserError(f"--crop {cfg.crop}: must be a positive multiple of {SEG_SIDE_MULTIPLE}")
    if cfg.crop > min(h, w):
        raise UserError(
            f"--crop {cfg.crop}: larger than the training images ({h}x{w}) in {data.root / 'train' / 'images.npy'}"
        )
    vh, vw = _usable(data.val.masks.shape[1:])
    if vh == 0 or vw == 0:
        raise UserError(
            f"{data.root / 'val' / 'images.npy'}: images smaller than {SEG_SIDE_MULTIPLE}x{SEG_SIDE_MULTIPLE}"
        )
    for name, value in (
        ("--steps", cfg.steps),
        ("--batch", cfg.batch),
        ("--eval-every", cfg.eval_every),
        ("--patience", cfg.patience),
    ):
        if value <= 0:
            raise UserError(f"{name} {value}: must be positive")
    if cfg.augment not in SEG_AUGMENT_MODES:
        raise UserError(f"--augment {cfg.augment}: must be one of {', '.join(SEG_AUGMENT_MODES)}")

    rng = np.random.Generator(np.random.PCG64(cfg.seed))
    params = init_seg(jax.random.PRNGKey(cfg.seed))
    opt, step, forward = _compiled(cfg.lr)
    opt_state = opt.init(params)

    def next_batch(_i):
        return seg_batch(rng, data.train.images, data.train.masks, cfg.batch, cfg.crop, cfg.augment)

    def train_step(p, state, batch, _i):
        return step(p, state, *batch)

    def evaluate(p):
        return seg_metrics(p, data.val.images, data.val.masks, forward)

    return fit(
        params, opt_state, train_step, next_batch, evaluate, cfg.steps, cfg.eval_every, cfg.patience, log
    )

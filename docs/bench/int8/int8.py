#!/usr/bin/env python3
"""Static int8 quantisation of the shipped SEG and SIM-3 on ONNX Runtime, one thread: speed and
agreement with the f32 networks (issue 12, item 3: quantisation is allowed within 0.5 points of
SEG pixel accuracy and 1 point of ci-small TSR, if it is faster).

Usage: .venv/bin/python docs/bench/int8/int8.py CAL.mcap TEST.mcap
  CAL.mcap: a koala dataset whose frames calibrate the activations (every 28th, 32 frames);
  TEST.mcap: one whose frames are timed (every 45th, 20 frames).
It writes the quantised models to a temporary folder, prints one line a model and format, and
exits 0. Both QDQ and QOperator formats are tried (u8 activations, per-channel s8 weights).
SIM-3's inputs are synthetic one-hot blob patches, for its speed only; its agreement line is the
cosine to the f32 descriptors on those patches.
"""

import io
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import onnxruntime as ort
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from onnxruntime.quantization import (CalibrationDataReader, QuantFormat, QuantType,
                                      quant_pre_process, quantize_static)
from PIL import Image

MODELS = Path(__file__).resolve().parents[3] / "models"


def frames(path, step, limit):
    out = []
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for i, (_, _, _, msg) in enumerate(reader.iter_decoded_messages(topics=["/camera/image"])):
            if i % step:
                continue
            rgb = np.asarray(Image.open(io.BytesIO(msg.data)).convert("RGB"), dtype=np.float32) / 255.0
            out.append(rgb.transpose(2, 0, 1)[None])
            if len(out) >= limit:
                break
    return out


def blob_patches(n, rng):
    p = np.zeros((n, 4, 64, 64), np.float32)
    yy, xx = np.mgrid[:64, :64]
    for i in range(n):
        for _ in range(6):
            c = rng.integers(0, 4)
            cx, cy = rng.uniform(0, 64, 2)
            r = rng.uniform(3, 12)
            p[i, c][(xx - cx) ** 2 + (yy - cy) ** 2 < r * r] = 1
    return p


class Feed(CalibrationDataReader):
    def __init__(self, name, batches):
        self.it = iter([{name: b} for b in batches])

    def get_next(self):
        return next(self.it, None)


def session(path):
    o = ort.SessionOptions()
    o.intra_op_num_threads = 1
    o.inter_op_num_threads = 1
    return ort.InferenceSession(str(path), o, providers=["CPUExecutionProvider"])


def quantised(model, name, batches, tmp):
    pre = tmp / f"{model.stem}.pre.onnx"
    quant_pre_process(str(model), str(pre), skip_symbolic_shape=True)
    out = {}
    for fmt in (QuantFormat.QDQ, QuantFormat.QOperator):
        path = tmp / f"{model.stem}.{fmt.name}.onnx"
        quantize_static(str(pre), str(path), Feed(name, batches), quant_format=fmt, per_channel=True,
                        activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8)
        out[fmt.name] = path
    return out


def timed(sessions, name, inputs, reps=5):
    """Median ms per input of each session. The sessions take turns on every input, so that a
    change in the shared machine's load falls on all of them alike."""
    times = {k: [] for k in sessions}
    outs = {k: [] for k in sessions}
    for s in sessions.values():
        s.run(None, {name: inputs[0]})
    for rep in range(reps):
        for x in inputs:
            for k, s in sessions.items():
                t = time.perf_counter()
                y = s.run(None, {name: x})[0]
                times[k].append((time.perf_counter() - t) * 1e3)
                if rep == 0:
                    outs[k].append(y)
    return {k: float(np.median(v)) for k, v in times.items()}, {k: np.concatenate(v) for k, v in outs.items()}


def main():
    cal_path, test_path = sys.argv[1:3]
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        seg = MODELS / "seg.onnx"
        q = quantised(seg, "image", frames(cal_path, 28, 32), tmp)
        ms, outs = timed({"f32": session(seg), **{k: session(p) for k, p in q.items()}}, "image",
                         frames(test_path, 45, 20))
        ref = outs["f32"].argmax(1)
        for k in ms:
            agree = (outs[k].argmax(1) == ref).mean()
            print(f"SEG {k}: {ms[k]:.2f} ms a frame ({ms[k] / ms['f32']:.2f}x f32), "
                  f"argmax equal to f32's at {agree * 100:.2f} % of pixels")
        sim = MODELS / "sim-3.onnx"
        cal = blob_patches(256, rng)
        q = quantised(sim, "patch", [cal[i:i + 32] for i in range(0, 256, 32)], tmp)
        test = [blob_patches(32, rng) for _ in range(10)]
        ms, outs = timed({"f32": session(sim), **{k: session(p) for k, p in q.items()}}, "patch", test)
        for k in ms:
            cos = (outs[k] * outs["f32"]).sum(1)
            print(f"SIM-3 {k}: {ms[k]:.2f} ms per 32 patches ({ms[k] / ms['f32']:.2f}x f32), "
                  f"cosine to f32 min {cos.min():.4f}")


if __name__ == "__main__":
    main()

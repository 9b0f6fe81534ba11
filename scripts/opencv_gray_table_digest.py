"""SHA-256 of OpenCV's 8-bit RGB -> grey conversion of every colour.

The table holds cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY) of the colours 0xRRGGBB = 0 .. 2^24 - 1,
one byte each, in that order. localize/src/gray.rs commits the digest OpenCV 5.1 gives and
checks its own formula against it on every colour.

    .venv/bin/python scripts/opencv_gray_table_digest.py
"""

import hashlib

import cv2
import numpy as np


def main() -> None:
    v = np.arange(1 << 24, dtype=np.uint32)
    rgb = np.stack([(v >> 16) & 255, (v >> 8) & 255, v & 255], axis=1).astype(np.uint8)
    gray = cv2.cvtColor(rgb.reshape(4096, 4096, 3), cv2.COLOR_RGB2GRAY).reshape(-1)
    print(f"OpenCV {cv2.__version__}: {hashlib.sha256(gray.tobytes()).hexdigest()}")


if __name__ == "__main__":
    main()

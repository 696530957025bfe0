"""Decoding an image file's bytes, with the reason in plain words when it cannot be done."""

from __future__ import annotations

import cv2
import numpy as np


def decode_image(data) -> np.ndarray:
    """The image (its own bit depth and channels) of an encoded file's bytes. Raises ValueError
    saying why not: OpenCV returns None for a damaged file but raises for one whose header
    declares more pixels than it decodes, and memory can run out on a large one."""
    buf = np.frombuffer(data, np.uint8) if isinstance(data, (bytes, bytearray, memoryview)) else data
    if not buf.size:
        raise ValueError("the file is empty")
    try:
        img = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    except cv2.error as exc:
        if "MAX_IMAGE_PIXELS" in str(exc):
            raise ValueError("its header declares more pixels than can be decoded (at most 2^30, "
                             "about 32768 x 32768)") from None
        raise ValueError("the file is damaged or not an image (the decoder gave up on it)") from None
    except MemoryError:
        raise ValueError("it is too large to hold in memory") from None
    if img is None or img.size == 0:
        raise ValueError("the file is damaged or not an image")
    return img

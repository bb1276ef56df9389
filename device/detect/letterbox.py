"""Letterbox an image into the network input and map boxes back: the same recipe as training.

train/data.py resizes keeping the aspect ratio (INTER_AREA when shrinking, INTER_LINEAR when enlarging),
centres the result with floor((size - side) / 2) px of padding and fills the rest with gray 114.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class Letterbox:
    """How an original image was placed into the network input: input px = original px * scale + pad."""

    scale: float
    pad_x_px: int
    pad_y_px: int
    orig_hw: tuple[int, int]

    def boxes_to_original(self, boxes_xyxy: np.ndarray) -> np.ndarray:
        """Input-px boxes -> original-image px, clipped to the image."""
        b = np.array(boxes_xyxy, dtype=np.float64, copy=True).reshape(-1, 4)
        b[:, [0, 2]] = (b[:, [0, 2]] - self.pad_x_px) / self.scale
        b[:, [1, 3]] = (b[:, [1, 3]] - self.pad_y_px) / self.scale
        h, w = self.orig_hw
        b[:, [0, 2]] = b[:, [0, 2]].clip(0, w)
        b[:, [1, 3]] = b[:, [1, 3]].clip(0, h)
        return b


def letterbox(image: np.ndarray, input_hw: tuple[int, int], color: tuple[int, int, int] = (114, 114, 114),
              stride: int | None = None) -> tuple[np.ndarray, Letterbox]:
    """Fit `image` (H x W x 3) into input_hw keeping its aspect ratio, centred, padded with `color`.

    With `stride`, the padded size is the smallest stride multiple that holds the resized image (for runtimes
    that take any size) instead of exactly input_hw.
    """
    h, w = image.shape[:2]
    H, W = int(input_hw[0]), int(input_hw[1])
    r = min(H / h, W / w)
    new_w, new_h = max(1, round(w * r)), max(1, round(h * r))
    if (new_w, new_h) != (w, h):
        image = cv2.resize(image, (new_w, new_h), interpolation=cv2.INTER_AREA if r < 1 else cv2.INTER_LINEAR)
    if stride:
        H, W = -(-new_h // stride) * stride, -(-new_w // stride) * stride
    pad_x, pad_y = (W - new_w) // 2, (H - new_h) // 2
    out = np.empty((H, W, 3), np.uint8)
    out[:] = np.asarray(color, np.uint8)
    out[pad_y:pad_y + new_h, pad_x:pad_x + new_w] = image
    return out, Letterbox(r, pad_x, pad_y, (h, w))

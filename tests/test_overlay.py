"""The overlay's text: drawn once, on a backing box, at a size that follows the image."""

from __future__ import annotations

import numpy as np

from applepheno.device.measure.overlay import draw_label


def test_label_is_drawn_once_on_a_backing_box():
    img = np.full((200, 400, 3), 180, np.uint8)
    h = draw_label(img, "trunk: 30 mm (measured)", 20, 60, 0.8, (255, 255, 255))
    changed = np.argwhere(np.any(img != 180, axis=2))
    y0, x0 = changed.min(0)
    y1, x1 = changed.max(0)
    assert y1 - y0 + 1 == h  # once: a second copy a little apart would spill out of the one box
    box = img[y0:y1 + 1, x0:x1 + 1]
    assert np.median(box) < 100  # the backing darkens the background behind the text
    white = np.all(box > 230, axis=2)
    assert white.sum() > 50  # the text itself, in its colour


def test_label_size_follows_the_scale():
    small, large = (np.full((300, 1200, 3), 90, np.uint8) for _ in range(2))
    h_small = draw_label(small, "height: 2141 mm", 10, 100, 0.5, (255, 255, 255))
    h_large = draw_label(large, "height: 2141 mm", 10, 200, 1.5, (255, 255, 255))
    assert 2.3 < h_large / h_small < 3.7

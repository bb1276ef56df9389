"""What part of the photo the detector is shown: a landscape photo by its centre, in the portrait frame.

The detector was trained on upright portrait frames, where the tree fills the frame's height. A landscape
photo of the same tree is wider than tall, so the whole frame letterboxed (or turned) into the detector's
input shows the tree at three quarters of that size, with the neighbours beside it. The target stands in the
middle of the view (the paper's capture rule, section 2.1), so the detector is shown the centre of a landscape
photo cut to the portrait frame's aspect: the tree at the size it was trained on, at the same input cost.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

VIEWS = ("centre", "whole")
PORTRAIT_W_OVER_H = 3 / 4  # the portrait frame of the shipped detectors (1280 x 960, 960 x 736, 640 x 480)


def centre_columns(height_px: int, width_px: int, w_over_h: float = PORTRAIT_W_OVER_H) -> tuple[int, int]:
    """Columns [x0, x1) of the portrait-aspect band in the middle of a landscape image; the whole width else."""
    band = int(round(height_px * w_over_h))
    if width_px <= band:
        return 0, width_px
    x0 = (width_px - band) // 2
    return x0, x0 + band


def detect_view(detector, image: np.ndarray, view: str = "centre") -> list:
    """The detector's boxes on `image` (in its px), shown whole or, for a landscape image, by its centre.

    Only a detector that reads the pixels (one with a model `spec`) is shown a crop; a detector that knows
    the boxes already (the simulator's true boxes) is asked for the whole image.
    """
    if view not in VIEWS:
        raise ValueError(f"view must be one of {VIEWS}, not {view!r}")
    h, w = image.shape[:2]
    spec = getattr(detector, "spec", None)
    if view == "whole" or w <= h or spec is None:
        return detector(image)
    in_h, in_w = spec.input_hw
    x0, x1 = centre_columns(h, w, min(in_h, in_w) / max(in_h, in_w))
    dets = detector(np.ascontiguousarray(image[:, x0:x1]))
    return [replace(d, box=(d.box[0] + x0, d.box[1], d.box[2] + x0, d.box[3])) for d in dets]

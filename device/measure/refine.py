"""Edge-based widths of the trunk and the graft union, at the working resolution.

A detector box is a few px too wide or narrow, and a trunk is only ~6 px wide in the detector's 640 px
input: box widths alone would cost tens of percent of diameter. The stem's two silhouette edges are
strong and straight, so averaging the across-trunk intensity profile over a band of rows (aligned with
the trunk's lean) and locating the two edges at sub-pixel precision gives the width far better.

In colour, the profile is each pixel's colour projected on the line from the background's mean colour to
the stem's: brown bark against green grass can have the same brightness, and grey threw that contrast
away. On the tuning pairs this took the trunk's edge reading from 9.4-9.8 % to 5.5-5.6 % mean error in px,
but on default-look test trees it put an edge inside the shaded bark of some stems that grey reads well,
so the pipeline reads colour where grey finds no edge pair (docs/experiments.md, "Stem edges in colour,
and one stem per tree").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class EdgeWidth:
    width_px: float | None  # horizontal distance between the two silhouette edges, input px
    center_x_px: float | None
    ok: bool
    reason: str | None = None
    contrast: float = 0.0  # weaker edge's gradient / profile noise


def _subpixel_peak(g: np.ndarray, i: int) -> float:
    if 0 < i < len(g) - 1:
        a, b, c = g[i - 1], g[i], g[i + 1]
        den = a - 2 * b + c
        if den != 0:
            return i + 0.5 * (a - c) / den
    return float(i)


def _stem_contrast(profile: np.ndarray, xs: np.ndarray, expected_width_px: float, half_span: float) -> np.ndarray:
    """A colour profile (n, 3) as one number per position: the projection on background -> stem colour."""
    core = profile[np.abs(xs) <= 0.2 * expected_width_px].mean(axis=0)
    outer = profile[np.abs(xs) >= half_span - 0.15 * expected_width_px - 3].mean(axis=0)
    axis = core - outer
    norm = float(np.linalg.norm(axis))
    # no colour difference at all: fall back to the luma weights (BGR)
    axis = axis / norm if norm > 1e-6 else np.array([0.114, 0.587, 0.299])
    return profile @ axis


def stem_width(image: np.ndarray, center_x_px: float, center_y_px: float, expected_width_px: float,
               band_height_px: float, lean_deg: float = 0.0, lean_sign: float = 1.0,
               search_factor: float = 1.8, min_contrast: float = 3.0) -> EdgeWidth:
    """Width of a near-vertical stem at row `center_y_px` from its two silhouette edges.

    The band of rows is sheared by the lean so the stem stands straight in it; rows are averaged into one
    profile across the stem, and the edges are the strongest rising and falling gradients on either side
    of the centre, refined by a parabola. `lean_sign` is +1 when the stem's top leans to +x. `image` is grey
    (H, W) or BGR (H, W, 3).
    """
    h, w = image.shape[:2]
    half_span = search_factor * expected_width_px / 2 + 3
    t = math.tan(math.radians(lean_deg)) * lean_sign
    y0 = int(round(center_y_px - band_height_px / 2))
    y1 = int(round(center_y_px + band_height_px / 2))
    y0, y1 = max(0, y0), min(h, max(y0 + 1, y1))
    if y1 - y0 < 2:
        return EdgeWidth(None, None, False, "band outside the image")
    xs = np.arange(-half_span, half_span + 1.0, 1.0, dtype=np.float32)
    ys = np.arange(y0, y1, dtype=np.float32)
    # The stem's centre on row y moves by -(y - yc) * tan(lean): a top leaning to +x sits to the right.
    cx_rows = center_x_px - (ys - center_y_px) * t
    map_x = (cx_rows[:, None] + xs[None, :]).astype(np.float32)
    map_y = np.repeat(ys[:, None], len(xs), axis=1).astype(np.float32)
    x_lo, x_hi = float(map_x.min()), float(map_x.max())
    if x_lo < 0 or x_hi > w - 1:
        return EdgeWidth(None, None, False, "stem too close to the image edge")
    # Only the band's own pixels are converted: the whole photo in float32 cost ~10 ms a probe at 12 MP.
    # Shifting float32 map values by whole pixels is exact, so the samples are those of the full image.
    c0, c1 = int(math.floor(x_lo)), min(w, int(math.floor(x_hi)) + 2)
    crop = image[y0:y1, c0:c1].astype(np.float32)
    strip = cv2.remap(crop, map_x - np.float32(c0), map_y - np.float32(y0), cv2.INTER_LINEAR)
    profile = strip.mean(axis=0)
    if profile.ndim == 2:
        profile = _stem_contrast(profile, xs, expected_width_px, half_span)
    profile = cv2.GaussianBlur(profile[None, :].astype(np.float32), (0, 0), 0.8).ravel()
    grad = np.gradient(profile)
    c = len(xs) // 2
    # Edges must lie at least a quarter of the expected width from the centre on each side.
    inner = max(1, int(expected_width_px * 0.25))
    left, right = grad[: c - inner + 1], grad[c + inner:]
    if len(left) < 3 or len(right) < 3:
        return EdgeWidth(None, None, False, "stem too narrow to resolve")
    noise = float(np.median(np.abs(np.diff(grad)))) + 1e-3
    best = None
    for sign in (1.0, -1.0):  # stem darker (falling then rising) or lighter than its background
        li = int(np.argmax(-sign * left))
        ri = int(np.argmax(sign * right))
        strength = min(-sign * left[li], sign * right[ri])
        if best is None or strength > best[0]:
            best = (strength, li, ri)
    strength, li, ri = best
    if strength / noise < min_contrast:
        return EdgeWidth(None, None, False, "edges too weak", strength / noise)
    xl = _subpixel_peak(grad, li)
    xr = _subpixel_peak(grad, c + inner + ri)
    width = xr - xl
    centre = center_x_px - half_span + (xl + xr) / 2
    return EdgeWidth(float(width), float(centre), True, None, strength / noise)

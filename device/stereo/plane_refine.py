"""A plane's disparity refined on the photos' own pixels, past what the dense map resolves.

SGBM's sub-pixel step locks its disparities towards whole map cells: on a ground plane, whose disparity
grows steadily row by row, the map reads a staircase, flat for a map pixel of disparity and then jumping a
whole one (on 16 MP tuning pairs: +-0.35 virtual px, a period of about 200 rows). A plane fitted to a
stretch of rows that spans one or two steps gets its row slope wrong by a third or more, and the slope is
what places the horizon, so the phone's pitch read from the ground was 15-20 degrees off on some trees. At
64 MP the map's cells are twice as coarse and the staircase is +-1 px.

The plane is therefore refined by direct alignment: the ultra-wide image, warped by the plane's
disparity d(x, y) = a x + b y + c along the baseline, is made to agree with the main image over the
ground's pixels (Gauss-Newton on a, b, c and a gain and offset of brightness, with Tukey weights so that
weeds, posts and stray leaves in the region count for nothing). It starts from the map's plane, which is
within about a map cell everywhere, inside the pull of a lightly blurred image: started half a pixel off in
slope or offset, it lands on one plane (a Middlebury wall, tests/test_plane_refine.py).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

BLUR_SIGMA_PX = 1.0  # virtual px; 0.5-1.5 and coarse-to-fine gave the same minimum on the tuning trees
ITERATIONS = 12
MIN_SAMPLES = 400
TUKEY_C = 4.685  # x the robust residual scale: Tukey's usual constant
MIN_NCC = 0.5  # one ground seen twice correlates at 0.94-0.96 (16 MP tuning trees); unrelated textures near 0
MAX_CHANGE_PX = 1.5  # refused where the refined plane leaves the map's by more than this anywhere in the region


@dataclass(frozen=True)
class PlaneRefinement:
    plane: tuple[float, float, float] | None  # d = a x + b y + c (virtual px), None when refused
    rms: float | None  # the weighted photometric rms at the end, grey levels
    samples: int
    reason: str | None = None
    ncc: float | None = None  # main against the warped ultra-wide over the samples, at the refined plane


def _grey(img: np.ndarray) -> np.ndarray:
    g = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
    return g.astype(np.float32)


def _sample(img: np.ndarray, x: np.ndarray, y: np.ndarray, border: float = 0.0) -> np.ndarray:
    """Bilinear samples of img at float coordinates; remap takes maps under 32767 a side, so they are folded."""
    n = x.size
    cols = 1024
    rows = -(-n // cols)
    mx = np.full(rows * cols, -1e4, np.float32)
    my = np.full(rows * cols, -1e4, np.float32)
    mx[:n], my[:n] = x, y
    out = cv2.remap(img, mx.reshape(rows, cols), my.reshape(rows, cols), cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_CONSTANT, borderValue=border)
    return out.ravel()[:n].astype(np.float64)


def refine_plane(main_virtual: np.ndarray, uw_virtual: np.ndarray, baseline_dir: Sequence[float],
                 plane: tuple[float, float, float], xs_px: np.ndarray, ys_px: np.ndarray,
                 blur_sigma_px: float = BLUR_SIGMA_PX) -> PlaneRefinement:
    """The plane d = a x + b y + c re-fitted so that the ultra-wide at p - d(p) * baseline_dir matches
    the main image at p, over the sample points (xs_px, ys_px) in virtual px; both images virtual."""
    xs = np.asarray(xs_px, np.float64).ravel()
    ys = np.asarray(ys_px, np.float64).ravel()
    if xs.size < MIN_SAMPLES:
        return PlaneRefinement(None, None, int(xs.size), f"too few ground pixels to refine ({xs.size})")
    bx, by = (float(v) for v in baseline_dir)
    norm = float(np.hypot(bx, by))
    bx, by = bx / norm, by / norm
    # only the rectangle the samples and their matches touch is blurred and differentiated
    a0, b0, c0 = plane
    d0 = a0 * xs + b0 * ys + c0
    reach = float(np.max(np.abs(d0))) + 2 * MAX_CHANGE_PX + 4 * blur_sigma_px + 2
    h, w = main_virtual.shape[:2]
    x1, y1 = max(0, int(xs.min() - reach)), max(0, int(ys.min() - reach))
    x2, y2 = min(w, int(xs.max() + reach) + 1), min(h, int(ys.max() + reach) + 1)
    main = cv2.GaussianBlur(_grey(main_virtual[y1:y2, x1:x2]), (0, 0), blur_sigma_px)
    uw = cv2.GaussianBlur(_grey(uw_virtual[y1:y2, x1:x2]), (0, 0), blur_sigma_px)
    gx = cv2.Sobel(uw, cv2.CV_32F, 1, 0, ksize=3) / 8.0
    gy = cv2.Sobel(uw, cv2.CV_32F, 0, 1, ksize=3) / 8.0
    px, py = (xs - x1).astype(np.float32), (ys - y1).astype(np.float32)
    ref = _sample(main, px, py)
    # centred, scaled coordinates keep the normal equations well conditioned
    mx, my = xs.mean(), ys.mean()
    sx, sy = max(xs.std(), 1.0), max(ys.std(), 1.0)
    u, v = (xs - mx) / sx, (ys - my) / sy
    # the plane in those coordinates: d = p0 u + p1 v + p2
    p = np.array([a0 * sx, b0 * sy, a0 * mx + b0 * my + c0])
    gain, offset = 1.0, 0.0  # the two cameras' exposure and response differ
    rms = None
    for _ in range(ITERATIONS):
        d = p[0] * u + p[1] * v + p[2]
        wx, wy = px - d * bx, py - d * by
        val = _sample(uw, wx, wy, np.nan)
        ix, iy = _sample(gx, wx, wy), _sample(gy, wx, wy)
        ok = np.isfinite(val)
        res = np.where(ok, val - gain * ref - offset, 0.0)
        scale = 1.4826 * float(np.median(np.abs(res[ok]))) + 1e-6
        t = res / (TUKEY_C * scale)
        weights = np.where(ok & (np.abs(t) < 1), (1 - t * t) ** 2, 0.0)
        if weights.sum() < MIN_SAMPLES / 4:
            return PlaneRefinement(None, None, int(xs.size), "the ground does not match between the photos")
        rms = float(np.sqrt(np.sum(weights * res * res) / weights.sum()))
        gd = -(ix * bx + iy * by)  # d(val)/d(disparity): the match moves against the baseline
        jac = np.column_stack([gd * u, gd * v, gd, -ref, -np.ones_like(ref)])
        jw = jac * weights[:, None]
        step, *_ = np.linalg.lstsq(jw.T @ jac, -(jw.T @ res), rcond=None)
        p += step[:3]
        gain += step[3]
        offset += step[4]
        if np.max(np.abs(step[:3] * [np.abs(u).max(), np.abs(v).max(), 1.0])) < 1e-3:
            break
    d = p[0] * u + p[1] * v + p[2]
    val = _sample(uw, px - d * bx, py - d * by, np.nan)
    ok = np.isfinite(val)
    ncc = float(np.corrcoef(val[ok], ref[ok])[0, 1]) if ok.sum() >= MIN_SAMPLES else 0.0
    if not ncc >= MIN_NCC:
        return PlaneRefinement(None, rms, int(xs.size), f"the ground does not match between the photos (NCC {ncc:.2f})",
                               ncc)
    a, b = p[0] / sx, p[1] / sy
    c = p[2] - a * mx - b * my
    change = np.abs((a - a0) * xs + (b - b0) * ys + (c - c0))
    if not np.isfinite(change).all() or float(change.max()) > MAX_CHANGE_PX:
        return PlaneRefinement(None, rms, int(xs.size), "the refined ground plane left the dense map's", ncc)
    return PlaneRefinement((float(a), float(b), float(c)), rms, int(xs.size), None, ncc)

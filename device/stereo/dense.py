"""Dense disparity of the virtual pair at reduced resolution: where things are, without the detector.

Template matching gives one disparity per detection box, so it can only confirm what the detector found.
A dense map of the whole view says on its own which pixels are near (the target tree, its stem, the ground
at its foot) and which are far (the next row, the hedge, the sky): that is what lets measuring check
that a part belongs to the tree the phone was pointed at.

OpenCV's semi-global matcher expects a pair whose epipolar lines are image rows, with the left image's
point at x and the right one's at x - d. In the virtual pair a point's ultra-wide image lies at
p - d * baseline_dir, so the pair is turned (transposed and/or mirrored) until baseline_dir is +x, the
main image playing the left one. The map is computed at 1/step of the virtual resolution, where a 64 MP
tree takes about a quarter of a second on two cores, and is turned back, in virtual-image pixels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

DEFAULT_STEP = 4  # virtual px per map cell
BLOCK_PX = 5


@dataclass(frozen=True)
class DenseDisparity:
    """disparity_px[r, c] is the disparity (virtual px) of the virtual-image cell at (x0 + c*step, y0 + r*step)."""

    disparity_px: np.ndarray  # float32, NaN where SGBM found no unique match
    step: int
    origin_px: tuple[int, int]  # virtual-image px of cell (0, 0)
    focal_px: float
    baseline_mm: float
    offset_px: float = 0.0  # a calibration's disparity at infinity, subtracted before depth

    def depth_mm(self, disparity_px: np.ndarray | float) -> np.ndarray | float:
        d = np.asarray(disparity_px, dtype=float) - self.offset_px
        with np.errstate(divide="ignore", invalid="ignore"):
            out = np.where(d > 0, self.focal_px * self.baseline_mm / d, np.nan)
        return float(out) if out.ndim == 0 else out

    def disparity_from_depth(self, depth_mm: float) -> float:
        return self.focal_px * self.baseline_mm / depth_mm + self.offset_px

    def cells(self, box_px: tuple[float, float, float, float]) -> tuple[slice, slice]:
        """Row and column slices of the map cells inside a virtual-image box (clipped to the map)."""
        x0, y0 = self.origin_px
        h, w = self.disparity_px.shape
        c1 = int(np.clip(math.floor((box_px[0] - x0) / self.step), 0, w))
        c2 = int(np.clip(math.ceil((box_px[2] - x0) / self.step), 0, w))
        r1 = int(np.clip(math.floor((box_px[1] - y0) / self.step), 0, h))
        r2 = int(np.clip(math.ceil((box_px[3] - y0) / self.step), 0, h))
        return slice(r1, r2), slice(c1, c2)

    def window(self, box_px: tuple[float, float, float, float]) -> np.ndarray:
        """The finite disparities inside a virtual-image box, flattened."""
        rows, cols = self.cells(box_px)
        d = self.disparity_px[rows, cols]
        return d[np.isfinite(d)]


def _turn_code(baseline_dir: tuple[float, float]) -> tuple[bool, bool]:
    """(transpose, mirror): the turn that takes baseline_dir to +x (the dominant axis; residual slant is small)."""
    bx, by = baseline_dir
    if abs(by) > abs(bx):
        return True, by < 0
    return False, bx < 0


def _turn(img: np.ndarray, transpose: bool, mirror: bool) -> np.ndarray:
    if transpose:
        img = img.T
    if mirror:
        img = img[:, ::-1]
    return np.ascontiguousarray(img)


def _unturn(img: np.ndarray, transpose: bool, mirror: bool) -> np.ndarray:
    if mirror:
        img = img[:, ::-1]
    if transpose:
        img = img.T
    return np.ascontiguousarray(img)


def _grey_reduced(img: np.ndarray, step: int) -> np.ndarray:
    g = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if img.ndim == 3 else img
    return cv2.resize(g, None, fx=1.0 / step, fy=1.0 / step, interpolation=cv2.INTER_AREA)


def dense_disparity(main_virtual: np.ndarray, uw_virtual: np.ndarray, baseline_dir: tuple[float, float],
                    focal_px: float, baseline_mm: float, min_disp_px: float, max_disp_px: float,
                    step: int = DEFAULT_STEP, crop_px: tuple[float, float, float, float] | None = None,
                    offset_px: float = 0.0) -> DenseDisparity:
    """SGBM disparity of the virtual pair (both images at the virtual resolution) within [min, max] px.

    crop_px: (x1, y1, x2, y2) of the virtual image to compute, e.g. around the target; default the whole view.
    """
    h, w = main_virtual.shape[:2]
    x1, y1, x2, y2 = crop_px or (0, 0, w, h)
    x1, y1 = max(0, int(x1)) // step * step, max(0, int(y1)) // step * step
    x2, y2 = min(w, int(math.ceil(x2))), min(h, int(math.ceil(y2)))
    transpose, mirror = _turn_code(baseline_dir)
    left = _turn(_grey_reduced(main_virtual[y1:y2, x1:x2], step), transpose, mirror)
    right = _turn(_grey_reduced(uw_virtual[y1:y2, x1:x2], step), transpose, mirror)
    lo = int(math.floor(min_disp_px / step))
    n = max(16, int(math.ceil((max_disp_px / step - lo) / 16.0)) * 16)
    sgbm = cv2.StereoSGBM_create(minDisparity=lo, numDisparities=n, blockSize=BLOCK_PX,
                                 P1=8 * BLOCK_PX * BLOCK_PX, P2=32 * BLOCK_PX * BLOCK_PX, uniquenessRatio=10,
                                 speckleWindowSize=100, speckleRange=2, mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY)
    raw = sgbm.compute(left, right)
    disp = raw.astype(np.float32) / 16.0
    # below the range is SGBM's "no match"; at either end of it SGBM clamps what it could not resolve
    # (sky, blank walls): neither is a depth
    disp[(raw <= lo * 16) | (raw >= (lo + n - 1) * 16)] = np.nan
    # the leftmost n columns can only match outside the right image: SGBM leaves them unreliable
    disp[:, : lo + n] = np.nan
    disp = _unturn(disp, transpose, mirror) * step
    return DenseDisparity(disp, step, (x1, y1), float(focal_px), float(baseline_mm), float(offset_px))


def near_mode_disparity(values_px: np.ndarray, window: float = 0.15, min_share: float = 0.08,
                        min_cells: int = 40) -> tuple[float | None, float]:
    """The nearest well-supported disparity of a region: (disparity, the share of cells within +-window of it).

    A target tree's box holds its canopy and, through the gaps, the rows and the hedge behind, which may fill
    most of it. The canopy has depth of its own (a crown is about a metre thick), so support is counted in a
    window of +-15 % of depth around each candidate, and the canopy is the nearest peak of that support that
    holds at least min_share of the region. Wires and stray mismatches nearer than the tree hold far less.
    """
    v = np.asarray(values_px, dtype=float)
    v = np.sort(v[np.isfinite(v) & (v > 0)])
    if v.size < min_cells:
        return None, 0.0
    lv = np.log(v)
    grid = np.arange(lv[0], lv[-1] + 0.01, 0.01)
    support = (np.searchsorted(lv, grid + window, "right") - np.searchsorted(lv, grid - window, "left")) / v.size
    peaks = [i for i in range(grid.size) if support[i] >= min_share
             and support[i] >= support[max(0, i - 1)] and support[i] >= support[min(grid.size - 1, i + 1)]]
    if not peaks:
        return None, float(support.max())
    g = grid[max(peaks)]
    sel = v[np.abs(lv - g) <= window]
    return float(np.median(sel)), float(sel.size / v.size)

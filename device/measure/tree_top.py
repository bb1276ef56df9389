"""The tree's top from the stereo pair: the highest patch of the whole-tree box at the stem's disparity.

The detector's whole-tree box is loose at the top: on 60 tuning trees it starts 200-900 main-photo px above
the tree, in empty sky, and every height error over 12 % was such an overestimate. The pair says where the
tree is: leaves and branches match at the stem's disparity, the sky does not match at all (no texture) and
the hills, rows and posts behind match at smaller disparities. So the box is scanned downwards in rows of
square patches, and the first row holding `min_hits` patches matched at the stem's disparity is the top.
Trellis wires run in the row's plane, at the stem's depth: a patch whose texture has one direction only (a
line) is skipped. The scan only ever lowers the top; a box cut short stays as it is.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from applepheno.device.stereo.matching import match_box


@dataclass(frozen=True)
class TopOptions:
    patch_frac: float = 0.04  # patch side / box height ...
    min_patch_px: int = 24  # ... within these bounds (virtual px)
    max_patch_px: int = 96
    scan_frac: float = 0.5  # scan at most this top part of the box
    side_frac: float = 0.1  # leave this share of the box width out on each side (neighbours' branches)
    disparity_tol: float = 0.15  # |d - d_stem| within this share of d_stem (at least 1 px) is the tree
    min_hits: int = 2  # patches at the stem's disparity a row needs to be the tree's top
    min_std: float = 4.0  # grey-level std below this: sky, no match to try
    min_corner_ratio: float = 0.05  # structure tensor's small / large eigenvalue below this: a line (a wire)
    # The scan steps by half a patch, so the row found is up to that far above the tree's top. "scan" goes
    # back over the last half step in eighths of a patch; "edge" then puts the top at the first textured row
    # of the patches that matched (sky has none); "" keeps the half-step row.
    fine: str = ""
    edge_frac: float = 0.1  # a row is textured at this share of the patch's most textured row's gradient energy


@dataclass(frozen=True)
class TreeTop:
    """The top row found (virtual px), or None with the reason."""

    y_px: float | None
    patch_px: int
    rows_scanned: int
    matches_tried: int
    reason: str | None = None


def _two_dimensional(patch: np.ndarray, min_ratio: float) -> bool:
    gx = cv2.Sobel(patch, cv2.CV_32F, 1, 0)
    gy = cv2.Sobel(patch, cv2.CV_32F, 0, 1)
    a, b, c = float((gx * gx).sum()), float((gy * gy).sum()), float((gx * gy).sum())
    half = (a + b) / 2
    root = np.sqrt(max(half * half - (a * b - c * c), 0.0))
    large, small = half + root, half - root
    return large > 0 and small / large >= min_ratio


def find_tree_top(main_img: np.ndarray, target_img: np.ndarray, box: tuple[float, float, float, float],
                  stem_disparity_px: float, baseline_dir: tuple[float, float], min_disp_px: float,
                  max_disp_px: float, opts: TopOptions = TopOptions()) -> TreeTop:
    """Scan `box` (virtual px) of the rectified pair downwards for the first row of tree patches."""
    if opts.fine not in ("", "scan", "edge"):
        raise ValueError(f"TopOptions.fine {opts.fine!r}: expected '', 'scan' or 'edge'")
    x1, y1, x2, y2 = box
    h, w = y2 - y1, x2 - x1
    p = int(np.clip(opts.patch_frac * h, opts.min_patch_px, opts.max_patch_px))
    step = max(1, p // 2)
    tol = max(1.0, opts.disparity_tol * stem_disparity_px)
    xs = range(max(0, int(x1 + opts.side_frac * w)), int(x2 - opts.side_frac * w - p) + 1, step)
    y0 = y = max(0, int(round(y1)))
    band = main_img[y0:int(y1 + opts.scan_frac * h) + p]  # only the scanned rows need grey levels
    gray = band if band.ndim == 2 else cv2.cvtColor(band, cv2.COLOR_BGR2GRAY)
    tried = 0

    def row_hits(y: int) -> list[int]:
        nonlocal tried
        hits = []
        for x in xs:
            patch = gray[y - y0:y - y0 + p, x:x + p].astype(np.float32)
            if patch.shape != (p, p) or patch.std() < opts.min_std:
                continue
            if not _two_dimensional(patch, opts.min_corner_ratio):
                continue
            tried += 1
            m = match_box(main_img, target_img, (x, y, x + p, y + p), baseline_dir=baseline_dir,
                          min_disp_px=min_disp_px, max_disp_px=max_disp_px)
            if m.ok and abs(m.disparity_px - stem_disparity_px) <= tol:
                hits.append(x)
                if len(hits) >= opts.min_hits:
                    break
        return hits

    rows = 0
    while y + p <= main_img.shape[0] and y < y1 + opts.scan_frac * h:
        rows += 1
        hits = row_hits(y)
        if len(hits) >= opts.min_hits:
            if opts.fine and y > y0:
                fine_step = max(1, p // 8)
                for yf in range(y - step + fine_step, y, fine_step):
                    finer = row_hits(yf)
                    if len(finer) >= opts.min_hits:
                        y, hits = yf, finer
                        break
            top = float(y)
            if opts.fine == "edge":
                top += float(np.median([_first_textured_row(gray[y - y0:y - y0 + p, x:x + p], opts.edge_frac)
                                        for x in hits]))
            return TreeTop(top, p, rows, tried)
        y += step
    return TreeTop(None, p, rows, tried, "no row of patches at the stem's disparity in the scanned part")


def _first_textured_row(patch: np.ndarray, frac: float) -> int:
    """The first row of `patch` whose gradient energy reaches `frac` of its most textured row's."""
    g = cv2.GaussianBlur(patch.astype(np.float32), (3, 3), 0)
    energy = (np.abs(cv2.Sobel(g, cv2.CV_32F, 1, 0)) + np.abs(cv2.Sobel(g, cv2.CV_32F, 0, 1))).mean(axis=1)
    energy = np.convolve(energy, np.ones(3) / 3, mode="same")  # one noisy row is not an edge
    ref = float(energy.max())  # the patch matched, so it holds tree: its most textured rows are
    above = np.nonzero(energy >= frac * ref)[0]
    return int(above[0]) if above.size and ref > 0 else 0

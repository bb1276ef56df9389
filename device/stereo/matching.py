"""Matching detected objects from the main image into the virtual-focal ultra-wide image (paper section 2.5).

The pair reaching this module is rectified and shares one pixel focal, so an object's ultra-wide image lies
at p_main - d * baseline_dir with d > 0. Each box becomes a template that is searched for only along that
direction, in a band a few px wide across it (residual misalignment), and only over the disparities a
plausible depth range allows (`disparity_range_px`).

Why coarse-to-fine: at 2-3.5 m a 12 mm baseline with a ~5000 px focal leaves 17-30 px of disparity, so depth
accuracy is decided by the sub-pixel peak. The whole disparity range is searched with a small copy of the
template (~32 x 32 px: cheap, and enough to pick the right peak and judge ambiguity); the peak is then refined
a few px around it at the working scale (templates up to ~128 x 128 px), where the sub-pixel estimate is made.

Sub-pixel peak: a parabola through three integer NCC samples is biased toward integer positions ("pixel
locking") because a real texture's NCC peak is not a parabola. We climb to the true maximum instead: the
strip is interpolated (Keys cubic) at the current estimate +- 1/2 px, a parabola through those NCC samples
moves the estimate, then again at +- 1/4 px. With closer samples the vertex tends to the maximum whatever
the peak's shape (a third step at 1/8 px would be below float32 NCC resolution). On band-limited synthetic
shifts this takes the worst error from ~0.035 px (plain parabola) to ~0.003 px; `subpixel="parabola"`
keeps the plain fit for comparison.

Rejection (ok=False, reason): "template too small", "textureless" (flat template), "out of range" (the
search runs two samples past each end of the disparity range, and the NCC is still climbing where it, or
the image, ends; or the refined peak lies outside the range), "flat" (the NCC hardly changes along the
baseline: a plateau or a blunt peak, e.g. an edge parallel to the baseline), "low score", "ambiguous"
(another, separate peak nearly as good: repeated texture, or the wrong scene).

Score: zero-mean normalised cross-correlation (cv2.TM_CCOEFF_NORMED), in [-1, 1].
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

import cv2
import numpy as np

Box = tuple[float, float, float, float]

REASONS = ("template too small", "textureless", "out of range", "low score", "ambiguous", "flat")


# Template crops that keep a detection on its object. A trunk or graft box is the trunk plus background at
# its sides (often better textured than bark: on simulator pairs it pulled trunk disparity 0.65 px low,
# ~13 % of depth, and the centre half of the width removed that); a whole-tree box is mostly background,
# its centre mostly the tree's own trunk and canopy. A fruit box's corners are background: its inscribed
# square is matched (the pipeline's accuracy runs used these values).
CLASS_OPTIONS: dict[str, dict] = {
    "fruit": {"center_frac": (0.7, 0.7)},
    "graft": {"center_frac": (0.5, 0.8)},
    "trunk": {"center_frac": (0.5, 1.0)},
    "whole_tree": {"center_frac": (0.2, 0.5)},
}


@dataclass(frozen=True)
class MatchResult:
    """One box matched into the target image; every coordinate in the input images' px.

    disparity_px is the best candidate's disparity and is set even when the match is rejected (ok=False),
    for diagnostics; it is None only when no candidate could be evaluated. Use it for depth only when ok.
    score is the NCC at the refined peak; second_score the best NCC of a separate peak anywhere in the
    disparity range at the search level (-1 when there is none); peak_sharpness the NCC drop one working px
    to either side of the peak (how well the peak pins the disparity down).
    """

    disparity_px: float | None
    score: float
    second_score: float
    peak_sharpness: float
    ok: bool
    reason: str | None
    template_box: Box  # the pixels actually used as the template (clipped, centre-cropped)
    matched_box: Box  # template_box where it was found in the target image
    scale: float  # working scale of the final (sub-pixel) level
    cross_px: float = 0.0  # offset across the baseline, along baseline_dir turned +90 deg (misalignment)


@dataclass(frozen=True)
class MatchOptions:
    min_score: float = 0.6  # NCC below this at the refined peak: "low score"
    ambiguity_margin: float = 0.05  # a separate peak within this of the best: "ambiguous" ...
    ambiguity_ratio: float = 1.5  # ... or one whose NCC deficit 1 - s is below this times the best's
    min_prominence: float = 0.03  # a bump must stand this far above the valley to count as a separate peak
    min_sharpness: float = 0.002  # NCC drop at +-1 working px below this (/ (target_upsample / 2)^2): "flat"
    min_template_px: int = 4  # shorter template side at the working scale
    min_template_std: float = 2.0  # template intensity std (image units, 0-255 for 8-bit): "textureless"
    # Use only the central fraction of the box's width and height (one number, or (width, height) in
    # image axes): a box holds background at other depths, and the background may be the better texture.
    center_frac: float | tuple[float, float] = 1.0
    coarse_area_px: int = 1024  # template area at the search level (the whole disparity range)
    fine_area_px: int = 16384  # template area cap at the refinement level (bigger boxes are downscaled)
    subpixel: str = "iterative"  # or "parabola"
    subpixel_iters: int = 2  # a third, finer step is below float32 NCC resolution and only adds noise
    smooth_sigma_px: float = 0.0  # Gaussian prefilter (working px) on template and target, against noise
    flat_drop: float = 0.02  # the peak's plateau is where the NCC stays within this of the best ...
    max_plateau_px: float = 6.0  # ... and a plateau wider than this (input px, x target_upsample / 2) is "flat"
    # The virtual-focal ultra-wide image is an upsampled, blurrier copy; blurring the template to match
    # (sigma = 0.35 x the upsampling factor, measured on Middlebury) raises NCC and sub-pixel accuracy.
    target_upsample: float = 1.0  # virtual px per ultra-wide px (VirtualCamera.ultrawide_scale), if > 1
    template_blur_px: float | None = None  # explicit template blur sigma (input px); overrides the above

    @property
    def template_blur(self) -> float:
        """The template's blur sigma in input px: explicit, or 0.35 x the target's upsampling."""
        if self.template_blur_px is not None:
            return self.template_blur_px
        return 0.35 * self.target_upsample if self.target_upsample > 1 else 0.0

    @classmethod
    def from_kwargs(cls, options: dict) -> MatchOptions:
        known = {f.name for f in fields(cls)}
        unknown = set(options) - known
        if unknown:
            raise TypeError(f"unknown matching option(s): {', '.join(sorted(unknown))}")
        return cls(**options)


def disparity_range_px(focal_px: float, baseline_mm: float | Sequence[float], depth_min_mm: float = 500.0,
                       depth_max_mm: float = 10000.0) -> tuple[float, float]:
    """(min, max) disparity in px of points between depth_max_mm and depth_min_mm (Eq. 1 inverted)."""
    b = float(np.linalg.norm(baseline_mm)) if not np.isscalar(baseline_mm) else abs(float(baseline_mm))
    if depth_min_mm <= 0 or depth_max_mm <= depth_min_mm:
        raise ValueError("need 0 < depth_min_mm < depth_max_mm")
    return focal_px * b / depth_max_mm, focal_px * b / depth_min_mm


# ---------------------------------------------------------------------------------------------------------
# Canonical frame: the search runs along canonical x, the image axis closest to the baseline (for a vertical
# baseline x and y swap, in coordinates and NCC maps; the pixel crops themselves are never transposed).
# A candidate displacement v = (a, e) (target - main, canonical px) has disparity d = -v . b and cross
# offset c = v . n, with b the canonical unit baseline and n = b turned +90 degrees in image axes. For an
# axis-aligned baseline that is d = -/+a, c = +/-e; a slanted one makes the band a sheared strip.


@dataclass(frozen=True)
class _Frame:
    transpose: bool
    b: tuple[float, float]  # unit baseline, canonical axes
    n: tuple[float, float]  # unit normal, canonical axes

    @property
    def sigma(self) -> float:
        return math.copysign(1.0, self.b[0])

    def box(self, box: Box) -> Box:
        x1, y1, x2, y2 = box
        return (y1, x1, y2, x2) if self.transpose else box

    def rect(self, x0: int, y0: int, x1: int, y1: int) -> tuple[int, int, int, int]:
        """A canonical rectangle in image axes (and back: the swap is its own inverse)."""
        return (y0, x0, y1, x1) if self.transpose else (x0, y0, x1, y1)

    def size(self, img: np.ndarray) -> tuple[int, int]:
        h, w = img.shape[:2]
        return (h, w) if self.transpose else (w, h)

    def to_image(self, a: float, e: float) -> tuple[float, float]:
        """A canonical vector in image axes."""
        return (e, a) if self.transpose else (a, e)

    def d_c(self, a, e):
        """Disparity and cross offset of canonical displacements (scalars or broadcastable arrays)."""
        return -(a * self.b[0] + e * self.b[1]), a * self.n[0] + e * self.n[1]

    def a_e(self, d: float, c: float) -> tuple[float, float]:
        """The canonical displacement of disparity d and cross offset c."""
        return -d * self.b[0] + c * self.n[0], -d * self.b[1] + c * self.n[1]


def _frame(baseline_dir: Sequence[float]) -> _Frame:
    bx, by = float(baseline_dir[0]), float(baseline_dir[1])
    norm = math.hypot(bx, by)
    if not norm > 0:
        raise ValueError("baseline_dir must be a non-zero 2-vector")
    bx, by = bx / norm, by / norm
    nx, ny = -by, bx  # +90 degrees in image axes (x right, y down)
    if abs(bx) >= abs(by):
        return _Frame(False, (bx, by), (nx, ny))
    return _Frame(True, (by, bx), (ny, nx))


def _crop(img: np.ndarray, x0: int, y0: int, x1: int, y1: int, s: float) -> np.ndarray:
    """Rectangle [x0, x1) x [y0, y1) of img (image axes) as float32 grey, resized by s.

    Pixel u of the result sits at input x0 + (u + 0.5) / s - c with c a constant of s alone, so template
    and strip made at one s agree and c cancels in every displacement. Strong reductions first take every
    q-th pixel and average 4 x 4 (from 1/16 on, 2 x 2) of those per output pixel, so a whole-tree box costs
    little more than a fruit. Colour is reduced before the grey conversion (both are linear).
    """
    if s <= 1.0 / 16.0:
        q = int(1.0 / (2.0 * s) + 1e-9)  # 2 x 2 samples: far apart in memory, each one a cache miss
    elif s < 0.25:
        q = int(1.0 / (4.0 * s) + 1e-9)
    else:
        q = 1
    a = img[y0:y1:q, x0:x1:q]
    if q > 1:
        a = np.ascontiguousarray(a)  # OpenCV takes row-strided views, not pixel-strided ones
    f = s * q
    if round(a.shape[0] * f) < 1 or round(a.shape[1] * f) < 1:
        return np.zeros((0, 0), np.float32)  # nothing left at this scale: no match can fit in it
    if f != 1.0:
        a = cv2.resize(a, None, fx=f, fy=f, interpolation=cv2.INTER_AREA if f < 1 else cv2.INTER_LINEAR)
    if a.ndim == 3:
        a = cv2.cvtColor(a, cv2.COLOR_BGR2GRAY if a.shape[2] == 3 else cv2.COLOR_BGRA2GRAY)
    return a.astype(np.float32)


def _template(img: np.ndarray, rect: tuple[int, int, int, int], s: float,
              blur_px: float) -> tuple[np.ndarray, float, float]:
    """The template at scale s, blurred by blur_px (level px), and its origin in input px (maybe fractional).

    The blur is applied with a margin of real image around the template so its border is not smeared with
    mirrored pixels; cutting the margin off at scale s may leave the origin between input pixels.
    """
    x0, y0, x1, y1 = rect
    if blur_px <= 0:
        return _crop(img, x0, y0, x1, y1, s), float(x0), float(y0)
    H, W = img.shape[:2]
    m = math.ceil((3.0 * blur_px + 1.0) / s)
    ex0, ey0, ex1, ey1 = max(0, x0 - m), max(0, y0 - m), min(W, x1 + m), min(H, y1 + m)
    a = _crop(img, ex0, ey0, ex1, ey1, s)
    if a.size:
        a = cv2.GaussianBlur(a, (0, 0), blur_px)
    u0, v0 = round((x0 - ex0) * s), round((y0 - ey0) * s)
    n, k = max(1, round((x1 - x0) * s)), max(1, round((y1 - y0) * s))
    return a[v0:v0 + k, u0:u0 + n], ex0 + u0 / s, ey0 + v0 / s


def _parabola(m1: float, c0: float, p1: float) -> tuple[float, float]:
    """Vertex offset (samples, clipped to +-1) and curvature of the parabola through three samples."""
    curv = m1 - 2.0 * c0 + p1
    if not curv < 0:  # also catches NaN
        return 0.0, 0.0
    off = 0.5 * (m1 - p1) / curv
    return min(1.0, max(-1.0, off)), -curv


def _second_peak(profile: np.ndarray, j: int, min_prominence: float, min_sep: int) -> float:
    """Highest separate peak of a 1D NCC profile besides the one at j, or -1.

    A local maximum counts only if the profile dips by min_prominence between it and the best peak, so
    noise bumps on the shoulder of a broad peak are not mistaken for a rival.
    """
    p = profile
    n = len(p)
    best = -1.0
    # Right side: running minimum of the valley between j and k.
    valley = p[j]
    for k in range(j + 1, n):
        valley = min(valley, p[k])
        is_max = p[k] >= p[k - 1] and (k == n - 1 or p[k] >= p[k + 1])
        if is_max and k - j >= min_sep and p[k] - valley >= min_prominence and p[k] > best:
            best = p[k]
    valley = p[j]
    for k in range(j - 1, -1, -1):
        valley = min(valley, p[k])
        is_max = p[k] >= p[k + 1] and (k == 0 or p[k] >= p[k - 1])
        if is_max and j - k >= min_sep and p[k] - valley >= min_prominence and p[k] > best:
            best = p[k]
    return float(best)


def _strip_bounds(tx0: int, ty0: int, tw: int, th: int, a_lo: float, a_hi: float, e_lo: float, e_hi: float,
                  pad: float, size: tuple[int, int]) -> tuple[int, int, int, int]:
    """Canonical target rectangle holding the template at every displacement of the ranges, clipped."""
    w, h = size
    x0 = max(0, math.floor(tx0 + a_lo - pad))
    x1 = min(w, math.ceil(tx0 + a_hi + tw + pad))
    y0 = max(0, math.floor(ty0 + e_lo - pad))
    y1 = min(h, math.ceil(ty0 + e_hi + th + pad))
    return x0, y0, x1, y1


def _ncc_map(strip: np.ndarray, tmpl: np.ndarray) -> np.ndarray | None:
    if strip.shape[0] < tmpl.shape[0] or strip.shape[1] < tmpl.shape[1]:
        return None
    r = cv2.matchTemplate(strip, tmpl, cv2.TM_CCOEFF_NORMED)
    return cv2.patchNaNs(r, -1.0) if not np.isfinite(r).all() else r


def _level_scales(tw: int, th: int, scale: float, opt: MatchOptions) -> tuple[float, float]:
    """(search scale, refinement scale), each scale / k with integer k.

    A k of 8 or more is rounded up to a multiple of 4, so _crop's subsampling (k / 4 or k / 2) and area
    averaging (4 x 4 or 2 x 2) both stay on whole pixels, which is also OpenCV's fast path.
    """
    def nice(k: int) -> int:
        return k if k < 8 else 4 * math.ceil(k / 4)

    area = tw * th * scale * scale
    k_f = nice(max(1, math.ceil(math.sqrt(area / opt.fine_area_px))))
    k_c = max(1, math.ceil(math.sqrt(area / opt.coarse_area_px)))
    # Keep the search template at least ~8 px on its shorter side, else its NCC is mostly noise.
    short = min(tw, th) * scale
    k_c = nice(max(k_f, min(k_c, max(1, int(short // 8)))))
    return scale / k_c, scale / k_f


def match_box(main_img: np.ndarray, target_img: np.ndarray, box: Box,
              baseline_dir: Sequence[float] = (0.0, 1.0), min_disp_px: float = 0.0,
              max_disp_px: float | None = None, band_px: float = 3.0, scale: float = 1.0,
              **options) -> MatchResult:
    """Match the main-image pixels inside `box` into target_img along -baseline_dir (see module doc).

    baseline_dir: 2-vector in image axes ((0, 1) for our vertically stacked phones, (1, 0) for a left/right
    pair matched from the left image; VirtualCamera.baseline_dir; any direction works, a slanted one costs a
    wider strip). Disparities are searched in [min_disp_px, max_disp_px] (input px; see disparity_range_px),
    offsets across the baseline in [-band_px, band_px]. scale: working scale of the final level (1.0 full
    resolution, 0.5 the paper's). options: see MatchOptions.
    """
    if max_disp_px is None:
        raise ValueError("max_disp_px is required (see disparity_range_px)")
    if max_disp_px < min_disp_px:
        raise ValueError("max_disp_px < min_disp_px")
    if not scale > 0:
        raise ValueError("scale must be > 0")
    opt = MatchOptions.from_kwargs(options)
    if opt.subpixel not in ("iterative", "parabola"):
        raise ValueError(f"subpixel must be 'iterative' or 'parabola', not {opt.subpixel!r}")
    fr = _frame(baseline_dir)

    # Template rectangle in canonical integer px: the box clipped to the image, then its centre.
    bx1, by1, bx2, by2 = fr.box(tuple(float(v) for v in box))
    fx, fy = (opt.center_frac, opt.center_frac) if np.isscalar(opt.center_frac) else opt.center_frac
    if fx < 1.0 or fy < 1.0:
        if fr.transpose:
            fx, fy = fy, fx
        cx, cy, hw, hh = (bx1 + bx2) / 2, (by1 + by2) / 2, (bx2 - bx1) / 2, (by2 - by1) / 2
        fx, fy = min(max(fx, 0.0), 1.0), min(max(fy, 0.0), 1.0)
        bx1, bx2, by1, by2 = cx - fx * hw, cx + fx * hw, cy - fy * hh, cy + fy * hh
    W, H = fr.size(main_img)
    tx0, ty0 = max(0, round(bx1)), max(0, round(by1))
    tx1, ty1 = min(W, round(bx2)), min(H, round(by2))
    tw, th = tx1 - tx0, ty1 - ty0
    used_box = _unbox(fr, tx0, ty0, max(tx1, tx0), max(ty1, ty0))

    def fail(reason: str, d: float | None = None, score: float = -1.0, second: float = -1.0,
             sharp: float = 0.0, cross: float = 0.0, s: float = scale) -> MatchResult:
        return MatchResult(d, score, second, sharp, False, reason, used_box, _shift(used_box, fr, d, cross),
                           s, cross)

    if min(tw, th) * scale < opt.min_template_px:
        return fail("template too small")
    s_c, s_f = _level_scales(tw, th, scale, opt)
    template_blur = opt.template_blur
    size_t = fr.size(target_img)

    def level(s: float, a_lo: float, a_hi: float, e_lo: float,
              e_hi: float) -> tuple[np.ndarray, tuple | None]:
        """Template and strip at scale s and their NCC map over canonical displacements a x e (or None)."""
        smooth = opt.smooth_sigma_px * s / s_f
        tblur = math.hypot(smooth, template_blur * s)
        # Crops stay in image axes (no transposed copies); only the small NCC map is turned canonical.
        tmpl, ox, oy = _template(main_img, fr.rect(tx0, ty0, tx1, ty1), s, tblur)
        if fr.transpose:
            ox, oy = oy, ox
        pad = (2.0 + 3.0 * smooth) / s  # the parabola's neighbours and the blur's reach
        x0, y0, x1, y1 = _strip_bounds(tx0, ty0, tw, th, a_lo, a_hi, e_lo, e_hi, pad, size_t)
        # At a reduction by a whole k, start the strip on the template's sampling grid, so the map's
        # whole-pixel displacements are those the template's own samples can line up with.
        k = round(1.0 / s)
        if k > 1 and abs(1.0 / s - k) < 1e-9 and ox == int(ox) and oy == int(oy):
            x0 = int(ox) + k * math.ceil((x0 - ox) / k)  # >= x0, so still inside the image
            y0 = int(oy) + k * math.ceil((y0 - oy) / k)
        if x1 <= x0 or y1 <= y0:
            return tmpl, None
        strip = _crop(target_img, *fr.rect(x0, y0, x1, y1), s)
        if strip.size == 0:
            return tmpl, None
        if smooth > 0:
            strip = cv2.GaussianBlur(strip, (0, 0), smooth)
        ncc = _ncc_map(strip, tmpl)
        if ncc is None:
            return tmpl, None
        if fr.transpose:
            ncc = ncc.T
        # Map entry (i, j) is the displacement a = x0 - ox + j / s, e = y0 - oy + i / s (target - main).
        a = x0 - ox + np.arange(ncc.shape[1]) / s
        e = y0 - oy + np.arange(ncc.shape[0]) / s
        return tmpl, (ncc, a, e, s, strip)

    def valid(a: np.ndarray, e: np.ndarray, d_tol: float, c_tol: float) -> np.ndarray:
        d, c = fr.d_c(a[None, :], e[:, None])
        return (d >= min_disp_px - d_tol) & (d <= max_disp_px + d_tol) & (np.abs(c) <= band_px + c_tol)

    def by_disparity(masked: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Columns holding a valid entry, ordered by increasing disparity, and the best NCC of each."""
        cols = np.flatnonzero((masked > -2.0).any(axis=0))
        if fr.sigma > 0:  # disparity falls as a grows
            cols = cols[::-1]
        return cols, masked[:, cols].max(axis=0)

    # --- search level: the whole disparity range, to find the peak and judge ambiguity ----------------
    # Two samples beyond each end of the range tell a peak inside it from one that lies past it.
    margin = 2.0 / s_c
    corners = [fr.a_e(d, c) for d in (min_disp_px - margin, max_disp_px + margin) for c in (-band_px, band_px)]
    a_lo, a_hi = min(v[0] for v in corners), max(v[0] for v in corners)
    e_lo, e_hi = min(v[1] for v in corners), max(v[1] for v in corners)
    tmpl_c, lv = level(s_c, a_lo, a_hi, e_lo, e_hi)
    if float(tmpl_c.std()) < opt.min_template_std:
        return fail("textureless", s=s_f)
    if lv is None:
        return fail("out of range", s=s_f)
    ncc_c, a_c, e_c, _, _ = lv
    masked = np.where(valid(a_c, e_c, margin + 0.5 / s_c, 0.5 / s_c), ncc_c, -2.0)
    cols, profile = by_disparity(masked)
    if cols.size == 0:
        return fail("out of range", s=s_f)
    j = int(np.argmax(profile))
    best_c = float(profile[j])
    second = _second_peak(profile, j, opt.min_prominence, min_sep=2)
    jc = int(cols[j])
    ic = int(np.argmax(masked[:, jc]))
    # The coarse parabola's vertex, where the refinement starts.
    off_a, _ = _peak_1d(masked[ic], jc)
    off_e, _ = _peak_1d(masked[:, jc], ic)
    a0, e0 = float(a_c[jc]) + off_a / s_c, float(e_c[ic]) + off_e / s_c
    d0, c0 = fr.d_c(a0, e0)
    if j == 0 or j == len(profile) - 1:  # still climbing where the search (or the image) ends ...
        wide = _plateau(profile, j, opt.flat_drop) - 1 > max(3.0, opt.max_plateau_px * s_c)
        # ... unless it does not climb at all (texture parallel to the baseline).
        return fail("flat" if wide else "out of range", d0, best_c, second, cross=c0, s=s_c)

    # --- refinement level: a few px around the coarse vertex, then the sub-pixel estimate -----------
    if s_f == s_c:
        ncc, a_f, e_f, s, strip = lv
        tmpl, i0, j0 = tmpl_c, ic, jc
        fine = masked
    else:
        r = 1.0 / s_c + 1.0 / s_f
        tmpl, lv = level(s_f, a0 - r, a0 + r, max(e_lo, e0 - r), min(e_hi, e0 + r))
        if lv is None:
            return fail("out of range", d0, best_c, second, cross=c0, s=s_c)
        ncc, a_f, e_f, s, strip = lv
        fine = np.where(valid(a_f, e_f, margin + 0.5 / s_f, 0.5 / s_f), ncc, -2.0)
        i0, j0 = np.unravel_index(int(np.argmax(fine)), fine.shape)
        if fine[i0, j0] <= -2.0:  # the refinement window fell outside the band or the image
            return fail("out of range", d0, best_c, second, cross=c0, s=s_c)
    # The plateau is judged where the detail is: at the refinement level.
    cols_f, profile_f = by_disparity(fine)
    plateau_px = (_plateau(profile_f, int(np.flatnonzero(cols_f == j0)[0]), opt.flat_drop) - 1) / s

    score = float(ncc[i0, j0])
    dj, sharp = _peak_1d(ncc[i0], j0)
    di, _ = _peak_1d(ncc[:, j0], i0)
    if opt.subpixel == "iterative" and sharp > 0:
        if fr.transpose:  # strip and template are in image axes: canonical x is their y
            di, dj, score = _refine_iterative(strip, tmpl, int(i0), int(j0), di, dj, opt.subpixel_iters)
        else:
            dj, di, score = _refine_iterative(strip, tmpl, int(j0), int(i0), dj, di, opt.subpixel_iters)
    d, c = fr.d_c(float(a_f[0]) + (j0 + dj) / s, float(e_f[0]) + (i0 + di) / s)
    sharp_1 = 0.5 * sharp  # NCC drop one working px from the vertex, of the fitted parabola

    # An upsampled (blurrier) target widens every peak (curvature ~ 1 / width^2); allow for it.
    widen = max(1.0, opt.target_upsample / 2)
    if sharp_1 < opt.min_sharpness / widen**2 or plateau_px > opt.max_plateau_px * widen:
        return fail("flat", d, score, second, sharp_1, c, s)
    if score < opt.min_score:
        return fail("low score", d, score, second, sharp_1, c, s)
    if second > best_c - opt.ambiguity_margin or (1.0 - second) < opt.ambiguity_ratio * (1.0 - best_c):
        return fail("ambiguous", d, score, second, sharp_1, c, s)
    if d < min_disp_px - 0.5 / s or d > max_disp_px + 0.5 / s:
        return fail("out of range", d, score, second, sharp_1, c, s)
    return MatchResult(d, score, second, sharp_1, True, None, used_box, _shift(used_box, fr, d, c), s, c)


def _plateau(profile: np.ndarray, j: int, drop: float) -> int:
    """Number of samples around j whose NCC stays within `drop` of the peak."""
    lo, hi = j, j
    while lo > 0 and profile[lo - 1] >= profile[j] - drop:
        lo -= 1
    while hi < len(profile) - 1 and profile[hi + 1] >= profile[j] - drop:
        hi += 1
    return hi - lo + 1


def _peak_1d(line: np.ndarray, k: int) -> tuple[float, float]:
    if 0 < k < len(line) - 1:
        return _parabola(float(line[k - 1]), float(line[k]), float(line[k + 1]))
    return 0.0, 0.0


def _keys_weights(t: float) -> np.ndarray:
    """Keys cubic convolution (a = -0.5) weights of the samples at -1, 0, 1, 2 for a position t in [0, 1)."""
    t2, t3 = t * t, t * t * t
    return np.array([-0.5 * t3 + t2 - 0.5 * t, 1.5 * t3 - 2.5 * t2 + 1.0, -1.5 * t3 + 2.0 * t2 + 0.5 * t,
                     0.5 * t3 - 0.5 * t2], dtype=np.float32)


def _refine_iterative(strip: np.ndarray, tmpl: np.ndarray, j0: int, i0: int, dj: float, di: float,
                      iters: int) -> tuple[float, float, float]:
    """Climb to the NCC maximum with parabolas through ever closer samples (steps 1/2, 1/4, ... px).

    Each sample is the template against the strip interpolated (cubic) at the sub-pixel position; as the
    step shrinks the parabola's vertex tends to the true maximum, whatever the peak's shape.
    """
    # Replicated edges let the window reach past a strip that was clipped at the image border.
    p = 3
    strip = cv2.copyMakeBorder(strip, p, p, p, p, cv2.BORDER_REPLICATE)
    j0, i0 = j0 + p, i0 + p
    th, tw = tmpl.shape
    tz = tmpl - tmpl.mean()
    tz /= max(float(np.linalg.norm(tz)), 1e-12)
    root_n = math.sqrt(th * tw)
    sh, sw = strip.shape

    def ncc(x: float, y: float) -> float:
        ix, iy = math.floor(j0 + x), math.floor(i0 + y)
        if ix < 1 or iy < 1 or ix + tw + 2 > sw or iy + th + 2 > sh:
            return -1.0
        sub = strip[iy - 1:iy + th + 2, ix - 1:ix + tw + 2]
        kx, ky = _keys_weights(j0 + x - ix), _keys_weights(i0 + y - iy)
        win = cv2.sepFilter2D(sub, cv2.CV_32F, kx, ky, anchor=(0, 0),
                              borderType=cv2.BORDER_REPLICATE)[:th, :tw]
        # tz has zero mean and unit norm, so sum(tz * w) / |w - mean(w)| is the NCC.
        num = float(np.einsum("ij,ij->", win, tz))
        std = float(cv2.meanStdDev(win)[1][0, 0])
        return num / (std * root_n) if std > 1e-6 else -1.0

    h = 0.5
    c = ncc(dj, di)
    for _ in range(iters):
        ddj, _ = _parabola(ncc(dj - h, di), c, ncc(dj + h, di))
        ddi, _ = _parabola(ncc(dj, di - h), c, ncc(dj, di + h))
        dj = min(1.5, max(-1.5, dj + ddj * h))
        di = min(1.5, max(-1.5, di + ddi * h))
        c = ncc(dj, di)
        h *= 0.5
    return dj, di, c


def _unbox(fr: _Frame, x0: float, y0: float, x1: float, y1: float) -> Box:
    """Canonical rectangle -> image-axes box."""
    if fr.transpose:
        x0, y0, x1, y1 = y0, x0, y1, x1
    return (float(x0), float(y0), float(x1), float(y1))


def _shift(b: Box, fr: _Frame, d: float | None, c: float) -> Box:
    """b moved to where the target shows it: -d along the baseline, c across it."""
    if d is None:
        return b
    ux, uy = fr.to_image(*fr.a_e(d, c))
    return (b[0] + ux, b[1] + uy, b[2] + ux, b[3] + uy)


def match_boxes(main_img: np.ndarray, target_img: np.ndarray, boxes: Sequence[Box],
                **kwargs) -> list[MatchResult]:
    """match_box for each box, with the same arguments."""
    return [match_box(main_img, target_img, b, **kwargs) for b in boxes]

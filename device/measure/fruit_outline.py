"""A fruit's size from its outline in the main photo, not from its detector box.

A detector box is a few px looser or tighter than the fruit, and it spans only the visible part of a fruit
that a leaf or a branch hides. The fruit's rim is a closed, nearly elliptical edge, so the outline is fitted
as an ellipse to edge points found along rays from the box's centre. The fit is robust (RANSAC over the
rays): edges of an occluding leaf or of the fruit behind do not lie on one ellipse with the rim, so a fruit
seen over part of its rim is sized from the arc that is visible. A fit that the rim does not support
(too few rays on the ellipse, too short an arc, a shape or size no fruit in that box could have) is refused,
and the box stands in, flagged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

# All chosen on tuning pairs (runs/tune9001, runs/tune_random30): docs/experiments.md, "Fruit from its rim".
N_RAYS = 48
RADIAL_RANGE = (0.6, 1.6)  # where a ray looks for the rim, as a fraction of the box's own ellipse
CANDIDATES_PER_RAY = 2  # the strongest edges on a ray; the rim is one of them, a leaf's edge may be the other
INLIER_TOL = 0.025  # an edge point on the ellipse: distance within this fraction of the fruit's radius
MIN_INLIER_RAYS = 0.45  # of N_RAYS
MIN_ARC_DEG = 140.0  # the visible rim (runs of MIN_RUN rays) must span this much, or the size is left loose
SIZE_RANGE = (0.8, 1.8)  # outline extent / box extent, per axis: a fruit is about as wide as its visible box or wider
ASPECT_RANGE = (0.7, 1.4)  # height / width of an apple's outline
HYPOTHESES = 160
MIN_RUN = 3  # rays in a row on the ellipse that make a stretch of visible rim
NORMAL_TOL_DEG = 25.0  # a rim point's edge normal within this of the ellipse's normal there
REFITS = 2  # the best hypothesis picks its candidates again and is refitted, this many times


@dataclass(frozen=True)
class FruitOutline:
    """The fitted rim, in the coordinates of the image it was fitted in."""

    ok: bool
    width_px: float | None = None  # the ellipse's axis nearer the horizontal
    height_px: float | None = None  # its axis nearer the vertical
    centre_px: tuple[float, float] | None = None
    arc_deg: float = 0.0  # the angle the rim's supporting rays span
    inlier_rays: int = 0
    reason: str | None = None

    def scaled(self, s: float) -> FruitOutline:
        """The same outline in an image `s` times as large (pixel-centre convention)."""
        if not self.ok:
            return self
        cx, cy = self.centre_px
        return FruitOutline(True, self.width_px * s, self.height_px * s, ((cx + 0.5) * s - 0.5, (cy + 0.5) * s - 0.5),
                            self.arc_deg, self.inlier_rays)


def _edge_candidates(img: np.ndarray, box: tuple[float, float, float, float], n_rays: int
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """Edge points along rays from the box centre: (n_rays, k) x, y, strength and the edge's normal angle."""
    x1, y1, x2, y2 = box
    cx, cy, hw, hh = (x1 + x2) / 2, (y1 + y2) / 2, (x2 - x1) / 2, (y2 - y1) / 2
    r_box = math.sqrt(hw * hh)
    h, w = img.shape[:2]
    pad = int(math.ceil(RADIAL_RANGE[1] * max(hw, hh))) + 4
    ox, oy = int(math.floor(cx)) - pad, int(math.floor(cy)) - pad
    crop = img[max(0, oy):min(h, oy + 2 * pad + 2), max(0, ox):min(w, ox + 2 * pad + 2)]
    ox, oy = max(0, ox), max(0, oy)
    if crop.shape[0] < 8 or crop.shape[1] < 8:
        return None
    # Smoothing in proportion to the fruit: lenticels and skin speckle are finer than the rim.
    f = cv2.GaussianBlur(crop.astype(np.float32), (0, 0), max(0.7, r_box / 25))
    chans = cv2.split(f)
    gx = [cv2.Sobel(ch, cv2.CV_32F, 1, 0, ksize=3) for ch in chans]
    gy = [cv2.Sobel(ch, cv2.CV_32F, 0, 1, ksize=3) for ch in chans]
    theta = np.linspace(0, 2 * np.pi, n_rays, endpoint=False)
    ct, st = np.cos(theta), np.sin(theta)
    rho = 1.0 / np.sqrt((ct / hw) ** 2 + (st / hh) ** 2)  # the box's inscribed ellipse, per ray
    # about a px apart (the parabola refines each peak to a fraction of that), but at most 48 along a ray
    n_steps = int(np.clip(r_box * (RADIAL_RANGE[1] - RADIAL_RANGE[0]), 16, 48))
    steps = np.linspace(RADIAL_RANGE[0], RADIAL_RANGE[1], n_steps)
    radius = rho[:, None] * steps[None, :]
    px = (cx + radius * ct[:, None] - ox).astype(np.float32)
    py = (cy + radius * st[:, None] - oy).astype(np.float32)
    # The rim's gradient points across it, along the ray: only the radial part counts, over all channels,
    # whatever its sign (a red fruit on green leaves and a green fruit on a bright sky alike).
    energy = np.zeros(px.shape, np.float32)
    for gxc, gyc in zip(gx, gy):
        sx = cv2.remap(gxc, px, py, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        sy = cv2.remap(gyc, px, py, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        energy += (sx * ct[:, None] + sy * st[:, None]) ** 2
    energy = np.sqrt(energy)
    inside = (px >= 0) & (px <= crop.shape[1] - 1) & (py >= 0) & (py <= crop.shape[0] - 1)
    energy[~inside] = 0
    # local maxima along each ray, refined by a parabola
    e_l, e_c, e_r = energy[:, :-2], energy[:, 1:-1], energy[:, 2:]
    peak = (e_c > e_l) & (e_c >= e_r)
    score = np.where(peak, e_c, 0.0)
    k = CANDIDATES_PER_RAY
    idx = np.argsort(-score, axis=1)[:, :k]
    rows = np.arange(n_rays)[:, None]
    s = score[rows, idx]
    a, b, c = e_l[rows, idx], e_c[rows, idx], e_r[rows, idx]
    den = a - 2 * b + c
    off = np.where(np.abs(den) > 1e-9, 0.5 * (a - c) / np.where(np.abs(den) > 1e-9, den, 1.0), 0.0)
    step = steps[1] - steps[0]
    r = rho[:, None] * (steps[idx + 1] + np.clip(off, -0.5, 0.5) * step)
    xs = cx + r * ct[:, None]
    ys = cy + r * st[:, None]
    # The edge's own normal at each candidate, from the colour structure tensor (sign-free, all channels).
    qx, qy = (xs - ox).astype(np.float32), (ys - oy).astype(np.float32)
    jxx = np.zeros(qx.shape, np.float32)
    jxy, jyy = jxx.copy(), jxx.copy()
    for gxc, gyc in zip(gx, gy):
        sx = cv2.remap(gxc, qx, qy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        sy = cv2.remap(gyc, qx, qy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        jxx += sx * sx
        jxy += sx * sy
        jyy += sy * sy
    normal = 0.5 * np.arctan2(2 * jxy, jxx - jyy)
    return xs, ys, s, normal


def _conics(pts: np.ndarray) -> np.ndarray:
    """Conics x^2 + B xy + C y^2 + D x + E y + F = 0 through 5 points each: (m, 5, 2) -> (m, 5)."""
    x, y = pts[..., 0], pts[..., 1]
    a = np.stack([x * y, y * y, x, y, np.ones_like(x)], axis=-1)
    with np.errstate(all="ignore"):
        return np.linalg.solve(a + np.eye(5) * 1e-9, -(x * x)[..., None])[..., 0]


def _conic_of(ex: float, ey: float, da: float, db: float, ang_deg: float, cx: float, cy: float,
              scale: float) -> np.ndarray:
    """The normalised conic (as `_conics` gives) of a cv2.fitEllipse result, in box-centred units."""
    t = math.radians(ang_deg)
    a2, b2 = (da / 2 / scale) ** 2, (db / 2 / scale) ** 2
    c, s = math.cos(t), math.sin(t)
    A = c * c / a2 + s * s / b2
    B = 2 * c * s * (1 / a2 - 1 / b2)
    C = s * s / a2 + c * c / b2
    x0, y0 = (ex - cx) / scale, (ey - cy) / scale
    D = -2 * A * x0 - B * y0
    E = -B * x0 - 2 * C * y0
    F = A * x0 * x0 + B * x0 * y0 + C * y0 * y0 - 1
    return np.array([B, C, D, E, F]) / A


def _rim_distance(coef: np.ndarray, u: np.ndarray, v: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Distance of each candidate to each conic (Sampson's first-order distance), infinite where the edge runs
    across the conic rather than along it: a leaf's straight edge crosses the rim's ellipse, it does not follow
    it. (m, 5) with (n,) -> (m, n)."""
    b, c, dd, e, f = (coef[:, i:i + 1] for i in range(5))
    u, v = u[None, :], v[None, :]
    q = u * u + b * u * v + c * v * v + dd * u + e * v + f
    gx = 2 * u + b * v + dd
    gy = b * u + 2 * c * v + e
    norm = np.sqrt(gx * gx + gy * gy + 1e-12)
    # |cos| of the angle between the conic's normal and the edge's: a dot product with the edge's unit normal
    along = np.abs(gx * np.cos(normal)[None, :] + gy * np.sin(normal)[None, :]) >= \
        math.cos(math.radians(NORMAL_TOL_DEG)) * norm
    return np.where(along, np.abs(q) / norm, np.inf)


def _in_runs(flags: np.ndarray, n: int) -> np.ndarray:
    """Which of a ring of flags sit in a run of at least `n` consecutive true ones."""
    m = len(flags)
    f = np.concatenate([flags, flags, flags]).astype(int)
    out = np.zeros(m, bool)
    for start in range(-(n - 1), 1):
        win = np.ones(m, bool)
        for k in range(n):
            win &= f[m + np.arange(m) + start + k] > 0
        out |= win
    return out


def _arc_deg(angles: np.ndarray) -> float:
    """The angle a set of ray directions spans: 360 less the largest gap between neighbours."""
    if len(angles) < 2:
        return 0.0
    a = np.sort(np.mod(angles, 2 * np.pi))
    gaps = np.diff(np.concatenate([a, a[:1] + 2 * np.pi]))
    return float(np.degrees(2 * np.pi - gaps.max()))


def fit_fruit_outline(img: np.ndarray, box: tuple[float, float, float, float], seed: int = 0,
                      n_rays: int = N_RAYS) -> FruitOutline:
    """The ellipse of a fruit's rim near its detector `box` (x1, y1, x2, y2 in `img`'s px)."""
    x1, y1, x2, y2 = box
    bw, bh = x2 - x1, y2 - y1
    if bw < 6 or bh < 6:
        return FruitOutline(False, reason="box too small to trace")
    cand = _edge_candidates(img, box, n_rays)
    if cand is None:
        return FruitOutline(False, reason="box outside the image")
    xs, ys, strength, normal = cand
    cx, cy = (x1 + x2) / 2, (y1 + y2) / 2
    ok = strength > 0
    if ok.any(axis=1).sum() < 5:
        return FruitOutline(False, reason="no rim edges")
    # work in coordinates centred on the box, scaled to it, so the conic system is well conditioned
    scale = math.sqrt(bw * bh) / 2
    u, v = (xs - cx) / scale, (ys - cy) / scale
    rng = np.random.default_rng(seed)
    rays_ok = np.flatnonzero(ok.any(axis=1))
    m = HYPOTHESES
    # five rays, one from each fifth of the circle, so that every minimal sample pins an ellipse well
    sector = (rays_ok * 5) // n_rays
    if len(np.unique(sector)) == 5:
        ray_pick = np.stack([rng.choice(rays_ok[sector == k], m) for k in range(5)], axis=1)
    else:
        ray_pick = rays_ok[np.argsort(rng.random((m, len(rays_ok))), axis=1)[:, :5]]
    # a candidate on each chosen ray, the stronger ones more often
    p = np.where(ok, strength, 0.0)[ray_pick]
    p = p / np.maximum(p.sum(axis=2, keepdims=True), 1e-12)
    cum = np.cumsum(p, axis=2)
    pick = (rng.random((m, 5, 1)) > cum).sum(axis=2).clip(0, CANDIDATES_PER_RAY - 1)
    pts = np.stack([u[ray_pick, pick], v[ray_pick, pick]], axis=-1)
    coef = _conics(pts)
    good = np.isfinite(coef).all(axis=1) & (coef[:, 0] ** 2 - 4 * coef[:, 1] < 0) & (coef[:, 1] > 0)
    if not good.any():
        return FruitOutline(False, reason="no ellipse through the rim edges")
    coef = coef[good]
    d = _rim_distance(coef, u.ravel(), v.ravel(), normal.ravel()).reshape(len(coef), n_rays, -1)
    d = np.where(ok[None], d, np.inf)
    best_d = d.min(axis=2)  # each ray supports a hypothesis once, with its nearest candidate
    tol = INLIER_TOL
    support = (best_d < tol).sum(axis=1)
    h = int(np.argmax(support))
    inl_ray = best_d[h] < tol
    if inl_ray.sum() < 5:
        return FruitOutline(False, inlier_rays=int(inl_ray.sum()), reason="rim edges do not lie on one ellipse")
    which = d[h].argmin(axis=1)
    for refit in range(REFITS + 1):
        rays = np.flatnonzero(inl_ray)
        pts = np.stack([xs[rays, which[rays]], ys[rays, which[rays]]], axis=-1).astype(np.float32)
        (ex, ey), (da, db), ang = cv2.fitEllipse(pts)
        if refit == REFITS:
            break
        # the fitted ellipse picks its supporting candidates again, then is fitted to them
        coef_e = _conic_of(ex, ey, da, db, ang, cx, cy, scale)
        de = _rim_distance(coef_e[None], u.ravel(), v.ravel(), normal.ravel()).reshape(n_rays, -1)
        de = np.where(ok, de, np.inf)
        again = de.min(axis=1) < tol
        if again.sum() < 5:
            break
        inl_ray, which = again, de.argmin(axis=1)
    t = math.radians(ang)
    # The ellipse's own axes, not its extents: a fruit whose axis tilts in the image shows its true width
    # across the axis, while the extents (what a box measures) mix the two diameters.
    width, height = (da, db) if abs(math.cos(t)) >= abs(math.sin(t)) else (db, da)
    # The rim is continuous: only rays in a run of MIN_RUN neighbours on the ellipse count towards the arc, so
    # stray texture edges that happen to touch the ellipse do not stretch it.
    run = _in_runs(inl_ray, MIN_RUN)
    rr = np.flatnonzero(run)
    arc = _arc_deg(np.arctan2(ys[rr, which[rr]] - ey, xs[rr, which[rr]] - ex))
    n_in = int(len(rays))
    if n_in < MIN_INLIER_RAYS * n_rays:
        return FruitOutline(False, arc_deg=arc, inlier_rays=n_in, reason=f"rim seen on {n_in} of {n_rays} rays")
    if arc < MIN_ARC_DEG:
        return FruitOutline(False, arc_deg=arc, inlier_rays=n_in, reason=f"visible rim spans {arc:.0f} deg")
    lo, hi = SIZE_RANGE
    if not (lo <= width / bw <= hi and lo <= height / bh <= hi):
        return FruitOutline(False, arc_deg=arc, inlier_rays=n_in,
                            reason=f"outline {width:.0f}x{height:.0f} px against box {bw:.0f}x{bh:.0f}")
    if not ASPECT_RANGE[0] <= height / width <= ASPECT_RANGE[1]:
        return FruitOutline(False, arc_deg=arc, inlier_rays=n_in, reason=f"outline aspect {height / width:.2f}")
    if not (x1 - 0.25 * bw <= ex <= x2 + 0.25 * bw and y1 - 0.25 * bh <= ey <= y2 + 0.25 * bh):
        return FruitOutline(False, arc_deg=arc, inlier_rays=n_in, reason="outline centre outside its box")
    return FruitOutline(True, float(width), float(height), (float(ex), float(ey)), arc, n_in)


def trace_fruit(img: np.ndarray, img_per_main: float, boxes: dict[int, tuple[float, float, float, float]]
                ) -> dict[int, FruitOutline]:
    """Outlines of fruit boxes given in main-photo px, traced in `img`, a decode of the main photo at
    `img_per_main` of its size; the outlines come back in main-photo px."""
    s = img_per_main
    out = {}
    for i, b in boxes.items():
        o = fit_fruit_outline(img, tuple((v + 0.5) * s - 0.5 for v in b), seed=i)
        out[i] = o.scaled(1.0 / s)
    return out

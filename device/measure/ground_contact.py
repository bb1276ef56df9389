"""Where the stem meets the ground, read from the pair: the bottom of the tree's height, not the box's.

A detector ends its whole-tree box where its training labels did, and labellers disagree on where a tree
begins: at the graft, at the soil line, somewhere in the grass. The pair knows. In a rectified pair the
disparity of any plane is an affine function of the image coordinates, d = a x + b y + c, so the ground
beside the tree is one such plane in the dense map, growing row by row towards the phone. The stem
stands on it at the row where the plane's disparity, in the stem's column, reaches the stem's own
disparity: that row is the tree's base.

The plane is fitted to the dense map's cells in the lower part of the tree's box and below it, leaving out
a band around the stem, by least squares with the outliers (the stem's neighbours, weeds, the next row's
trunks) trimmed in three rounds. It is accepted only when it behaves as a ground does: disparity grows
downwards, the fit is tight, and the base falls near the box's lower end.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from applepheno.device.measure.posture import pitch_roll_deg
from applepheno.device.stereo.dense import DenseDisparity
from applepheno.device.stereo.plane_refine import refine_plane

LOWER_FROM = 0.55  # the box's lower 45 % and the map below it hold the ground beside the stem
STEM_BAND = 0.12  # cells within this fraction of the box's width from the stem's column are left out
MIN_CELLS = 200
MAX_RESIDUAL_PX = 1.6  # rms of the trimmed fit, virtual px; real grounds gave 0.8-1.2 on tuning trees
BASE_WINDOW = (0.6, 1.25)  # the base must lie within these fractions of the box's height from its top
# The base row is only as good as the disparities: a stem disparity off by about a quarter pixel (what SGBM
# resolves) moves it by 0.25 / b rows. It is used when that is under 5 % of the box's height: the box's own
# bottom, which stands in otherwise, is further off than that (docs/experiments.md, "The ground contact in
# landscape"); 3 % refused a third to a half of the landscape tuning trees, whose bases were good.
DISPARITY_PRECISION_PX = 0.25
MAX_BASE_ERROR = 0.05


@dataclass(frozen=True)
class GroundContact:
    y_px: float | None  # virtual-image row of the base, None when the ground could not be read
    reason: str | None
    plane: tuple[float, float, float] | None = None  # d = a x + b y + c, virtual px
    rms_px: float | None = None
    cells: int = 0
    plane_from: str = "dense map"  # or "pixels"


def ground_cells(dense: DenseDisparity, region_px: tuple[float, float, float, float],
                 leave_out_x: tuple[float, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x, y (virtual px) and disparity of the finite cells of a region, the columns inside leave_out_x left out."""
    rows, cols = dense.cells(region_px)
    d = dense.disparity_px[rows, cols]
    ys = np.broadcast_to(dense.origin_px[1] + dense.step * np.arange(rows.start, rows.stop)[:, None], d.shape)
    xs = np.broadcast_to(dense.origin_px[0] + dense.step * np.arange(cols.start, cols.stop)[None, :], d.shape)
    keep = np.isfinite(d) & ((xs < leave_out_x[0]) | (xs > leave_out_x[1]))
    return xs[keep], ys[keep], d[keep]


def _plane_lsq(x: np.ndarray, y: np.ndarray, v: np.ndarray) -> tuple[float, float, float]:
    """Least-squares d = a x + b y + c by the 3x3 normal equations on centred coordinates: the same plane as
    lstsq to ~1e-14 px, at a fraction of its cost on the 1e5-1e6 cells below a 64 MP tree."""
    mx, my = float(x.mean()), float(y.mean())
    xc, yc = x - mx, y - my
    sxy = float(xc @ yc)
    m = np.array([[float(xc @ xc), sxy], [sxy, float(yc @ yc)]])
    if np.linalg.det(m) <= 1e-9 * (m[0, 0] * m[1, 1] + 1e-30):  # cells on one line: lstsq's minimum-norm plane
        coef, *_ = np.linalg.lstsq(np.column_stack([x, y, np.ones_like(x)]), v, rcond=None)
        return float(coef[0]), float(coef[1]), float(coef[2])
    a, b = np.linalg.solve(m, [float(xc @ v), float(yc @ v)])
    return float(a), float(b), float(v.mean() - a * mx - b * my)


def _trimmed_plane(dense: DenseDisparity, region_px: tuple[float, float, float, float],
                   leave_out_x: tuple[float, float], inliers: list | None = None
                   ) -> tuple[tuple[float, float, float] | None, float | None, int]:
    """d = a x + b y + c fitted to the finite cells of a region (columns inside leave_out_x excluded), with
    the outliers trimmed in three rounds; (None, None, n) when too few cells remain. The kept cells' x and y
    are appended to `inliers` when it is given."""
    x, y, v = ground_cells(dense, region_px, leave_out_x)
    if v.size < MIN_CELLS:
        return None, None, int(v.size)
    sel = np.ones(v.size, bool)
    for _ in range(3):
        a, b, c = _plane_lsq(x[sel], y[sel], v[sel]) if not sel.all() else _plane_lsq(x, y, v)
        res = v - (a * x + b * y + c)
        mad = float(np.median(np.abs(res[sel]))) + 1e-6
        sel = np.abs(res) < 2.5 * 1.4826 * mad
        if sel.sum() < MIN_CELLS:
            return None, None, int(sel.sum())
    xs, ys, vs = x[sel], y[sel], v[sel]
    a, b, c = _plane_lsq(xs, ys, vs)
    rms = float(np.sqrt(np.mean((vs - (a * xs + b * ys + c)) ** 2)))
    if inliers is not None:
        inliers.extend((xs, ys))
    return (a, b, c), rms, int(sel.sum())


def fit_ground_plane(dense: DenseDisparity, tree_box: tuple[float, float, float, float], stem_x_px: float,
                     inliers: list | None = None) -> tuple[tuple[float, float, float] | None, float | None, int]:
    """(a, b, c), the trimmed fit's rms and its cell count, or (None, None, n) when there is too little ground."""
    x1, y1, x2, y2 = tree_box
    band = STEM_BAND * (x2 - x1)
    return _trimmed_plane(dense, (dense.origin_px[0], y1 + LOWER_FROM * (y2 - y1), 1e9, 1e9),
                          (stem_x_px - band, stem_x_px + band), inliers)


Images = tuple[np.ndarray, np.ndarray, tuple[float, float]]  # virtual main, virtual ultra-wide, baseline_dir


def find_ground_contact(dense: DenseDisparity, tree_box: tuple[float, float, float, float], stem_x_px: float,
                        stem_disparity_px: float, images: Images | None = None) -> GroundContact:
    """The base row of the stem (virtual px) on the ground plane beside it; tree_box in virtual px. With
    `images` the map's plane is refined on their pixels (stereo/plane_refine.py); where that fails, the
    map's plane stands."""
    kept: list = []
    plane, rms, n = fit_ground_plane(dense, tree_box, stem_x_px, kept)
    if plane is None:
        return GroundContact(None, f"too little ground beside the stem in the dense map ({n} cells)", cells=n)
    plane_from = "dense map"
    if images is not None and rms <= MAX_RESIDUAL_PX:
        refined = refine_plane(images[0], images[1], images[2], plane, *kept)
        if refined.plane is not None:
            plane, plane_from = refined.plane, "pixels"
    a, b, c = plane
    if b <= 0:
        return GroundContact(None, "the fitted surface does not come nearer row by row: no ground", plane, rms, n,
                             plane_from)
    if rms > MAX_RESIDUAL_PX:
        return GroundContact(None, f"the ground fit is loose (rms {rms:.2f} px)", plane, rms, n, plane_from)
    y = (stem_disparity_px - a * stem_x_px - c) / b
    x1, y1, x2, y2 = tree_box
    if DISPARITY_PRECISION_PX / b > MAX_BASE_ERROR * (y2 - y1):
        return GroundContact(None, f"the ground's disparity grows too slowly ({b * 1000:.2f} px per 1000 rows) to "
                                   "place the base within 3 % of the tree's height", plane, rms, n, plane_from)
    lo, hi = BASE_WINDOW
    if not y1 + lo * (y2 - y1) <= y <= y1 + hi * (y2 - y1):
        return GroundContact(None, f"the ground reaches the stem's disparity at row {y:.0f}, far from the box's "
                                   f"lower end ({y2:.0f})", plane, rms, n, plane_from)
    return GroundContact(float(y), None, plane, rms, n, plane_from)


# Posture from the ground: a phone with no accelerometer reading (a photo from another app, no capture.json)
# still shows the ground, and the plane's disparity coefficients are its normal. With x, y centred on the
# principal point, a plane n . X = h (n the unit 'down', h the camera's height above it) has the disparity
# d = (B / h) (n_x x + n_y y + n_z f), so (a, b, c0 / f) is 'down' scaled by B / h. The ranges below are a
# handheld phone's, not tuned: an orchard photo is taken from 0.3-2.5 m above the ground, its optical axis
# within 35 degrees of level and its roll within 35 degrees of upright.
CAMERA_HEIGHT_MM = (300.0, 2500.0)
MAX_TILT_DEG = 35.0


@dataclass(frozen=True)
class GroundPosture:
    down: np.ndarray | None  # unit 'down' in the virtual (= upright main) camera frame, None when refused
    camera_height_mm: float | None
    pitch_deg: float | None
    roll_deg: float | None
    reason: str | None = None
    plane_from: str = "dense map"  # or "pixels": refined on the photos (stereo/plane_refine.py)

    def as_dict(self) -> dict:
        out = {"camera_height_mm": None if self.camera_height_mm is None else round(self.camera_height_mm, 1),
               "pitch_deg": None if self.pitch_deg is None else round(self.pitch_deg, 2),
               "roll_deg": None if self.roll_deg is None else round(self.roll_deg, 2), "plane_from": self.plane_from}
        if self.reason:
            out["reason"] = self.reason
        return out


def posture_from_ground(dense: DenseDisparity, base_y_px: float, stem_x_px: float, stem_band_px: float,
                        focal_px: float, cx_px: float, cy_px: float, baseline_mm: float, offset_px: float = 0.0,
                        images: Images | None = None) -> GroundPosture:
    """The camera's 'down' and height from the ground plane below the tree's base row (virtual px).

    Only the rows below the base are fitted: above it the tree's own lower canopy, at one depth, would pull
    the plane towards a wall and tilt the phone back. The map's disparities include the calibration's
    `offset_px` (what a plane at infinity shows), removed here. With `images` (the virtual main and
    ultra-wide images and the baseline direction) the map's plane is refined on their pixels
    (stereo/plane_refine.py): the pitch rests on the plane's row slope, which the map's staircase of
    disparities gets wrong over the few hundred rows below a tree."""
    kept: list = []
    plane, rms, n = _trimmed_plane(dense, (dense.origin_px[0], base_y_px, 1e9, 1e9),
                                   (stem_x_px - stem_band_px, stem_x_px + stem_band_px), kept)
    if plane is None:
        return GroundPosture(None, None, None, None, f"too little ground below the tree's base ({n} cells)")
    if rms > MAX_RESIDUAL_PX:
        return GroundPosture(None, None, None, None, f"the ground fit below the base is loose (rms {rms:.2f} px)")
    if images is not None:
        main_v, uw_v, baseline_dir = images
        refined = refine_plane(main_v, uw_v, baseline_dir, plane, *kept)
        if refined.plane is None:
            return GroundPosture(None, None, None, None, f"ground plane not refined: {refined.reason}")
        plane = refined.plane
    plane_from = "dense map" if images is None else "pixels"
    a, b, c = plane
    c0 = a * cx_px + b * cy_px + c - offset_px
    v = np.array([a, b, c0 / focal_px])
    norm = float(np.linalg.norm(v))
    if b <= 0 or norm == 0:
        return GroundPosture(None, None, None, None, "the ground below the base does not come nearer row by row")
    down = v / norm
    height = baseline_mm / norm
    pitch, roll = pitch_roll_deg(down)
    lo, hi = CAMERA_HEIGHT_MM
    if not lo <= height <= hi:
        why = f"the plane puts the phone {height / 1000:.2f} m above the ground (hand-held: {lo:g}-{hi:g} mm)"
        return GroundPosture(None, height, pitch, roll, why, plane_from)
    if abs(pitch) > MAX_TILT_DEG or abs(roll) > MAX_TILT_DEG:
        return GroundPosture(None, height, pitch, roll, f"the plane tilts the phone {pitch:.0f} deg in pitch and "
                                                        f"{roll:.0f} in roll (allowed {MAX_TILT_DEG:g})", plane_from)
    return GroundPosture(down, height, pitch, roll, None, plane_from)

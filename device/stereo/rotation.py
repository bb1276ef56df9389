"""Where the ultra-wide module really points: the modules' relative rotation from matched features.

No phone's ultra-wide module sits exactly parallel to its main module. With the baseline known (the
profile, capture.json) only the rotation R_main_from_uw is unknown, and every matched feature gives one
epipolar constraint on it: the main ray m, the rotated ultra-wide ray R q and the baseline b are coplanar,
m . (b x R q) = 0. Depth never enters, so the scene may have any shape.

The hard part. Of the three angles, two move points across the epipolar lines and are pinned by any
textured scene. The rotation about the axis perpendicular to the baseline within the image plane (pitch,
for our vertically stacked modules) moves points along the epipolar lines, exactly as depth does; only
its weak second-order term (a shift across the lines proportional to x*y / f^2) is seen. So per pair
(`estimate_rotation`) all three angles are estimated, and the weak one is reported as such, with its
(large) uncertainty; stereo/calibration.py pins it per unit from a far scene.

Estimation: both photos are resampled into one feature camera (the main camera at a working pixel focal,
the ultra-wide rotated by the prior and undistorted), SIFT matches with ratio + mutual tests, a RANSAC whose
model is the rotation alone (three points, the baseline fixed; a match counts only if its parallax puts it
in front of both cameras), then Levenberg-Marquardt on the Sampson distances. Uncertainty: sigma^2 (J^T J)^-1
from the final Jacobian (on simulator pairs it is right to within a factor of about 1.5).

Lens distortion. When the ultra-wide's distortion is unknown (no capture.json) it is estimated with the
rotation: per pair the radial k1, k2 (their across-epipolar pattern is odd in the across coordinate, unlike
any rotation's); from a far scene also the tangential p1, p2 (per pair, 2 p1 x y across the lines is exactly
the weak angle's pattern, so they are left alone there).

Focal ratio. Without a profile the pixel focals come from EXIF's 35 mm equivalents, whole millimetres, so
the ultra-wide's focal relative to the main's (the VFSF) can be a few per cent off. With fit_focal the
ultra-wide's focal scale is one more parameter (RANSAC and LM): a scale error moves points radially, and
its x part (for vertically stacked modules) crosses the epipolar lines in proportion to x, a pattern no
rotation makes (yaw shifts x by a constant, roll in proportion to y) and k1 only as x*r^2.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import cv2
import numpy as np

from applepheno.device.capture.camera2 import (
    android_undistort_points,
    euler_deg_from_rotation,
    opencv_from_android_distortion,
)
from applepheno.device.geometry import Intrinsics
from applepheno.device.stereo import features
from applepheno.device.stereo.least_squares import (  # noqa: F401 (so3_exp: calibration imports it from here)
    covariance,
    exp_batch,
    levenberg_marquardt,
    sigma_deg,
    so3_exp,
)

AXES = ("x", "y", "z")
AXIS_NAMES = {"x": "pitch", "y": "yaw", "z": "roll"}


@dataclass(frozen=True)
class EstimateOptions:
    detector: str = "sift"
    max_features: int = 5000
    max_side_px: int = 1600  # feature camera: the main image's long side at most this
    upsample: float = 1.0  # feature camera focal <= ultra-wide focal * upsample (no detail beyond it)
    ratio: float = 0.8
    threshold_px: float = 1.5  # Sampson distance of an inlier, px at the feature camera focal
    min_keypoints: int = 100
    min_matches: int = 40
    min_inliers: int = 30
    min_inlier_fraction: float = 0.2
    max_rotation_deg: float = 5.0  # from the prior: a module is never that far off; more means mismatched
    max_sigma_deg: float = 0.1  # a well-observed angle less certain than this is no estimate
    max_focal_scale: float = 0.1  # |log| of the ultra-wide focal scale: 35 mm rounding is a few per cent at most
    max_focal_sigma: float = 0.002  # a focal scale less certain than this (relative) is no estimate
    ransac_iters: int = 2000
    # Matches must lie in front of both cameras: parallax above -(tolerance), where the tolerance covers a
    # weak angle still wrong by up to about a degree, and below what the nearest plausible point gives.
    behind_tolerance_deg: float = 1.0
    min_depth_mm: float = 100.0
    seed: int = 0


@dataclass(frozen=True)
class RotationEstimate:
    """Relative rotation of the ultra-wide camera: v_main = R_main_from_uw @ v_uw (+ baseline)."""

    R_main_from_uw: np.ndarray
    angles_deg: tuple[float, float, float]  # (x pitch, y yaw, z roll), R = Rz Ry Rx (camera2 convention)
    sigma_deg: tuple[float, float, float]  # 1-sigma of each angle; nan where not estimated and not known
    n_inliers: int
    rms_px: float  # Sampson distance of the inliers, px at focal_px
    ok: bool
    reason: str | None
    weak_axis: str  # "x", "y" or "z": the camera axis closest to the weakly observed rotation axis
    weak_fixed: bool = False  # the weak angle was kept from the prior / calibration, not estimated
    n_matches: int = 0
    n_keypoints: tuple[int, int] = (0, 0)  # main, ultra-wide
    focal_px: float = 0.0  # pixel focal of the feature camera (unit of rms_px)
    disparity_px: tuple[float, float, float] = (math.nan, math.nan, math.nan)  # inliers' p10, p50, p90
    detector: str = ""
    # Estimated radial distortion of the ultra-wide when none was given (Android order k1 k2 k3 p1 p2, upright,
    # and its OpenCV equivalent k1 k2 p1 p2 k3 for warp_ultrawide); None when it was given or not estimated.
    uw_distortion_android: tuple[float, ...] | None = None
    uw_distortion_opencv: tuple[float, ...] | None = None
    # With fit_focal: the ultra-wide's true pixel focal over the one given (multiply its focal_px by this),
    # and its 1-sigma; nan sigma where not estimated.
    uw_focal_scale: float = 1.0
    uw_focal_scale_sigma: float = math.nan

    @property
    def focal_estimated(self) -> bool:
        return math.isfinite(self.uw_focal_scale_sigma)

    @property
    def weak_angle_deg(self) -> float:
        return self.angles_deg[AXES.index(self.weak_axis)]

    @property
    def weak_sigma_deg(self) -> float:
        return self.sigma_deg[AXES.index(self.weak_axis)]

    def summary(self) -> str:
        ang = ", ".join(
            f"{a}({AXIS_NAMES[a]})={v:+.4f}+-{s:.4f}{' weak' if a == self.weak_axis else ''}"
            for a, v, s in zip(AXES, self.angles_deg, self.sigma_deg))
        head = "ok" if self.ok else f"refused: {self.reason}"
        if self.focal_estimated:
            ang += f" deg; uw focal x{self.uw_focal_scale:.5f}+-{self.uw_focal_scale_sigma:.5f}"
        else:
            ang += " deg"
        return (f"{head}; {ang}; inliers {self.n_inliers}/{self.n_matches}, rms {self.rms_px:.3f} px "
                f"at f={self.focal_px:.0f} px")


# --- rotations ---------------------------------------------------------------------------------------

def rotation_angle_deg(r: np.ndarray) -> float:
    """Angle of a rotation matrix (e.g. of R_a^T R_b, the disagreement of two estimates)."""
    c = (np.trace(np.asarray(r, float)) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def weak_axis_vector(baseline_mm: Sequence[float]) -> np.ndarray:
    """Unit axis of the weakly observed rotation: perpendicular to the baseline, within the image plane."""
    b = np.asarray(baseline_mm, float)
    w = np.cross(b / np.linalg.norm(b), [0.0, 0.0, 1.0])
    n = np.linalg.norm(w)
    if n < 1e-6:  # baseline along the optical axis: no single weak axis; call it x
        return np.array([1.0, 0.0, 0.0])
    w = w / n
    return w if w[np.argmax(np.abs(w))] > 0 else -w


def weak_axis_name(baseline_mm: Sequence[float]) -> str:
    return AXES[int(np.argmax(np.abs(weak_axis_vector(baseline_mm))))]


# --- the feature camera --------------------------------------------------------------------------------

def feature_camera(main: Intrinsics, uw: Intrinsics, max_side_px: int = 1600, upsample: float = 1.0) -> Intrinsics:
    """The main camera at the pixel focal features are matched at."""
    f = min(main.focal_px, uw.focal_px * upsample, main.focal_px * max_side_px / max(main.width_px, main.height_px))
    return main.scaled(f / main.focal_px)


def resample(img: np.ndarray, src: Intrinsics, dst: Intrinsics, rotation: np.ndarray | None = None,
             distortion: Sequence[float] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Image and validity mask of `img` seen by camera `dst` (one remap; low-passed first when shrinking).

    `rotation` maps the source camera frame into the destination frame (R_dst_from_src), `distortion` is
    the source's OpenCV model. Unlike a resize the pixel geometry is exact, which a hundredth of a degree needs.
    """
    s = dst.focal_px / src.focal_px
    if s < 0.8:
        sigma = 0.5 * math.sqrt(1.0 / (s * s) - 1.0)
        img = cv2.GaussianBlur(img, (0, 0), sigma)
    r = np.eye(3) if rotation is None else np.asarray(rotation, float)
    dist = np.asarray(distortion if distortion is not None else [0.0] * 5, float)
    size = (dst.width_px, dst.height_px)
    mx, my = cv2.initUndistortRectifyMap(src.matrix(), dist, r, dst.matrix(), size, cv2.CV_32FC1)
    out = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    valid = ((mx >= 0) & (mx <= src.width_px - 1) & (my >= 0) & (my <= src.height_px - 1)).astype(np.uint8)
    # Keypoints near the border see the black fill; keep them a descriptor's radius away.
    valid = cv2.erode(valid * 255, np.ones((15, 15), np.uint8))
    return out, valid


@dataclass(frozen=True)
class Correspondences:
    """Matched rays of one pair in the feature camera: m in the main frame, v in the prior-rotated uw frame."""

    m: np.ndarray  # (N, 3), z = 1
    v: np.ndarray  # (N, 3), z = 1: R_prior @ q_uw, normalised
    pts_main: np.ndarray  # (N, 2) px in the feature camera
    pts_uw: np.ndarray
    camera: Intrinsics
    prior_R: np.ndarray
    b_hat: np.ndarray  # unit baseline, main frame
    n_keypoints: tuple[int, int]
    detector: str
    baseline_length_mm: float
    # Normalised coordinates of the matches in the ultra-wide photo as taken (distortion not removed), when
    # its distortion is unknown (None when it was given and removed by the resampling).
    q_distorted: np.ndarray | None = None
    # Normalised ultra-wide coordinates as given (prior rotation undone; distortion removed when it was known).
    q_uw: np.ndarray | None = None

    @property
    def focal_px(self) -> float:
        return self.camera.focal_px

    def __len__(self) -> int:
        return len(self.m)

    def uw_rays(self, kappa: Sequence[float] | None = None, log_focal_scale: float = 0.0) -> np.ndarray:
        """v for a distortion of the ultra-wide (Android model, distorted -> ideal): kappa = (k1, k2) radial,
        or (k1, k2, p1, p2) with the tangential pair; and for its focal scaled by exp(log_focal_scale)."""
        has_kappa = kappa is not None and self.q_distorted is not None and np.any(kappa)
        if not has_kappa and log_focal_scale == 0.0:
            return self.v
        q = self.q_distorted if self.q_distorted is not None else self.q_uw
        q = q * math.exp(-log_focal_scale)  # a longer focal puts a pixel's ray nearer the axis
        if has_kappa:
            q = android_undistort_points(q, _android5(kappa))
        return _prior_rays(q, self.prior_R)


def _prior_rays(q: np.ndarray, prior: np.ndarray) -> np.ndarray:
    """Normalised ultra-wide coordinates (..., 2) -> prior-rotated rays with z = 1."""
    v = np.concatenate([q, np.ones(q.shape[:-1] + (1,))], axis=-1) @ prior.T
    return v / v[..., 2:3]


def correspondences(main_img: np.ndarray, main_intr: Intrinsics, uw_img: np.ndarray, uw_intr: Intrinsics,
                    baseline_mm: Sequence[float], prior_R: np.ndarray | None = None,
                    main_distortion: Sequence[float] | None = None, uw_distortion: Sequence[float] | None = None,
                    opts: EstimateOptions | None = None) -> Correspondences:
    opts = opts or EstimateOptions()
    cam = feature_camera(main_intr, uw_intr, opts.max_side_px, opts.upsample)
    prior = np.eye(3) if prior_R is None else np.asarray(prior_R, float)
    main_f, main_mask = resample(main_img, main_intr, cam, None, main_distortion)
    uw_f, uw_mask = resample(uw_img, uw_intr, cam, prior, uw_distortion)
    mt = features.match_images(main_f, uw_f, opts.detector, opts.max_features, opts.ratio, main_mask, uw_mask)

    def rays(p: np.ndarray) -> np.ndarray:
        return np.column_stack([(p[:, 0] - cam.cx_px) / cam.focal_px, (p[:, 1] - cam.cy_px) / cam.focal_px,
                                np.ones(len(p))])

    b = np.asarray(baseline_mm, float)
    v = rays(mt.pts_b)
    q = v @ prior  # undo the prior rotation: R_prior^T v
    q = q[:, :2] / q[:, 2:3]
    q_d = q if uw_distortion is None or not np.any(uw_distortion) else None
    return Correspondences(rays(mt.pts_a), v, mt.pts_a, mt.pts_b, cam, prior, b / np.linalg.norm(b),
                           (mt.n_keypoints_a, mt.n_keypoints_b), mt.detector, float(np.linalg.norm(b)), q_d, q)


# --- epipolar residuals --------------------------------------------------------------------------------

def sampson_px(m: np.ndarray, v: np.ndarray, rot: np.ndarray, b_hat: np.ndarray, focal_px: float) -> np.ndarray:
    """Signed Sampson distance of each match under E = [b]x R, px; rot may be (3, 3) or a batch (H, 3, 3).

    m and v are image rays with z = 1, so the distance is measured in the two images' pixels.
    """
    rot = np.asarray(rot, float)
    batch = rot.ndim == 3
    rb = rot if batch else rot[None]
    vr = np.einsum("hij,hnj->hni" if v.ndim == 3 else "hij,nj->hni", rb, v)  # R v (v may be per hypothesis)
    bv = np.cross(b_hat, vr)  # E v
    e = np.einsum("ni,hni->hn", m, bv)
    etm = np.einsum("hji,nj->hni", rb, np.cross(m, b_hat))  # E^T m = R^T (m x b)
    g = bv[..., 0] ** 2 + bv[..., 1] ** 2 + etm[..., 0] ** 2 + etm[..., 1] ** 2
    s = focal_px * e / np.sqrt(np.maximum(g, 1e-300))
    return s if batch else s[0]


def signed_disparity_px(m: np.ndarray, v: np.ndarray, rot: np.ndarray, b_hat: np.ndarray,
                        focal_px: float) -> np.ndarray:
    """Parallax of each match along the baseline, px: positive in front of both cameras, 0 at infinity."""
    mu = m / np.linalg.norm(m, axis=1, keepdims=True)
    r = v @ np.asarray(rot, float).T
    r = r / np.linalg.norm(r, axis=1, keepdims=True)
    br = np.cross(b_hat, r)
    return focal_px * np.einsum("ni,ni->n", br, np.cross(mu, r)) / np.maximum(np.linalg.norm(br, axis=1), 1e-12)


def transfer_residual_px(m: np.ndarray, v: np.ndarray, rot: np.ndarray, b_hat: np.ndarray, focal_px: float,
                         offset_px: float) -> np.ndarray:
    """Far scene: main point minus the rotated ultra-wide point shifted by a constant disparity (N, 2), px."""
    r = v @ np.asarray(rot, float).T
    pred = r[:, :2] / r[:, 2:3]
    bi = b_hat[:2] / max(np.linalg.norm(b_hat[:2]), 1e-12)
    # A point's ultra-wide image lies at p_main - d * b_dir, so the main point is the uw point + d * b_dir.
    return focal_px * (m[:, :2] - pred) - offset_px * bi[None]


# --- robust estimation ---------------------------------------------------------------------------------

def _ransac(m: np.ndarray, v: np.ndarray, b_hat: np.ndarray, focal_px: float, threshold_px: float,
            iters: int, rng: np.random.Generator, basis: np.ndarray,
            disparity_range_px: tuple[float, float] = (-math.inf, math.inf),
            q: np.ndarray | None = None, prior: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """Best rotation (near the identity: v is already prior-rotated) by MSAC over 3-point samples, and
    with q (the ultra-wide's normalised coordinates, v = prior-rotated q) the log of its focal scale too,
    from 4-point samples.

    A match counts as an inlier only when it is near its epipolar line and its parallax is in range (in
    front of both cameras), so a hypothesis whose weak angle ran away cannot win on the epipolar fit alone.
    """
    n, fit_scale = len(m), q is not None
    n_par = basis.shape[1] + fit_scale
    size = max(3, n_par)
    mu = m / np.linalg.norm(m, axis=1, keepdims=True)
    d_lo, d_hi = disparity_range_px
    mb = np.cross(m, b_hat)
    bv0 = np.cross(b_hat, v)
    den = np.sqrt(bv0[:, 0] ** 2 + bv0[:, 1] ** 2 + mb[:, 0] ** 2 + mb[:, 1] ** 2)
    best_r, best_ls, best_cost, done, chunk = np.eye(3), 0.0, math.inf, 0, 200
    thr2 = threshold_px ** 2
    # A small ridge keeps the weak angle of a 3-point solve from running away (it barely moves residuals).
    ridge = 1e-2 * np.eye(n_par)

    def sample_e(rh: np.ndarray, vs: np.ndarray, ms: np.ndarray, ws: np.ndarray) -> np.ndarray:
        return np.einsum("hsi,hsi->hs", ms, np.cross(b_hat, np.einsum("hij,hsj->hsi", rh, vs))) * ws

    while done < iters:
        idx = rng.integers(0, n, size=(chunk, size))
        idx = idx[np.all(np.diff(np.sort(idx, axis=1), axis=1) > 0, axis=1)]
        h = len(idx)
        rh, ls = np.repeat(np.eye(3)[None], h, axis=0), np.zeros(h)
        ms, vs, mbs, ws = m[idx], v[idx], mb[idx], 1.0 / den[idx]
        for _ in range(3):  # Gauss-Newton on the sample: e(exp(w) R) ~ e0 + a . w
            if fit_scale:
                vs = _prior_rays(q[idx] * np.exp(-ls)[:, None, None], prior)
            vr = np.einsum("hij,hsj->hsi", rh, vs)
            e0 = np.einsum("hsi,hsi->hs", ms, np.cross(b_hat, vr)) * ws
            a = -np.cross(mbs, vr) * ws[..., None]
            a = a @ basis
            if fit_scale:  # d e / d log-scale, by central difference
                dq = 1e-5
                ep = sample_e(rh, _prior_rays(q[idx] * np.exp(-ls - dq)[:, None, None], prior), ms, ws)
                em = sample_e(rh, _prior_rays(q[idx] * np.exp(-ls + dq)[:, None, None], prior), ms, ws)
                a = np.concatenate([a, ((ep - em) / (2 * dq))[..., None]], axis=2)
            ata = np.einsum("hsi,hsj->hij", a, a) + ridge
            atb = np.einsum("hsi,hs->hi", a, e0)
            try:
                step = -np.linalg.solve(ata, atb[..., None])[..., 0]
            except np.linalg.LinAlgError:
                step = np.zeros((h, n_par))
            rh = exp_batch(step[:, :basis.shape[1]] @ basis.T) @ rh
            if fit_scale:
                ls = ls + step[:, -1]
        vh = _prior_rays(q[None] * np.exp(-ls)[:, None, None], prior) if fit_scale else v
        s = sampson_px(m, vh, rh, b_hat, focal_px)
        r = np.einsum("hij,hnj->hni" if vh.ndim == 3 else "hij,nj->hni", rh, vh)
        r /= np.linalg.norm(r, axis=2, keepdims=True)
        br = np.cross(b_hat, r)
        d = focal_px * np.einsum("hni,hni->hn", br, np.cross(mu[None], r)) / np.maximum(
            np.linalg.norm(br, axis=2), 1e-12)
        s2 = np.where((d > d_lo) & (d < d_hi), s * s, thr2)
        cost = np.minimum(s2, thr2).sum(axis=1)
        k = int(np.argmin(cost))
        if cost[k] < best_cost:
            best_cost, best_r, best_ls = float(cost[k]), rh[k], float(ls[k])
            frac = float(np.mean(s2[k] < thr2))
            # Stop once a sample of three inliers has been drawn with 99.9 % confidence.
            if frac > 0:
                need = math.log(1e-3) / math.log(max(1e-12, 1 - min(frac, 0.999) ** size))
                iters = min(iters, max(200, int(need)))
        done += chunk
    return best_r, best_ls


def _basis(baseline_mm: Sequence[float], fix_weak: bool) -> np.ndarray:
    if not fix_weak:
        return np.eye(3)
    w = weak_axis_vector(baseline_mm)
    # Two unit vectors orthogonal to the weak axis span the well-observed rotations.
    u, _, _ = np.linalg.svd(np.eye(3) - np.outer(w, w))
    return u[:, :2]


def _refused(reason: str, weak: str, corr: Correspondences | None = None, n_inliers: int = 0,
             prior: np.ndarray | None = None) -> RotationEstimate:
    r = np.eye(3) if prior is None else np.asarray(prior, float)
    nan3 = (math.nan, math.nan, math.nan)
    return RotationEstimate(
        r, euler_deg_from_rotation(r), nan3, n_inliers, math.nan, False, reason, weak,
        n_matches=0 if corr is None else len(corr), n_keypoints=(0, 0) if corr is None else corr.n_keypoints,
        focal_px=0.0 if corr is None else corr.focal_px, detector="" if corr is None else corr.detector)


def disparity_range_px(corr: Correspondences, opts: EstimateOptions) -> tuple[float, float]:
    """Parallax a true match can have: from slightly behind infinity (a weak angle still wrong by up to
    opts.behind_tolerance_deg) to the nearest plausible point."""
    f = corr.focal_px
    d_min = -(2.0 + f * math.tan(math.radians(opts.behind_tolerance_deg)))
    return d_min, f * corr.baseline_length_mm / opts.min_depth_mm - d_min


def epipolar_inliers(corr: Correspondences, rot: np.ndarray, opts: EstimateOptions,
                     kappa: Sequence[float] | None = None, threshold_px: float | None = None,
                     log_focal_scale: float = 0.0) -> np.ndarray:
    """Matches close to their epipolar lines whose parallax puts them in front of both cameras."""
    f = corr.focal_px
    v = corr.uw_rays(kappa, log_focal_scale)
    thr = opts.threshold_px if threshold_px is None else threshold_px
    ok = np.abs(sampson_px(corr.m, v, rot, corr.b_hat, f)) < thr
    d = signed_disparity_px(corr.m, v, rot, corr.b_hat, f)
    d_min, d_max = disparity_range_px(corr, opts)
    return ok & (d > d_min) & (d < d_max)


@dataclass(frozen=True)
class _Fit:
    rot: np.ndarray  # residual rotation, applied to corr.v
    kappa: np.ndarray  # estimated (k1, k2) of the ultra-wide, or empty
    log_focal_scale: float  # estimated log of the ultra-wide's focal scale, 0 when not fitted
    inliers: np.ndarray
    res: np.ndarray
    jac: np.ndarray
    basis: np.ndarray
    n_ransac_inliers: int


def _fit_epipolar(corr: Correspondences, opts: EstimateOptions, fix_weak: bool, fit_distortion: bool,
                  fit_focal: bool = False) -> _Fit:
    """RANSAC on the rotation (+ focal scale), then LM on rotation (+ radial distortion, + focal scale) with
    inliers re-selected. The LM's extra parameters are [k1, k2] (fit_distortion) then [log focal scale].

    An unknown distortion moves points by several px near the corners, and an unknown focal ratio by up to
    tens of px at the edges, so the first inlier sets are taken with a wider threshold that narrows as the
    model improves.
    """
    basis = _basis(corr.b_hat, fix_weak)
    rng = np.random.default_rng(opts.seed)
    f = corr.focal_px
    nk = 2 if fit_distortion else 0
    schedule = [4.0, 2.0, 1.0, 1.0, 1.0] if fit_distortion or fit_focal else [1.0, 1.0, 1.0]
    thr0 = opts.threshold_px * schedule[0]
    q = corr.q_distorted if corr.q_distorted is not None else corr.q_uw
    rot, ls = _ransac(corr.m, corr.v, corr.b_hat, f, thr0, opts.ransac_iters, rng, basis,
                      disparity_range_px(corr, opts), q if fit_focal else None, corr.prior_R)
    extra = np.array([0.0] * nk + ([ls] if fit_focal else []))

    def split(e: np.ndarray) -> tuple[np.ndarray, float]:
        return e[:nk], (float(e[nk]) if fit_focal else 0.0)

    def inliers(r: np.ndarray, e: np.ndarray, thr: float) -> np.ndarray:
        return epipolar_inliers(corr, r, opts, split(e)[0], thr, split(e)[1])

    inl = inliers(rot, extra, thr0)
    n_ransac = int(inl.sum())
    res, jac = np.zeros(0), np.zeros((0, basis.shape[1] + len(extra)))
    need = basis.shape[1] + len(extra) + 2
    for k, mult in enumerate(schedule + [None]):
        if inl.sum() < need or (mult is None and len(res) == inl.sum()):
            break
        # (mult None: the schedule ran out while the inliers still changed, a last fit on the last set)
        def residual(r: np.ndarray, e: np.ndarray, inl=inl) -> np.ndarray:
            return sampson_px(corr.m[inl], corr.uw_rays(*split(e))[inl], r, corr.b_hat, f)

        rot, extra, res, jac = levenberg_marquardt(residual, rot, basis, extra)
        if mult is None:
            break
        nxt = schedule[min(k + 1, len(schedule) - 1)]
        new = inliers(rot, extra, opts.threshold_px * nxt)
        if np.array_equal(new, inl) and mult == 1.0:
            break
        inl = new
    kappa, ls = split(extra)
    return _Fit(rot, kappa, ls, inl, res, jac, basis, n_ransac)


def _android5(kappa: Sequence[float]) -> tuple[float, float, float, float, float]:
    """(k1, k2) or (k1, k2, p1, p2) -> Android's [k1, k2, k3, p1, p2]."""
    k = [float(v) for v in kappa]
    return (k[0], k[1], 0.0, k[2], k[3]) if len(k) == 4 else (k[0], k[1], 0.0, 0.0, 0.0)


def distortion_fields(corr: Correspondences, kappa: np.ndarray) -> dict:
    if len(kappa) == 0:
        return {}
    android = _android5(kappa)
    return {"uw_distortion_android": android, "uw_distortion_opencv": opencv_from_android_distortion(android)[0]}


def estimate_from_correspondences(corr: Correspondences, opts: EstimateOptions | None = None,
                                  fix_weak: bool = False, weak_sigma_deg: float = math.nan,
                                  fit_distortion: bool = False, fit_focal: bool = False) -> RotationEstimate:
    opts = opts or EstimateOptions()
    weak = weak_axis_name(corr.b_hat)
    prior = corr.prior_R
    n_main, n_uw = corr.n_keypoints
    if min(n_main, n_uw) < opts.min_keypoints:
        return _refused(f"too little texture: {n_main} features in the main image, {n_uw} in the ultra-wide "
                        f"(need {opts.min_keypoints} in each)", weak, corr, prior=prior)
    if len(corr) < opts.min_matches:
        return _refused(f"too few feature matches: {len(corr)} pass the ratio and mutual tests "
                        f"(need {opts.min_matches}): too little distinctive texture, or not the same scene",
                        weak, corr, prior=prior)
    fit_distortion = fit_distortion and corr.q_distorted is not None
    fit = _fit_epipolar(corr, opts, fix_weak, fit_distortion, fit_focal)
    n_in = int(fit.inliers.sum())
    rot = fit.rot @ prior
    frac = n_in / len(corr)
    f = corr.focal_px
    if n_in < opts.min_inliers and fit.n_ransac_inliers >= max(opts.min_inliers, 2 * n_in + 10):
        return _refused(f"inconsistent fit: {fit.n_ransac_inliers} of {len(corr)} matches fit one rotation, but "
                        f"only {n_in} once the fit is refined; an unknown lens distortion? (fit_distortion=True "
                        "estimates the ultra-wide's)", weak, corr, n_in, prior)
    if n_in < opts.min_inliers or len(fit.res) != n_in:
        return _refused(f"mismatched pair: only {n_in} of {len(corr)} feature matches fit one relative rotation "
                        f"(need {opts.min_inliers}): not the same scene?", weak, corr, n_in, prior)
    cov = covariance(fit.jac, fit.res)
    sig = sigma_deg(cov, fit.basis)
    if fix_weak:
        sig[AXES.index(weak)] = weak_sigma_deg
    focal = {}
    if fit_focal:  # the last extra parameter; d(scale) = scale * d(log scale)
        scale = math.exp(fit.log_focal_scale)
        focal = {"uw_focal_scale": scale, "uw_focal_scale_sigma": scale * math.sqrt(max(cov[-1, -1], 0.0))}
    v = corr.uw_rays(fit.kappa, fit.log_focal_scale)
    disp = signed_disparity_px(corr.m[fit.inliers], v[fit.inliers], fit.rot, corr.b_hat, f)
    est = RotationEstimate(
        rot, euler_deg_from_rotation(rot), tuple(float(s) for s in sig), n_in,
        float(np.sqrt(np.mean(fit.res ** 2))), True, None, weak, fix_weak, len(corr), corr.n_keypoints, f,
        tuple(float(d) for d in np.percentile(disp, [10, 50, 90])), corr.detector,
        **distortion_fields(corr, fit.kappa), **focal)
    turn = rotation_angle_deg(fit.rot)
    strong = [s for a, s in zip(AXES, sig) if a != weak]
    if frac < opts.min_inlier_fraction:
        return replace(est, ok=False, reason=f"mismatched pair: only {100 * frac:.0f}% of {len(corr)} feature "
                       "matches fit one relative rotation (not the same scene? moving content?)")
    if turn > opts.max_rotation_deg:
        return replace(est, ok=False, reason=f"mismatched pair: the matches imply a {turn:.1f} degree turn of the "
                       f"ultra-wide from its expected pose (a module is off by at most {opts.max_rotation_deg:g})")
    if max(strong) > opts.max_sigma_deg:
        return replace(est, ok=False, reason=f"rotation poorly constrained (sigma {max(strong):.3f} degree); "
                       "the matched features cover too little of the image")
    if fit_focal and abs(fit.log_focal_scale) > opts.max_focal_scale:
        return replace(est, ok=False, reason=f"implausible focal ratio: the matches put the ultra-wide's focal "
                       f"{100 * (est.uw_focal_scale - 1):+.1f}% from the one given (35 mm rounding is a few %)")
    if fit_focal and est.uw_focal_scale_sigma > opts.max_focal_sigma:
        sig_pct = 100 * est.uw_focal_scale_sigma
        return replace(est, ok=False, reason=f"focal ratio poorly constrained (sigma {sig_pct:.2f}%); the matched "
                       "features cover too little of the image's width")
    return est


def estimate_rotation(main_img: np.ndarray, main_intr: Intrinsics, uw_img: np.ndarray, uw_intr: Intrinsics,
                      baseline_mm: Sequence[float], prior_R: np.ndarray | None = None, *,
                      main_distortion: Sequence[float] | None = None, uw_distortion: Sequence[float] | None = None,
                      fix_weak: bool = False, weak_sigma_deg: float = math.nan, fit_distortion: bool = False,
                      fit_focal: bool = False, opts: EstimateOptions | None = None) -> RotationEstimate:
    """Relative rotation R_main_from_uw of a pair from feature matches, the baseline and intrinsics known.

    Images are BGR or grey at any resolution, with the intrinsics of exactly those images; distortion in
    OpenCV's order (k1 k2 p1 p2 k3). With fix_weak the weak angle stays at the prior's value. With
    fit_distortion (and no uw_distortion given) the ultra-wide's radial distortion k1, k2 is estimated too:
    it moves points across the epipolar lines in a pattern (odd in the across coordinate) no rotation makes.
    With fit_focal the ultra-wide's pixel focal is scaled too (est.uw_focal_scale, for EXIF-only intrinsics).
    A pair that cannot give an estimate comes back with ok=False and a reason (never an exception).
    """
    opts = opts or EstimateOptions()
    corr = correspondences(main_img, main_intr, uw_img, uw_intr, baseline_mm, prior_R, main_distortion,
                           uw_distortion, opts)
    return estimate_from_correspondences(corr, opts, fix_weak, weak_sigma_deg, fit_distortion, fit_focal)

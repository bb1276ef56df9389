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
        return (f"{head}; {ang} deg; inliers {self.n_inliers}/{self.n_matches}, rms {self.rms_px:.3f} px "
                f"at f={self.focal_px:.0f} px")


# --- rotations ---------------------------------------------------------------------------------------

def _exp_batch(w: np.ndarray) -> np.ndarray:
    """Rodrigues for a batch of rotation vectors (H, 3) -> (H, 3, 3)."""
    w = np.atleast_2d(w)
    th = np.linalg.norm(w, axis=1)
    safe = np.where(th < 1e-12, 1.0, th)
    k = w / safe[:, None]
    kx = np.zeros((len(w), 3, 3))
    kx[:, 0, 1], kx[:, 0, 2], kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    kx[:, 1, 0], kx[:, 2, 0], kx[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    s, c = np.sin(th)[:, None, None], (1 - np.cos(th))[:, None, None]
    return np.eye(3)[None] + s * kx + c * (kx @ kx)


def so3_exp(w: np.ndarray) -> np.ndarray:
    return _exp_batch(np.asarray(w, float).reshape(1, 3))[0]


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

    @property
    def focal_px(self) -> float:
        return self.camera.focal_px

    def __len__(self) -> int:
        return len(self.m)

    def uw_rays(self, kappa: Sequence[float] | None = None) -> np.ndarray:
        """v for a distortion of the ultra-wide (Android model, distorted -> ideal): kappa = (k1, k2) radial,
        or (k1, k2, p1, p2) with the tangential pair."""
        if kappa is None or self.q_distorted is None or not np.any(kappa):
            return self.v
        q = android_undistort_points(self.q_distorted, _android5(kappa))
        v = np.column_stack([q, np.ones(len(q))]) @ self.prior_R.T
        return v / v[:, 2:3]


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
    q_d = None
    if uw_distortion is None or not np.any(uw_distortion):
        q = v @ prior  # undo the prior rotation: R_prior^T v
        q_d = q[:, :2] / q[:, 2:3]
    return Correspondences(rays(mt.pts_a), v, mt.pts_a, mt.pts_b, cam, prior, b / np.linalg.norm(b),
                           (mt.n_keypoints_a, mt.n_keypoints_b), mt.detector, float(np.linalg.norm(b)), q_d)


# --- epipolar residuals --------------------------------------------------------------------------------

def sampson_px(m: np.ndarray, v: np.ndarray, rot: np.ndarray, b_hat: np.ndarray, focal_px: float) -> np.ndarray:
    """Signed Sampson distance of each match under E = [b]x R, px; rot may be (3, 3) or a batch (H, 3, 3).

    m and v are image rays with z = 1, so the distance is measured in the two images' pixels.
    """
    rot = np.asarray(rot, float)
    batch = rot.ndim == 3
    rb = rot if batch else rot[None]
    vr = np.einsum("hij,nj->hni", rb, v)  # R v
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
            disparity_range_px: tuple[float, float] = (-math.inf, math.inf)) -> np.ndarray:
    """Best rotation (near the identity: v is already prior-rotated) by MSAC over 3-point samples.

    A match counts as an inlier only when it is near its epipolar line and its parallax is in range (in
    front of both cameras), so a hypothesis whose weak angle ran away cannot win on the epipolar fit alone.
    """
    n = len(m)
    mu = m / np.linalg.norm(m, axis=1, keepdims=True)
    d_lo, d_hi = disparity_range_px
    mb = np.cross(m, b_hat)
    bv0 = np.cross(b_hat, v)
    den = np.sqrt(bv0[:, 0] ** 2 + bv0[:, 1] ** 2 + mb[:, 0] ** 2 + mb[:, 1] ** 2)
    best_r, best_cost, done, chunk = np.eye(3), math.inf, 0, 200
    thr2 = threshold_px ** 2
    # A small ridge keeps the weak angle of a 3-point solve from running away (it barely moves residuals).
    ridge = 1e-2 * np.eye(basis.shape[1])
    while done < iters:
        idx = rng.integers(0, n, size=(chunk, 3))
        idx = idx[(idx[:, 0] != idx[:, 1]) & (idx[:, 0] != idx[:, 2]) & (idx[:, 1] != idx[:, 2])]
        h = len(idx)
        rh = np.repeat(np.eye(3)[None], h, axis=0)
        ms, vs, mbs, ws = m[idx], v[idx], mb[idx], 1.0 / den[idx]
        for _ in range(3):  # Gauss-Newton on the sample: e(exp(w) R) ~ e0 + a . w
            vr = np.einsum("hij,hsj->hsi", rh, vs)
            e0 = np.einsum("hsi,hsi->hs", ms, np.cross(b_hat, vr)) * ws
            a = -np.cross(mbs, vr) * ws[..., None]
            a = a @ basis
            ata = np.einsum("hsi,hsj->hij", a, a) + ridge
            atb = np.einsum("hsi,hs->hi", a, e0)
            try:
                step = -np.linalg.solve(ata, atb[..., None])[..., 0]
            except np.linalg.LinAlgError:
                step = np.zeros((h, basis.shape[1]))
            rh = _exp_batch(step @ basis.T) @ rh
        s = sampson_px(m, v, rh, b_hat, focal_px)
        r = np.einsum("hij,nj->hni", rh, v)
        r /= np.linalg.norm(r, axis=2, keepdims=True)
        br = np.cross(b_hat, r)
        d = focal_px * np.einsum("hni,hni->hn", br, np.cross(mu[None], r)) / np.maximum(
            np.linalg.norm(br, axis=2), 1e-12)
        s2 = np.where((d > d_lo) & (d < d_hi), s * s, thr2)
        cost = np.minimum(s2, thr2).sum(axis=1)
        k = int(np.argmin(cost))
        if cost[k] < best_cost:
            best_cost, best_r = float(cost[k]), rh[k]
            frac = float(np.mean(s2[k] < thr2))
            # Stop once a sample of three inliers has been drawn with 99.9 % confidence.
            if frac > 0:
                need = math.log(1e-3) / math.log(max(1e-12, 1 - min(frac, 0.999) ** 3))
                iters = min(iters, max(200, int(need)))
        done += chunk
    return best_r


def levenberg_marquardt(residual, rot0: np.ndarray, basis: np.ndarray, extra0: Sequence[float] = (), iters: int = 30,
        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Levenberg-Marquardt over rotations exp(basis @ a) @ rot0 and extra parameters (offset, distortion).

    residual(rot, extra) -> residual vector (px). Returns R, extra, residuals, Jacobian (px/rad, px/unit).
    """
    n_rot, h = basis.shape[1], 1e-6
    rot, extra, lam = rot0, np.asarray(extra0, float).copy(), 1e-3

    def jacobian(rot: np.ndarray, extra: np.ndarray) -> np.ndarray:
        cols = [(residual(so3_exp(h * basis[:, j]) @ rot, extra) - residual(so3_exp(-h * basis[:, j]) @ rot, extra))
                / (2 * h) for j in range(n_rot)]
        for j in range(len(extra)):
            e = np.zeros(len(extra))
            e[j] = h
            cols.append((residual(rot, extra + e) - residual(rot, extra - e)) / (2 * h))
        return np.column_stack(cols)

    r = residual(rot, extra)
    cost = float(r @ r)
    for _ in range(iters):
        jac = jacobian(rot, extra)
        a, g = jac.T @ jac, jac.T @ r
        improved = False
        for _ in range(10):
            step = -np.linalg.solve(a + lam * np.diag(np.diag(a) + 1e-12), g)
            cand_rot, cand_extra = so3_exp(basis @ step[:n_rot]) @ rot, extra + step[n_rot:]
            rc = residual(cand_rot, cand_extra)
            cc = float(rc @ rc)
            if cc <= cost:
                rot, extra, r, cost, lam, improved = cand_rot, cand_extra, rc, cc, max(lam / 3, 1e-9), True
                break
            lam *= 4
        if not improved or np.linalg.norm(step) < 1e-11:
            break
    return rot, extra, r, jacobian(rot, extra)


def _basis(baseline_mm: Sequence[float], fix_weak: bool) -> np.ndarray:
    if not fix_weak:
        return np.eye(3)
    w = weak_axis_vector(baseline_mm)
    # Two unit vectors orthogonal to the weak axis span the well-observed rotations.
    u, _, _ = np.linalg.svd(np.eye(3) - np.outer(w, w))
    return u[:, :2]


def covariance(jac: np.ndarray, res: np.ndarray) -> np.ndarray:
    dof = max(1, len(res) - jac.shape[1])
    return float(res @ res) / dof * np.linalg.pinv(jac.T @ jac)


def sigma_deg(cov: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """1-sigma of the rotation about x, y, z from the rotation block of a parameter covariance."""
    k = basis.shape[1]
    cov3 = basis @ cov[:k, :k] @ basis.T
    return np.degrees(np.sqrt(np.maximum(np.diag(cov3), 0.0)))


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
                     kappa: Sequence[float] | None = None, threshold_px: float | None = None) -> np.ndarray:
    """Matches close to their epipolar lines whose parallax puts them in front of both cameras."""
    f = corr.focal_px
    v = corr.uw_rays(kappa)
    thr = opts.threshold_px if threshold_px is None else threshold_px
    ok = np.abs(sampson_px(corr.m, v, rot, corr.b_hat, f)) < thr
    d = signed_disparity_px(corr.m, v, rot, corr.b_hat, f)
    d_min, d_max = disparity_range_px(corr, opts)
    return ok & (d > d_min) & (d < d_max)


@dataclass(frozen=True)
class _Fit:
    rot: np.ndarray  # residual rotation, applied to corr.v
    kappa: np.ndarray  # estimated (k1, k2) of the ultra-wide, or empty
    inliers: np.ndarray
    res: np.ndarray
    jac: np.ndarray
    basis: np.ndarray
    n_ransac_inliers: int


def _fit_epipolar(corr: Correspondences, opts: EstimateOptions, fix_weak: bool, fit_distortion: bool) -> _Fit:
    """RANSAC on the rotation alone, then LM on rotation (+ radial distortion) with inliers re-selected.

    An unknown distortion moves points by several px near the corners, so the first inlier sets are taken
    with a wider threshold that narrows as the model improves.
    """
    basis = _basis(corr.b_hat, fix_weak)
    rng = np.random.default_rng(opts.seed)
    f = corr.focal_px
    schedule = [4.0, 2.0, 1.0, 1.0, 1.0] if fit_distortion else [1.0, 1.0, 1.0]
    thr0 = opts.threshold_px * schedule[0]
    rot = _ransac(corr.m, corr.v, corr.b_hat, f, thr0, opts.ransac_iters, rng, basis, disparity_range_px(corr, opts))
    kappa = np.zeros(2 if fit_distortion else 0)
    inl = epipolar_inliers(corr, rot, opts, kappa, thr0)
    n_ransac = int(inl.sum())
    res, jac = np.zeros(0), np.zeros((0, basis.shape[1] + len(kappa)))
    for k, mult in enumerate(schedule):
        if inl.sum() < basis.shape[1] + len(kappa) + 2:
            break
        def residual(r: np.ndarray, extra: np.ndarray, inl=inl) -> np.ndarray:
            return sampson_px(corr.m[inl], corr.uw_rays(extra)[inl], r, corr.b_hat, f)

        rot, kappa, res, jac = levenberg_marquardt(residual, rot, basis, kappa)
        nxt = schedule[min(k + 1, len(schedule) - 1)]
        new = epipolar_inliers(corr, rot, opts, kappa, opts.threshold_px * nxt)
        if np.array_equal(new, inl) and mult == 1.0:
            break
        inl = new
    if len(res) != inl.sum() and inl.sum() >= basis.shape[1] + len(kappa) + 2:
        # The schedule ran out while the inliers still changed: a last fit on the last set.
        def residual_last(r: np.ndarray, extra: np.ndarray) -> np.ndarray:
            return sampson_px(corr.m[inl], corr.uw_rays(extra)[inl], r, corr.b_hat, f)

        rot, kappa, res, jac = levenberg_marquardt(residual_last, rot, basis, kappa)
    return _Fit(rot, kappa, inl, res, jac, basis, n_ransac)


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
                                  fit_distortion: bool = False) -> RotationEstimate:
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
    fit = _fit_epipolar(corr, opts, fix_weak, fit_distortion)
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
    sig = sigma_deg(covariance(fit.jac, fit.res), fit.basis)
    if fix_weak:
        sig[AXES.index(weak)] = weak_sigma_deg
    v = corr.uw_rays(fit.kappa)
    disp = signed_disparity_px(corr.m[fit.inliers], v[fit.inliers], fit.rot, corr.b_hat, f)
    est = RotationEstimate(
        rot, euler_deg_from_rotation(rot), tuple(float(s) for s in sig), n_in,
        float(np.sqrt(np.mean(fit.res ** 2))), True, None, weak, fix_weak, len(corr), corr.n_keypoints, f,
        tuple(float(d) for d in np.percentile(disp, [10, 50, 90])), corr.detector,
        **distortion_fields(corr, fit.kappa))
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
    return est


def estimate_rotation(main_img: np.ndarray, main_intr: Intrinsics, uw_img: np.ndarray, uw_intr: Intrinsics,
                      baseline_mm: Sequence[float], prior_R: np.ndarray | None = None, *,
                      main_distortion: Sequence[float] | None = None, uw_distortion: Sequence[float] | None = None,
                      fix_weak: bool = False, weak_sigma_deg: float = math.nan, fit_distortion: bool = False,
                      opts: EstimateOptions | None = None) -> RotationEstimate:
    """Relative rotation R_main_from_uw of a pair from feature matches, the baseline and intrinsics known.

    Images are BGR or grey at any resolution, with the intrinsics of exactly those images; distortion in
    OpenCV's order (k1 k2 p1 p2 k3). With fix_weak the weak angle stays at the prior's value. With
    fit_distortion (and no uw_distortion given) the ultra-wide's radial distortion k1, k2 is estimated too:
    it moves points across the epipolar lines in a pattern (odd in the across coordinate) no rotation makes.
    A pair that cannot give an estimate comes back with ok=False and a reason (never an exception).
    """
    opts = opts or EstimateOptions()
    corr = correspondences(main_img, main_intr, uw_img, uw_intr, baseline_mm, prior_R, main_distortion,
                           uw_distortion, opts)
    return estimate_from_correspondences(corr, opts, fix_weak, weak_sigma_deg, fit_distortion)

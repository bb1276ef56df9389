"""A phone unit's camera-pair calibration: the far-scene capture, per-pair refinement, calib.yaml.

Per pair, the rotation about the axis perpendicular to the baseline is poorly observed (stereo/rotation.py).
Per unit (`calibrate`), a capture of a far scene (a few hundred metres: no disparity) turns the epipolar
constraint into a full 2D one, since then the ultra-wide point must land on the main point, which pins
the weak angle and a constant disparity offset; `refine_per_pair` keeps that angle and refines the two
well-observed ones for each orchard pair.

A phone without a profile (intrinsics from EXIF's 35 mm equivalents, whole millimetres) has its focal ratio
a few per cent off; the far scene sees a focal scale in both image directions, so `calibrate` then fits the
ultra-wide's focal scale too and calib.yaml carries it (`ultrawide_focal_scale`).
"""

from __future__ import annotations

import datetime as _dt
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from applepheno.device.capture.camera2 import (
    euler_deg_from_rotation,
    rotation_from_euler_deg,
)
from applepheno.device.geometry import Intrinsics
from applepheno.device.stereo.rotation import (
    AXES,
    Correspondences,
    EstimateOptions,
    RotationEstimate,
    correspondences,
    covariance,
    distortion_fields,
    epipolar_inliers,
    estimate_from_correspondences,
    estimate_rotation,
    feature_camera,
    levenberg_marquardt,
    rotation_angle_deg,
    sampson_px,
    sigma_deg,
    so3_exp,
    transfer_residual_px,
    weak_axis_name,
    weak_axis_vector,
)
from applepheno.errors import UserError

# --- per-unit calibration ------------------------------------------------------------------------------

CALIB_FORMAT = "applepheno-calibration/1"


@dataclass(frozen=True)
class CalibrationCapture:
    """One capture given to `calibrate`: photos, the intrinsics of exactly those images, and what is known."""

    main_img: np.ndarray
    main_intr: Intrinsics
    uw_img: np.ndarray
    uw_intr: Intrinsics
    baseline_mm: tuple[float, float, float]
    name: str = ""
    main_distortion: tuple[float, ...] | None = None
    uw_distortion: tuple[float, ...] | None = None
    far: bool | None = None  # None: decide from the matches' parallax
    focal_from_exif: bool = False  # intrinsics from EXIF's 35 mm equivalents (no profile, no capture.json)


@dataclass(frozen=True)
class Calibration:
    """A phone unit's camera-pair calibration (calib.yaml)."""

    phone: str
    rotation_main_from_uw: np.ndarray
    angles_deg: tuple[float, float, float]
    sigma_deg: tuple[float, float, float]
    weak_axis: str
    disparity_offset_px: float  # measured disparity of a point at infinity, px at focal_px; subtract it
    disparity_offset_sigma_px: float
    offset_estimated: bool  # False: no far-scene capture, the offset was not observable and is 0
    focal_px: float  # the pixel focal disparity_offset_px is expressed at (ultra-wide native)
    baseline_mm: tuple[float, float, float]
    n_captures: int
    rms_px: float  # inliers' residual, px at focal_px
    captures: tuple[dict, ...] = ()
    date: str = ""
    source: str = ""  # the file it was loaded from, or "calibrate" when just computed
    # The ultra-wide's radial distortion when it was estimated (no capture carried one): Android order
    # k1 k2 k3 p1 p2 (upright) and OpenCV k1 k2 p1 p2 k3 for warp_ultrawide's `distortion`.
    uw_distortion_android: tuple[float, ...] | None = None
    uw_distortion_opencv: tuple[float, ...] | None = None
    # The ultra-wide's true pixel focal over the one from EXIF's 35 mm equivalent, when it was estimated
    # (captures without a profile); sigma nan when not estimated.
    uw_focal_scale: float = 1.0
    uw_focal_scale_sigma: float = math.nan

    @property
    def focal_estimated(self) -> bool:
        return math.isfinite(self.uw_focal_scale_sigma)

    def disparity_offset_at(self, focal_px: float) -> float:
        return self.disparity_offset_px * focal_px / self.focal_px

    def as_dict(self) -> dict:
        return {
            "format": CALIB_FORMAT,
            "phone": self.phone,
            "date": self.date,
            "rotation_main_from_ultrawide": {
                "convention": "v_main = R v_ultrawide; R = Rz(z) Ry(y) Rx(x), angles about the main camera's "
                              "x (right), y (down), z (forward) axes",
                "angles_deg": {a: round(float(v), 6) for a, v in zip(AXES, self.angles_deg)},
                "sigma_deg": {a: (None if math.isnan(s) else round(float(s), 6)) for a, s in zip(AXES, self.sigma_deg)},
                "matrix": [[round(float(v), 12) for v in row] for row in self.rotation_main_from_uw],
            },
            "weak_axis": self.weak_axis,
            "disparity_offset_px": round(float(self.disparity_offset_px), 5),
            "disparity_offset_sigma_px": (None if math.isnan(self.disparity_offset_sigma_px)
                                          else round(float(self.disparity_offset_sigma_px), 5)),
            "disparity_offset_estimated": self.offset_estimated,
            "focal_px": round(float(self.focal_px), 4),
            "baseline_mm": [float(v) for v in self.baseline_mm],
            "n_captures": self.n_captures,
            "rms_px": round(float(self.rms_px), 5),
            "ultrawide_distortion": None if self.uw_distortion_android is None else {
                "android_upright": [round(float(v), 8) for v in self.uw_distortion_android],
                "opencv": [round(float(v), 8) for v in self.uw_distortion_opencv],
            },
            "ultrawide_focal_scale": None if not self.focal_estimated else {
                "value": round(float(self.uw_focal_scale), 7), "sigma": round(float(self.uw_focal_scale_sigma), 7),
                "applies_to": "the ultra-wide pixel focal from EXIF FocalLengthIn35mmFilm (no phone profile)",
            },
            "captures": list(self.captures),
        }


def capture_from_pair(path: str | Path, phone: str | None = None, baseline_mm: float | tuple | None = None,
                      far: bool | None = None, opts: EstimateOptions | None = None,
                      ) -> tuple[CalibrationCapture, str | None]:
    """A recorded pair folder as a calibration capture (decoded no larger than features need), and its phone.

    capture.json's rotation, if any, is not used: calibrating is for when there is none, or to check it.
    """
    from applepheno.device.capture.pair import load_images, read_pair  # the reader pulls in EXIF parsing
    from applepheno.device.stereo.virtual_focal import choose_jpeg_reduction

    opts = opts or EstimateOptions()
    pair = read_pair(path, phone=phone, baseline_mm=baseline_mm)
    mi, ui = pair.main.intrinsics, pair.ultrawide.intrinsics
    cam = feature_camera(mi, ui, opts.max_side_px, opts.upsample)
    reduce = choose_jpeg_reduction(mi.width_px, mi.width_px * cam.focal_px / mi.focal_px)
    main_img, uw_img, main_dec, uw_dec = load_images(pair, main_reduce=reduce, uw_reduce=1)
    cap = CalibrationCapture(main_img, main_dec, uw_img, uw_dec, tuple(pair.baseline_mm), name=str(path),
                             main_distortion=pair.main.distortion_opencv,
                             uw_distortion=pair.ultrawide.distortion_opencv, far=far,
                             focal_from_exif=pair.source == "exif-only")
    return cap, pair.phone


def _capture_fit(cap: CalibrationCapture, prior: np.ndarray, opts: EstimateOptions, far_spread_px: float,
                 fit_distortion: bool, fit_focal: bool = False) -> tuple[Correspondences, RotationEstimate, bool]:
    corr = correspondences(cap.main_img, cap.main_intr, cap.uw_img, cap.uw_intr, cap.baseline_mm, prior,
                           cap.main_distortion, cap.uw_distortion, opts)
    est = estimate_from_correspondences(corr, opts, fit_distortion=fit_distortion, fit_focal=fit_focal)
    far = cap.far
    if far is None and est.ok:
        # Far: the inliers' parallax spread (p10..p90) is below far_spread_px ultra-wide pixels.
        p10, _, p90 = est.disparity_px
        far = (p90 - p10) * cap.uw_intr.focal_px / corr.focal_px < far_spread_px
    return corr, est, bool(far)


def calibrate(captures: Sequence[CalibrationCapture], phone: str = "", prior_R: np.ndarray | None = None,
              opts: EstimateOptions | None = None, estimate_offset: bool = True, far_spread_px: float = 0.5,
              far_distance_mm: float = math.inf, fit_distortion: bool | None = None,
              fit_focal: bool | None = None) -> Calibration:
    """All three angles (and a constant disparity offset) from one or more captures of one phone.

    Near (orchard) captures constrain the two well-observed angles through the epipolar constraint. A far
    capture (every point beyond ~50 m, detected from the parallax unless `far` is set) constrains all of it:
    its ultra-wide points, rotated, must land on the main points up to one constant shift along the baseline
    (the offset; plus f*B/far_distance_mm when the scene's distance is known). All captures share one fit.
    fit_distortion (default: when no capture carries a distortion) adds the ultra-wide's radial k1, k2;
    fit_focal (default: when a capture's intrinsics come from EXIF alone) the ultra-wide's focal scale.
    Raises UserError when no capture gives an estimate.
    """
    if not captures:
        raise UserError("calibrate: no captures given")
    opts = opts or EstimateOptions()
    prior = np.eye(3) if prior_R is None else np.asarray(prior_R, float)
    baseline = tuple(float(v) for v in captures[0].baseline_mm)
    weak = weak_axis_name(baseline)
    if fit_distortion is None:
        fit_distortion = all(c.uw_distortion is None or not any(c.uw_distortion) for c in captures)
    if fit_focal is None:
        fit_focal = any(c.focal_from_exif for c in captures)
    fits, notes = [], []
    for cap in captures:
        corr, est, far = _capture_fit(cap, prior, opts, far_spread_px, fit_distortion, fit_focal)
        if not est.ok:
            notes.append({"name": cap.name, "used": False, "reason": est.reason})
            continue
        fits.append((cap, corr, est, far))
    if not fits:
        raise UserError("calibrate: no capture gave a rotation estimate (" +
                        "; ".join(f"{n['name']}: {n['reason']}" for n in notes) + ")")
    fit_distortion = fit_distortion and all(f[1].q_distorted is not None for f in fits)
    any_far = any(f[3] for f in fits)
    fit_offset = estimate_offset and any_far
    n_off = int(fit_offset)
    # A far scene sees distortion in 2D, so the tangential pair is fitted too; near scenes alone cannot tell
    # p1 (its across-epipolar term 2 p1 x y) from the weak angle, so they fit the radial terms only.
    n_dist = 4 if any_far else 2
    ref_focal = float(fits[0][0].uw_intr.focal_px)

    def split(extra: np.ndarray) -> tuple[float, np.ndarray | None]:
        return (float(extra[0]) if fit_offset else 0.0), (extra[n_off:n_off + n_dist] if fit_distortion else None)

    def log_scale(extra: np.ndarray) -> float:  # the last extra parameter when fitted
        return float(extra[-1]) if fit_focal else 0.0

    def per_capture(rot: np.ndarray, extra: np.ndarray, masks: list[np.ndarray] | None):
        """Residuals (px at the reference focal, so captures at different focals weigh alike) per capture."""
        offset_rad, kappa = split(extra)
        for k, (cap, corr, _, far) in enumerate(fits):
            sel = slice(None) if masks is None else masks[k]
            v = corr.uw_rays(kappa, log_scale(extra))[sel]
            m = corr.m[sel]
            scale = ref_focal / corr.focal_px
            if far:
                known = corr.focal_px * np.linalg.norm(cap.baseline_mm) / far_distance_mm
                t = transfer_residual_px(m, v, rot, corr.b_hat, corr.focal_px, offset_rad * corr.focal_px + known)
                yield far, t * scale
            else:
                yield far, sampson_px(m, v, rot, corr.b_hat, corr.focal_px) * scale

    def inlier_masks(rot: np.ndarray, extra: np.ndarray, mult: float) -> list[np.ndarray]:
        out = []
        _, kappa = split(extra)
        for (_, corr, _, far), (_, r) in zip(fits, per_capture(rot, extra, None)):
            if far:
                out.append(np.hypot(r[:, 0], r[:, 1]) < opts.threshold_px * mult)
            else:
                out.append(epipolar_inliers(corr, rot, opts, kappa, opts.threshold_px * mult, log_scale(extra)))
        return out

    # Start from the best-constrained single capture (a far one when there is one).
    start = min(fits, key=lambda f: (not f[3], f[2].sigma_deg[AXES.index(weak)]))
    rot = start[2].R_main_from_uw @ prior.T
    kappa0 = list(start[2].uw_distortion_android[:2]) if fit_distortion and start[2].uw_distortion_android \
        else [0.0, 0.0]
    kappa0 += [0.0, 0.0] if n_dist == 4 else []
    ls0 = [math.log(start[2].uw_focal_scale)] if fit_focal else []
    extra = np.array(([0.0] if fit_offset else []) + (kappa0 if fit_distortion else []) + ls0, float)
    if any_far:
        # The epipolar fit of a far capture cannot see the weak angle; start it from the far points' median
        # shift along the baseline (the offset starts at zero).
        rot = _align_far_shift(fits, rot, split(extra)[1], log_scale(extra))
    schedule = [3.0, 1.5, 1.0, 1.0, 1.0]
    masks = inlier_masks(rot, extra, schedule[0])
    res, jac = np.zeros(0), np.zeros((0, 3 + len(extra)))
    basis = np.eye(3)
    for k, _mult in enumerate(schedule):
        def residual(r: np.ndarray, e: np.ndarray, masks=masks) -> np.ndarray:
            return np.concatenate([x.ravel() for _, x in per_capture(r, e, masks)])

        rot, extra, res, jac = levenberg_marquardt(residual, rot, basis, extra)
        new = inlier_masks(rot, extra, schedule[min(k + 1, len(schedule) - 1)])
        if k >= 2 and all(np.array_equal(a, b) for a, b in zip(new, masks)):
            break
        masks = new
    cov = covariance(jac, res)
    sig = sigma_deg(cov, basis)
    total = rot @ prior
    offset_rad, kappa = split(extra)
    cap_notes = []
    for (cap, corr, est, far), inl in zip(fits, masks):
        cap_notes.append({"name": cap.name, "used": True, "far": far, "n_inliers": int(inl.sum()),
                          "n_matches": len(corr), "single_capture_angles_deg": [round(a, 5) for a in est.angles_deg]})
    dist = distortion_fields(fits[0][1], kappa) if kappa is not None else {}
    if fit_focal:  # d(scale) = scale * d(log scale)
        scale = math.exp(log_scale(extra))
        dist |= {"uw_focal_scale": scale, "uw_focal_scale_sigma": scale * math.sqrt(max(cov[-1, -1], 0.0))}
    return Calibration(
        phone=phone, rotation_main_from_uw=total, angles_deg=euler_deg_from_rotation(total),
        sigma_deg=tuple(float(s) for s in sig), weak_axis=weak, disparity_offset_px=float(offset_rad * ref_focal),
        disparity_offset_sigma_px=float(math.sqrt(max(cov[3, 3], 0.0)) * ref_focal) if fit_offset else math.nan,
        offset_estimated=fit_offset, focal_px=ref_focal, baseline_mm=baseline, n_captures=len(fits),
        rms_px=float(np.sqrt(np.mean(res ** 2))) if len(res) else math.nan, captures=tuple(cap_notes + notes),
        date=_dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"), source="calibrate",
        **dist)


def _align_far_shift(fits: list, rot: np.ndarray, kappa: np.ndarray | None, log_scale: float = 0.0) -> np.ndarray:
    """Turn about the weak axis so the far captures' median along-baseline shift vanishes."""
    shifts, weights = [], []
    for _cap, corr, _est, far in fits:
        if not far:
            continue
        v = corr.uw_rays(kappa, log_scale)
        t = transfer_residual_px(corr.m, v, rot, corr.b_hat, corr.focal_px, 0.0)
        bi = corr.b_hat[:2] / np.linalg.norm(corr.b_hat[:2])
        across = np.abs(sampson_px(corr.m, v, rot, corr.b_hat, corr.focal_px)) < 2 * EstimateOptions.threshold_px
        if across.sum() < 10:
            continue
        shifts.append(float(np.median((t @ bi)[across])) / corr.focal_px)
        weights.append(across.sum())
    if not shifts:
        return rot
    shift = float(np.average(shifts, weights=weights))
    b_hat = fits[0][1].b_hat
    w = weak_axis_vector(b_hat)
    # Turning the ultra-wide ray by a about w moves its image by about a * (w x z) (normalised units), and the
    # main point is the ultra-wide point + shift along the baseline: a = shift / gain.
    gain = float(np.dot(np.cross(w, [0.0, 0.0, 1.0])[:2], b_hat[:2] / np.linalg.norm(b_hat[:2])))
    if abs(gain) < 1e-6:
        return rot
    return so3_exp(w * shift / gain) @ rot


def refine_per_pair(main_img: np.ndarray, main_intr: Intrinsics, uw_img: np.ndarray, uw_intr: Intrinsics,
                    baseline_mm: Sequence[float], calib: Calibration | None, prior_R: np.ndarray | None = None, *,
                    uw_distortion: Sequence[float] | None = None, main_distortion: Sequence[float] | None = None,
                    fit_distortion: bool | None = None, fit_focal: bool = False,
                    opts: EstimateOptions | None = None) -> RotationEstimate:
    """Per-pair self-calibration on top of what is known.

    With a calibration (or, without one, a prior such as capture.json's rotation) the weak angle is kept
    from it and only the two well-observed angles are refined; with neither, all three are estimated from
    this pair alone (the weak one poorly, see the module docstring). `uw_distortion` (OpenCV order) is the
    ultra-wide's known distortion; without it the calibration's is used, and without that it is estimated
    (fit_distortion default) and returned in the estimate: warp with est.uw_distortion_opencv then.
    fit_focal (for intrinsics from EXIF's 35 mm equivalents) also scales the ultra-wide's pixel focal:
    multiply uw_intr's focal_px by est.uw_focal_scale before warping.
    """
    if calib is not None:
        prior, weak_sig = calib.rotation_main_from_uw, calib.sigma_deg[AXES.index(calib.weak_axis)]
        if uw_distortion is None:
            uw_distortion = calib.uw_distortion_opencv
    else:
        prior, weak_sig = prior_R, math.nan
    if fit_distortion is None:
        fit_distortion = uw_distortion is None or not any(uw_distortion)
    return estimate_rotation(main_img, main_intr, uw_img, uw_intr, baseline_mm, prior,
                             main_distortion=main_distortion, uw_distortion=uw_distortion,
                             fix_weak=prior is not None, weak_sigma_deg=weak_sig, fit_distortion=fit_distortion,
                             fit_focal=fit_focal, opts=opts)


# --- calib.yaml ----------------------------------------------------------------------------------------

def save_calibration(calib: Calibration, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("# applepheno camera-pair calibration (applepheno calibrate)\n"
                    + yaml.safe_dump(calib.as_dict(), sort_keys=False, default_flow_style=None, width=110))
    return path


def load_calibration(path: str | Path) -> Calibration:
    """Read calib.yaml; every problem names the file and the field."""
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise UserError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except yaml.YAMLError as exc:
        raise UserError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(raw, dict) or raw.get("format") != CALIB_FORMAT:
        raise UserError(f"{path}: not a calibration file (expected 'format: {CALIB_FORMAT}')")

    def need(node: object, key: str, where: str = "") -> object:
        if not isinstance(node, dict) or node.get(key) is None:
            raise UserError(f"{path}: missing field '{where}{key}'")
        return node[key]

    def num(node: object, key: str, where: str = "", optional: bool = False) -> float:
        if optional and (not isinstance(node, dict) or node.get(key) is None):
            return math.nan
        v = need(node, key, where)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise UserError(f"{path}: field '{where}{key}' must be a number, got {v!r}")
        return float(v)

    rot_node = need(raw, "rotation_main_from_ultrawide")
    where = "rotation_main_from_ultrawide."
    mat = rot_node.get("matrix") if isinstance(rot_node, dict) else None
    angles = need(rot_node, "angles_deg", where)
    ang = tuple(num(angles, a, where + "angles_deg.") for a in AXES)
    if mat is not None:
        r = np.array(mat, dtype=float) if isinstance(mat, list) else None
        if r is None or r.shape != (3, 3) or not np.allclose(r @ r.T, np.eye(3), atol=1e-6):
            raise UserError(f"{path}: field '{where}matrix' must be a 3x3 rotation matrix")
        if rotation_angle_deg(r.T @ rotation_from_euler_deg(*ang)) > 1e-3:
            raise UserError(f"{path}: '{where}matrix' and '{where}angles_deg' disagree")
    else:
        r = rotation_from_euler_deg(*ang)
    sig_node = rot_node.get("sigma_deg") or {}
    sig = tuple(num(sig_node, a, where + "sigma_deg.", optional=True) for a in AXES)
    base = need(raw, "baseline_mm")
    if not (isinstance(base, list) and len(base) == 3 and all(isinstance(v, (int, float)) for v in base)):
        raise UserError(f"{path}: field 'baseline_mm' must be [x, y, z] in mm")
    weak = str(raw.get("weak_axis") or weak_axis_name(base))
    if weak not in AXES:
        raise UserError(f"{path}: field 'weak_axis' must be one of x, y, z")
    return Calibration(
        phone=str(need(raw, "phone")), rotation_main_from_uw=r, angles_deg=ang, sigma_deg=sig, weak_axis=weak,
        disparity_offset_px=num(raw, "disparity_offset_px"),
        disparity_offset_sigma_px=num(raw, "disparity_offset_sigma_px", optional=True),
        offset_estimated=bool(raw.get("disparity_offset_estimated", False)), focal_px=num(raw, "focal_px"),
        baseline_mm=tuple(float(v) for v in base), n_captures=int(raw.get("n_captures", 0) or 0),
        rms_px=num(raw, "rms_px", optional=True), captures=tuple(raw.get("captures") or ()),
        date=str(raw.get("date", "")), source=str(path), **_distortion_from_yaml(raw, path),
        **_focal_from_yaml(raw, path))


def _focal_from_yaml(raw: dict, path: Path) -> dict:
    node = raw.get("ultrawide_focal_scale")
    if node is None:
        return {}
    vals = [node.get(k) if isinstance(node, dict) else None for k in ("value", "sigma")]
    if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals) or not 0.5 < vals[0] < 2:
        raise UserError(f"{path}: field 'ultrawide_focal_scale' must have a 'value' near 1 and a 'sigma'")
    return {"uw_focal_scale": float(vals[0]), "uw_focal_scale_sigma": float(vals[1])}


def _distortion_from_yaml(raw: dict, path: Path) -> dict:
    node = raw.get("ultrawide_distortion")
    if node is None:
        return {}
    out = {}
    for key, field_name in (("android_upright", "uw_distortion_android"), ("opencv", "uw_distortion_opencv")):
        vals = node.get(key) if isinstance(node, dict) else None
        if not (isinstance(vals, list) and len(vals) == 5 and all(isinstance(v, (int, float)) for v in vals)):
            raise UserError(f"{path}: field 'ultrawide_distortion.{key}' must be a list of 5 numbers")
        out[field_name] = tuple(float(v) for v in vals)
    return out

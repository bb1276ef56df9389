"""Per-pair self-calibration accuracy on simulator pairs (issue 7, must-show (c)).

No metadata and no calibration: every pair's rotation (all three angles) and the ultra-wide's radial
distortion come from its own feature matches. The simulator's truth.json records the misalignment it
rendered (camera.rotation_main_from_uw), so each angle's error is known. The weak angle's error is also
turned into the depth error it causes: a turn a about the weak axis shifts points along the baseline by
about f*a, against a tree's disparity f*B/Z, so depth is off by a*Z/B (first order).

    .venv/bin/python -m applepheno.bench.calibration_accuracy --pairs DIR          # existing sim pairs
    .venv/bin/python -m applepheno.bench.calibration_accuracy --trees 24 --scale 0.25 --misalign-deg 0.5
    .venv/bin/python -m applepheno.bench.calibration_accuracy --pairs DIR --mode truth-weak

--mode truth-weak stands in for must-show (b) until the simulator renders a far-scene calibration capture of
one unit: the calibration is the rendered weak angle and distortion, with the two other angles 0.2 degree
off, and the per-pair refinement must recover them.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from applepheno.device.capture.camera2 import (
    android_undistort_points,
    euler_deg_from_rotation,
    opencv_from_android_distortion,
)
from applepheno.device.capture.pair import find_pairs, load_images, read_pair
from applepheno.device.geometry import Intrinsics
from applepheno.device.stereo import calibration as cal
from applepheno.device.stereo import rotation as relrot
from applepheno.device.stereo.virtual_focal import choose_jpeg_reduction


def per_axis_error_deg(r_est: np.ndarray, r_true: np.ndarray) -> np.ndarray:
    w, _ = cv2.Rodrigues(np.asarray(r_est) @ np.asarray(r_true).T)
    return np.degrees(w.ravel())


def truth_weak_calibration(truth: dict, baseline_mm: tuple, off_deg: float = 0.2) -> cal.Calibration:
    """Stand-in for a per-unit far-scene calibration: the rendered weak angle and distortion exactly, the
    two well-observed angles off by `off_deg` each, so the per-pair refinement has to find them."""
    r_true = np.array(truth["camera"]["rotation_main_from_uw"])
    w = relrot.weak_axis_vector(baseline_mm)
    u, _, _ = np.linalg.svd(np.eye(3) - np.outer(w, w))
    turn, _ = cv2.Rodrigues(np.radians(off_deg) * (u[:, 0] + u[:, 1]))
    r = turn @ r_true
    kappa = tuple(truth["knobs"]["drawn"]["uw_distortion_android_upright"])
    dist_cv = opencv_from_android_distortion(kappa)[0] if any(kappa) else None
    return cal.Calibration("truth-weak", r, euler_deg_from_rotation(r), (0.0, 0.0, 0.0),
                           relrot.weak_axis_name(baseline_mm), 0.0, math.nan, False, 1.0, tuple(baseline_mm), 1,
                           math.nan, source="truth (weak angle and distortion)", uw_distortion_android=kappa,
                           uw_distortion_opencv=dist_cv)


APPLES = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "apples" / "images"


def far_scene_capture(truth: dict, main: Intrinsics, uw: Intrinsics, baseline_mm: tuple, seed: int,
                      ) -> cal.CalibrationCapture:
    """A far-scene capture of the same unit (the pair's rendered misalignment and distortion): real orchard
    photos on a sphere at infinity, seen by both cameras, with sensor noise and JPEG. A stand-in for the
    simulator's calibration scene."""
    tiles = [cv2.imread(str(p)) for p in sorted(APPLES.glob("*.jpg"))[20:24]]
    texture = np.vstack([np.hstack(tiles[:2]), np.hstack(tiles[2:])])
    r_main_from_uw = np.array(truth["camera"]["rotation_main_from_uw"])
    kappa = tuple(truth["knobs"]["drawn"]["uw_distortion_android_upright"])
    tex_f = 0.5 * texture.shape[1] / 0.75  # the texture spans +-0.75 (normalised) before it repeats mirrored
    rng = np.random.default_rng(seed)

    def view(cam: Intrinsics, rot: np.ndarray, kap: tuple | None) -> np.ndarray:
        xs, ys = np.meshgrid(np.arange(cam.width_px, dtype=np.float64), np.arange(cam.height_px, dtype=np.float64))
        xy = np.stack([(xs - cam.cx_px) / cam.focal_px, (ys - cam.cy_px) / cam.focal_px], -1)
        if kap is not None:
            xy = android_undistort_points(xy, kap)
        world = np.concatenate([xy, np.ones_like(xs)[..., None]], -1) @ rot.T
        th, tw = texture.shape[:2]
        mx = (tex_f * world[..., 0] / world[..., 2] + (tw - 1) / 2).astype(np.float32)
        my = (tex_f * world[..., 1] / world[..., 2] + (th - 1) / 2).astype(np.float32)
        img = cv2.remap(texture, mx, my, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT101).astype(np.float32)
        img = np.clip(img + rng.normal(0, 2.0, img.shape), 0, 255).astype(np.uint8)
        return cv2.imdecode(cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 92])[1], cv2.IMREAD_COLOR)

    return cal.CalibrationCapture(view(main, np.eye(3), None), main, view(uw, r_main_from_uw, kappa), uw,
                                  tuple(baseline_mm), name="far scene (bench)")


def graft_depth_error_pct(truth: dict, r_est: np.ndarray, kappa_est: tuple | None, offset_norm: float,
                          baseline_mm: tuple) -> float:
    """Depth error at the graft that the calibration alone causes (no matching noise), percent.

    The graft's true 3D point is imaged by the rendered ultra-wide (true rotation and distortion), corrected
    with the estimate (its distortion and rotation), and its disparity along the baseline against the main
    image gives depth by Eq. 1, less the calibration's offset.
    """
    x = np.array(truth["tree"]["graft_center_mm"], float)
    b = np.asarray(baseline_mm, float)
    r_true = np.array(truth["camera"]["rotation_main_from_uw"])
    kappa_true = tuple(truth["knobs"]["drawn"]["uw_distortion_android_upright"])
    q = r_true.T @ (x - b)
    q = q[:2] / q[2]
    xd = q.copy()
    for _ in range(50):  # the photo's distorted coordinates: invert undistort(xd) = q by fixed point
        xd = xd - (android_undistort_points(xd[None], kappa_true)[0] - q)
    q_est = android_undistort_points(xd[None], kappa_est)[0] if kappa_est is not None else xd
    v = r_est @ np.array([q_est[0], q_est[1], 1.0])
    m = x / x[2]
    b_dir = b[:2] / np.linalg.norm(b[:2])
    d_norm = float(np.dot(m[:2] - v[:2] / v[2], b_dir)) - offset_norm
    z_est = np.linalg.norm(b) / d_norm if d_norm > 0 else math.inf
    return float(100 * (z_est - x[2]) / x[2])


def evaluate_pair(folder: Path, opts: relrot.EstimateOptions, mode: str = "self") -> dict:
    truth = json.loads((folder / "truth.json").read_text())
    r_true = np.array(truth["camera"]["rotation_main_from_uw"])
    pair = read_pair(folder)
    mi, ui = pair.main.intrinsics, pair.ultrawide.intrinsics
    cam = relrot.feature_camera(mi, ui, opts.max_side_px, opts.upsample)
    reduce = choose_jpeg_reduction(mi.width_px, mi.width_px * cam.focal_px / mi.focal_px)
    main_img, uw_img, main_dec, uw_dec = load_images(pair, main_reduce=reduce)
    t0 = time.perf_counter()
    calib = None
    if mode == "truth-weak":
        calib = truth_weak_calibration(truth, pair.baseline_mm)
    elif mode == "far-scene":
        far = far_scene_capture(truth, relrot.feature_camera(mi, ui, opts.max_side_px, 1.0), ui, pair.baseline_mm,
                                seed=len(str(folder)))
        calib = cal.calibrate([far], phone=pair.phone or "", opts=opts)
    est = cal.refine_per_pair(main_img, main_dec, uw_img, uw_dec, pair.baseline_mm, calib, opts=opts)
    seconds = time.perf_counter() - t0
    out = {"pair": str(folder), "ok": est.ok, "reason": est.reason, "seconds": round(seconds, 2),
           "n_inliers": est.n_inliers, "rms_px": est.rms_px, "focal_px": est.focal_px,
           "misalign_deg": truth["camera"]["misalign_deg"], "distance_mm": truth["tree"]["distance_mm"]}
    if est.ok:
        err = per_axis_error_deg(est.R_main_from_uw, r_true)
        weak = relrot.AXES.index(est.weak_axis)
        out["error_deg"] = [float(e) for e in err]
        out["sigma_deg"] = list(est.sigma_deg)
        out["weak_axis"] = est.weak_axis
        out["weak_fixed"] = est.weak_fixed
        # Depth error from the weak angle (and the calibration's disparity offset) alone, first order: a turn
        # a about the weak axis shifts points along the baseline by ~f*a against a disparity f*B/Z.
        shift_rad = math.radians(err[weak])
        if calib is not None and calib.offset_estimated:
            shift_rad -= calib.disparity_offset_px / calib.focal_px
            out["disparity_offset_px"] = calib.disparity_offset_px
        out["depth_error_pct_from_weak"] = float(100 * shift_rad * out["distance_mm"] / pair.baseline_length_mm)
        kappa_est = est.uw_distortion_android or (calib.uw_distortion_android if calib is not None else None)
        offset_norm = calib.disparity_offset_px / calib.focal_px if calib is not None and calib.offset_estimated \
            else 0.0
        out["graft_depth_error_pct"] = graft_depth_error_pct(truth, est.R_main_from_uw, kappa_est, offset_norm,
                                                             pair.baseline_mm)
        out["graft_depth_error_pct_uncorrected"] = graft_depth_error_pct(truth, np.eye(3), None, 0.0,
                                                                         pair.baseline_mm)
        k_true = truth.get("knobs", {}).get("drawn", {}).get("uw_distortion_android_upright")
        if est.uw_distortion_android and k_true:
            out["k1_estimated"], out["k1_true"] = est.uw_distortion_android[0], k_true[0]
    return out


def summarise(rows: list[dict]) -> str:
    ok = [r for r in rows if r["ok"]]
    lines = [f"pairs: {len(rows)}, estimated: {len(ok)}, refused: {len(rows) - len(ok)}"]
    for r in rows:
        if not r["ok"]:
            lines.append(f"  refused {r['pair']}: {r['reason']}")
    if not ok:
        return "\n".join(lines)
    err = np.abs(np.array([r["error_deg"] for r in ok]))
    sig = np.array([r["sigma_deg"] for r in ok])
    weak = ok[0]["weak_axis"]
    lines.append("| angle | median abs error (deg) | p90 abs error (deg) | max (deg) | median reported sigma (deg) |")
    lines.append("|---|---|---|---|---|")
    for i, a in enumerate(relrot.AXES):
        tag = f"{a} ({relrot.AXIS_NAMES[a]}{', weak' if a == weak else ''})"
        lines.append(f"| {tag} | {np.median(err[:, i]):.4f} | {np.percentile(err[:, i], 90):.4f} | "
                     f"{err[:, i].max():.4f} | {np.median(sig[:, i]):.4f} |")
    strong = [i for i, a in enumerate(relrot.AXES) if a != weak]
    within = all(np.median(err[:, i]) < 0.02 for i in strong)
    if ok[0].get("weak_fixed"):
        lines.append("(the weak angle was kept from the calibration, not estimated)")
    dep = np.abs([r["depth_error_pct_from_weak"] for r in ok])
    lines.append(f"well-observed angles within 0.02 degree (median): {'yes' if within else 'NO'}")
    lines.append(f"depth error implied by the weak-angle error alone: median {np.median(dep):.1f} %, "
                 f"p90 {np.percentile(dep, 90):.1f} %")
    # A disparity pushed to <= 0 has no finite depth: counted, and clipped to 1000 % for the percentiles.
    g = np.minimum(np.abs([r["graft_depth_error_pct"] for r in ok]), 1000.0)
    g0 = np.minimum(np.abs([r["graft_depth_error_pct_uncorrected"] for r in ok]), 1000.0)
    lines.append(f"graft depth error from the calibration alone (no matching noise): median {np.median(g):.2f} %, "
                 f"p90 {np.percentile(g, 90):.2f} % ({int(np.sum(g >= 1000))} without finite depth); uncorrected "
                 f"(nominal geometry): median {np.median(g0):.1f} %, p90 {np.percentile(g0, 90):.1f} % "
                 f"({int(np.sum(g0 >= 1000))} without finite depth)")
    k = [(r["k1_estimated"], r["k1_true"]) for r in ok if "k1_estimated" in r]
    if k:
        dk = np.abs([a - b for a, b in k])
        lines.append(f"ultra-wide k1: median abs error {np.median(dk):.4f} (true k1 median "
                     f"{np.median([b for _, b in k]):.4f})")
    lines.append(f"time per pair: median {np.median([r['seconds'] for r in ok]):.2f} s "
                 f"(feature focal {np.median([r['focal_px'] for r in ok]):.0f} px)")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=Path, help="folder of simulator pairs (tree_*/ with truth.json)")
    ap.add_argument("--trees", type=int, default=24)
    ap.add_argument("--scale", type=float, default=0.25)
    ap.add_argument("--misalign-deg", type=float, default=0.5)
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--phone", default="xiaomi-10")
    ap.add_argument("--upsample", type=float, default=relrot.EstimateOptions.upsample,
                    help="feature camera focal <= ultra-wide focal * this (default %(default)s)")
    ap.add_argument("--mode", choices=("self", "truth-weak", "far-scene"), default="self",
                    help="self: per-pair self-calibration alone (must-show (c)); far-scene: calibrate from a far "
                         "capture of the same unit (rendered here), then refine per pair (stand-in for (b)); "
                         "truth-weak: refinement on top of the rendered weak angle and distortion")
    ap.add_argument("--threshold-px", type=float, default=relrot.EstimateOptions.threshold_px,
                    help="inlier Sampson distance, px at the feature focal (default %(default)s)")
    ap.add_argument("--json", type=Path, help="write the per-pair rows here")
    args = ap.parse_args(argv)
    folder = args.pairs
    if folder is None:
        folder = Path(tempfile.mkdtemp(prefix="calib-bench-"))
        subprocess.run([sys.executable, "-m", "applepheno", "sim", "pairs", "--phone", args.phone, "--trees",
                        str(args.trees), "--seed", str(args.seed), "--out", str(folder), "--scale", str(args.scale),
                        "--misalign-deg", str(args.misalign_deg), "--no-capture-json"], check=True)
    pairs = find_pairs(folder)
    if not pairs:
        print(f"{folder}: no pairs", file=sys.stderr)
        return 2
    opts = relrot.EstimateOptions(upsample=args.upsample, threshold_px=args.threshold_px)
    rows = [evaluate_pair(p, opts, args.mode) for p in pairs]
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    print(summarise(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())

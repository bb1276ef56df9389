"""Ground-plane fits against the truth's plane, offline on captured maps (capture.py).

    python docs/experiments/ground_plane/study.py CAPTURE.pkl PAIRS [--variant NAME]...

For each pair: the true plane d = (B / h) down . (x - cx, y - cy, f) in virtual px, the fitted one, and the
base row each gives at the stem's true disparity against the true base row.
"""

import argparse
import json
import math
import pickle
from pathlib import Path

import numpy as np

from applepheno.device.measure import ground_contact as gc

B_MM = 12.0


def true_plane(row, truth):
    s = row["main_scale"]
    cam = truth["camera"]["main"]
    cx, cy = (cam["cx_px"] + 0.5) * s - 0.5, (cam["cy_px"] + 0.5) * s - 0.5
    f = row["focal_px"]
    n = row["down"] / np.linalg.norm(row["down"])
    k = B_MM / row["height_mm"]
    return (k * n[0], k * n[1], k * (n[2] * f - n[0] * cx - n[1] * cy)), (cx, cy, f)


def fit_current(row):
    plane, rms, n = gc.fit_ground_plane(row["dense"], row["box_v"], row["stem_x_v"])
    return plane


def _cells(dense, region_px, leave_out_x):
    x, y, v = gc.ground_cells(dense, region_px, leave_out_x)
    return x.astype(float), y.astype(float), v.astype(float)


def ransac_plane(x, y, v, b_range, tol_px=0.5, n_hyp=300, seed=0, max_roll_deg=35.0):
    if v.size < gc.MIN_CELLS:
        return None
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, v.size, (n_hyp, 3))
    A = np.stack([x[idx], y[idx], np.ones((n_hyp, 3))], axis=-1)
    with np.errstate(all="ignore"):
        coef = np.linalg.solve(A + np.eye(3) * 1e-9, v[idx][..., None])[..., 0]
    ok = np.isfinite(coef).all(1) & (coef[:, 1] >= b_range[0]) & (coef[:, 1] <= b_range[1]) \
        & (np.abs(coef[:, 0]) <= coef[:, 1] * math.tan(math.radians(max_roll_deg)))
    if not ok.any():
        return None
    coef = coef[ok]
    sub = rng.choice(v.size, min(v.size, 4000), replace=False)
    res = np.abs(v[sub][None, :] - (coef[:, :1] * x[sub][None, :] + coef[:, 1:2] * y[sub][None, :] + coef[:, 2:3]))
    best = coef[int(np.argmax((res < tol_px).sum(1)))]
    inl = np.abs(v - (best[0] * x + best[1] * y + best[2])) < tol_px
    for _ in range(2):
        c, *_ = np.linalg.lstsq(np.column_stack([x[inl], y[inl], np.ones(inl.sum())]), v[inl], rcond=None)
        inl = np.abs(v - (c[0] * x + c[1] * y + c[2])) < tol_px
    return tuple(float(t) for t in c)


def fit_ransac(row, tol=0.5, from_=gc.LOWER_FROM):
    x1, y1, x2, y2 = row["box_v"]
    band = gc.STEM_BAND * (x2 - x1)
    dense = row["dense"]
    x, y, v = _cells(dense, (dense.origin_px[0], y1 + from_ * (y2 - y1), 1e9, 1e9),
                     (row["stem_x_v"] - band, row["stem_x_v"] + band))
    b_range = (B_MM / 2500 * math.cos(math.radians(35)), B_MM / 300)
    return ransac_plane(x, y, v, b_range, tol)


VARIANTS = {"current": fit_current, "ransac": fit_ransac,
            "ransac.3": lambda r: fit_ransac(r, 0.3), "ransac.8": lambda r: fit_ransac(r, 0.8)}


def main():
    p = argparse.ArgumentParser()
    p.add_argument("capture", type=Path)
    p.add_argument("pairs", type=Path)
    p.add_argument("--variant", action="append")
    p.add_argument("--posture", action="append", metavar="current|TOL_PX",
                   help="also the posture below the base: the shipped fit, or RANSAC at this tolerance")
    a = p.parse_args()
    rows = pickle.loads(a.capture.read_bytes())
    for fitter in a.posture or []:
        posture_study(rows, a.pairs, fitter)
    for name in a.variant or ["current"]:
        fit = VARIANTS[name]
        b_err, base_err, refused = [], [], 0
        for row in rows:
            truth = json.loads((a.pairs / row["tree"] / "truth.json").read_text())
            (ta, tb, tc), (cx, cy, f) = true_plane(row, truth)
            base = row["base_mm"]
            y_true = f * base[1] / base[2] + cy
            x_true = f * base[0] / base[2] + cx
            d_true = f * B_MM / base[2]
            plane = fit(row)
            if plane is None:
                refused += 1
                continue
            fa, fb, fc = plane
            b_err.append(100 * (fb / tb - 1))
            if fb > 0:
                y_fit = (d_true - fa * x_true - fc) / fb
                base_err.append(100 * (y_fit - y_true) / (row["box_v"][3] - row["box_v"][1]))
        b_err, base_err = np.array(b_err), np.array(base_err)
        print(f"{name:12s} n {len(b_err)} refused {refused}  b/b_true-1: median {np.median(b_err):+6.1f} % "
              f"MAD {np.median(np.abs(b_err - np.median(b_err))):5.1f}  |  base row error, % of box height: "
              f"median {np.median(base_err):+5.1f} median|.| {np.median(np.abs(base_err)):4.1f} "
              f"90th {np.percentile(np.abs(base_err), 90):4.1f}")



def posture_study(rows, pairs: Path, fitter: str = "current") -> None:
    """The camera's 'down' from the ground below the base against the truth's, in degrees."""
    errs, refused = [], 0
    for row in rows:
        truth = json.loads((pairs / row["tree"] / "truth.json").read_text())
        _, (cx, cy, f) = true_plane(row, truth)
        dense = row["dense"]
        g = gc.find_ground_contact(dense, row["box_v"], row["stem_x_v"], row["stem_disp"])
        base_y = row["box_v"][3] if g.y_px is None else g.y_px
        band = gc.STEM_BAND * (row["box_v"][2] - row["box_v"][0])
        if fitter == "current":
            pos = gc.posture_from_ground(dense, base_y, row["stem_x_v"], band, f, cx, cy, B_MM)
            down = pos.down
        else:
            x, y, v = _cells(dense, (dense.origin_px[0], base_y, 1e9, 1e9),
                             (row["stem_x_v"] - band, row["stem_x_v"] + band))
            plane = ransac_plane(x, y, v, (B_MM / 2500 * math.cos(math.radians(35)), B_MM / 300), float(fitter))
            down = None
            if plane is not None:
                a_, b_, c_ = plane
                vec = np.array([a_, b_, (a_ * cx + b_ * cy + c_) / f])
                down = vec / np.linalg.norm(vec)
        if down is None:
            refused += 1
            continue
        t = row["down"] / np.linalg.norm(row["down"])
        errs.append(math.degrees(math.acos(min(1.0, abs(float(np.dot(down, t)))))))
    e = np.array(errs)
    print(f"posture {fitter:8s} n {len(e)} refused {refused}: angle to the truth's down median {np.median(e):.2f} deg, "
          f"90th {np.percentile(e, 90):.2f}, max {e.max():.2f}")


if __name__ == "__main__":
    main()

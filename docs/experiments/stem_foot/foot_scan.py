"""Where the stem's silhouette ends (its foot), read in the virtual-scale main photo below the stem's lowest
matched box, against the true trunk base; beside it the ground contact's base row.

    python docs/experiments/stem_foot/foot_scan.py --method edges|core|step OUT/variant PAIRS [...] [-v]

Readings (each scans down from the lowest matched part's middle, the stem's width 0.75 x its boxes'):
- edges: the last row where `refine.stem_width` finds an edge pair of 0.6-2.2 x the width near the centre,
  stopping after 3 misses;
- core: the last row whose core (the middle 0.6 of the width) is nearer in colour to the bark of the
  lowest box than to its own flanks (0.8-1.4 widths out), stopping after 0.4 widths of rows that are not;
- step: per band of 0.5 widths of rows, the share of the colour profile's variance (3.2 widths across)
  that a step of the stem's width explains; the foot is the strongest fall of that share (3 bands above
  against 3 below, the upper mean at least 0.35) within 900 mm below the box.
"""
import json
import re
import sys
from pathlib import Path

import cv2
import numpy as np

from applepheno.device.measure.refine import stem_width


def _lowest(parts: np.ndarray) -> tuple[float, float, float, np.ndarray]:
    w = float(np.median(parts[:, 2] - parts[:, 0])) * 0.75
    low = parts[np.argmax(parts[:, 3])]
    return w, (low[0] + low[2]) / 2, (low[1] + low[3]) / 2, low


def foot_edges(img, parts, px_per_mm):
    w, x, y, _ = _lowest(parts)
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    foot, miss = None, 0
    while y < img.shape[0] - 2 and miss < 3:
        r = stem_width(grey, x, y, w, max(3.0, 0.5 * w))
        if r.ok and 0.6 < r.width_px / w < 2.2 and abs(r.center_x_px - x) < 0.35 * w:
            foot, miss, x = y, 0, 0.7 * x + 0.3 * r.center_x_px
        else:
            miss += 1
        y += 0.5 * w
    return foot


def foot_core(img, parts, px_per_mm):
    w, x, y_mid, low = _lowest(parts)
    if x - 1.5 * w < 0 or x + 1.5 * w >= img.shape[1]:
        return None
    ys = np.arange(int(low[1]), min(img.shape[0] - 1, int(low[3] + 12 * w)))

    def mean(y, a, b):
        return img[y, int(round(x + a * w)):int(round(x + b * w)) + 1].reshape(-1, 3).mean(0)

    core = np.array([mean(y, -0.3, 0.3) for y in ys], np.float32)
    flank = np.array([(mean(y, -1.4, -0.8) + mean(y, 0.8, 1.4)) / 2 for y in ys], np.float32)
    k = max(1, int(0.15 * w)) * 2 + 1
    core = cv2.blur(core[:, None, :], (1, k)).reshape(-1, 3)
    flank = cv2.blur(flank[:, None, :], (1, k)).reshape(-1, 3)
    bark = np.median(core[ys <= low[3]], axis=0)
    stem = np.linalg.norm(core - bark, axis=1) < np.linalg.norm(core - flank, axis=1)
    foot, run = None, 0
    for i in range(int(np.searchsorted(ys, y_mid)), len(ys)):
        run = 0 if stem[i] else run + 1
        if stem[i]:
            foot = ys[i]
        if run >= max(2, int(0.4 * w)):
            break
    return foot


def _step_share(img, y, x, w):
    """The best share of the profile's variance that a stem-wide step explains, and its centre."""
    y0, y1 = int(round(y - 0.25 * w)), int(round(y + 0.25 * w)) + 1
    xs = np.arange(int(round(x - 1.6 * w)), int(round(x + 1.6 * w)) + 1)
    if y0 < 0 or y1 > img.shape[0] or xs[0] < 0 or xs[-1] >= img.shape[1]:
        return 0.0, x
    p = img[y0:y1, xs[0]:xs[-1] + 1].astype(np.float32).mean(0)
    p -= p.mean(0)
    total = float((p ** 2).sum()) + 1e-6
    best = (0.0, x)
    for dx in np.arange(-0.2, 0.21, 0.1) * w:
        for ws in (0.8, 1.0, 1.25):
            step = (np.abs(xs - (x + dx)) < ws * w / 2).astype(np.float32)
            step -= step.mean()
            b = (p * step[:, None]).sum(0) / float((step ** 2).sum())
            share = float(((b[None, :] * step[:, None]) ** 2).sum()) / total
            best = max(best, (share, x + dx))
    return best


def foot_step(img, parts, px_per_mm, k=3, max_mm=900.0, min_above=0.35):
    w, x, y, low = _lowest(parts)
    ys, shares = [], []
    while y < img.shape[0] - 1 and y < low[3] + max_mm * px_per_mm:
        share, xb = _step_share(img, y, x, w)
        ys.append(y)
        shares.append(share)
        if share >= 0.4:
            x = 0.5 * x + 0.5 * xb
        y += 0.25 * w
    s = np.array(shares)
    best, foot = 0.0, None
    for i in range(k - 1, len(s) - k):
        above, below = s[i - k + 1:i + 1].mean(), s[i + 1:i + 1 + k].mean()
        if above >= min_above and above - below > best:
            best, foot = above - below, ys[i] + 0.125 * w
    return foot


METHODS = {"edges": foot_edges, "core": foot_core, "step": foot_step}

if __name__ == "__main__":
    args = sys.argv[1:]
    verbose = "-v" in args
    args = [a for a in args if a != "-v"]
    method = METHODS[args[args.index("--method") + 1]]
    args = [a for i, a in enumerate(args) if a != "--method" and (i == 0 or args[i - 1] != "--method")]
    foot_errors, base_errors = [], []
    for out, pairs in zip(args[0::2], args[1::2]):
        for f in sorted(Path(out, "results_trees").glob("*.json")):
            j = json.loads(f.read_text())
            truth = json.loads(Path(pairs, f.stem, "truth.json").read_text())
            tree, cam = truth["tree"], truth["camera"]["main"]
            ph = j.get("phenotypes") or {}
            trunk = ph.get("trunk_diameter") or {}
            ids = [int(i) for i in re.findall(r"#(\d+)", trunk.get("depth_source") or "")]
            if not ids or trunk.get("depth_mm") is None:
                continue
            vc = j["virtual_camera"]
            scale = (eval(vc) if isinstance(vc, str) else vc)["main_scale"]  # noqa: S307 - our own JSON
            img = cv2.imread(str(Path(pairs, f.stem, "main.jpg")), cv2.IMREAD_COLOR)
            img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
            parts = np.array([j["detections"][i]["box_main_px"] for i in ids], float) * scale
            foot = method(img, parts, cam["focal_px"] * scale / trunk["depth_mm"])
            _, y_mm, z_mm = tree["trunk_base_mm"]
            true_row = cam["cy_px"] + cam["focal_px"] * y_mm / z_mm
            mm_per_px = z_mm / cam["focal_px"]
            fe = None if foot is None else (foot / scale - true_row) * mm_per_px
            base = (ph.get("tree_height") or {}).get("base") or {}
            be = None
            if base.get("moved_px") is not None:
                be = (base["box_bottom_px"] + base["moved_px"] - true_row) * mm_per_px
                base_errors.append(be)
            if fe is not None:
                foot_errors.append(fe)
            if verbose:
                print(f.stem, "foot", None if fe is None else round(fe), "base", None if be is None else round(be))
    fe, be = np.array(foot_errors), np.array(base_errors)
    for name, e in (("foot", fe), ("ground-contact base", be)):
        p10, p90 = np.percentile(e, [10, 90])
        print(f"{name}: {len(e)} read, error mm median {np.median(e):+.0f}, 10th / 90th {p10:+.0f} / {p90:+.0f}, "
              f"within 50 mm {100 * np.mean(np.abs(e) < 50):.0f} %")

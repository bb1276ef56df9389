"""Tried, not kept: a thin line across a stem box's core (a wire: seen across the core and both its flanks) taken
out before the match, either by cutting the core to its tallest part free of lines ("cut"), or by leaving the
parts it crosses out of the stem's median ("drop"). Rematches the stem parts of a scored run outside the
pipeline and compares each tree's median stem depth with the truth.

    python docs/experiments/stem_refine/cross_lines.py runs/tune_random30 runs/ab_r9201/defaults/results_trees
"""

import argparse
import json
from pathlib import Path

import cv2
import numpy as np

from applepheno.device import pipeline as P
from applepheno.device.capture.pair import read_pair
from applepheno.device.stereo.matching import CLASS_OPTIONS, disparity_range_px, match_box


def cross_rows(grey: np.ndarray, x0: int, y0: int, x1: int, y1: int, k: int = 3, t_abs: float = 4.0) -> list[int]:
    """Rows of [y0, y1) where a thin line (brighter or darker than the rows k above and below) runs across the
    core [x0, x1) and both flanks of the core's width: the line is not the stem's own."""
    h, w = grey.shape
    fw = max(x1 - x0, 20)
    ya, yb = max(k, y0 - k), min(h - k, y1 + k)
    segs = [(max(0, x0 - fw), x0), (x0, x1), (x1, min(w, x1 + fw))]
    if any(b - a < 4 for a, b in segs) or yb <= ya:
        return []
    g = grey[ya - k:yb + k]
    ridge = g[k:-k] - 0.5 * (g[:-2 * k] + g[2 * k:])
    med = np.stack([np.median(ridge[:, a:b], axis=1) for a, b in segs])
    same_sign = np.all(med > 0, axis=0) | np.all(med < 0, axis=0)
    weakest = np.min(np.abs(med), axis=0) * same_sign
    noise = 1.4826 * np.median(np.abs(med[[0, 2]])) + 1e-6
    return [ya + int(i) for i in np.flatnonzero(weakest > max(t_abs, 5 * noise))]


def cut_box(box: tuple[int, int, int, int], rows: list[int], margin: int = 4) -> tuple[int, int, int, int]:
    """The tallest run of the box's rows free of the lines (each line with a margin)."""
    x0, y0, x1, y1 = box
    edges = [y0, *sorted(rows), y1]
    runs = [(a if a == y0 else a + margin, b if b == y1 else b - margin) for a, b in zip(edges[:-1], edges[1:])]
    top, bottom = max(runs, key=lambda r: r[1] - r[0])
    return x0, top, x1, bottom


def stem_parts(pair_dir: Path, res: dict) -> list[tuple[bool, float | None, float | None]]:
    """(a line crosses it, depth error % as matched, depth error % cut) of each stem part near the stem."""
    opts = P.PipelineOptions()
    pair = read_pair(pair_dir)
    rotation, distortion, _ = P._rectification(pair, opts)
    main_img, uw_img, main_dec, uw_dec, uw_virtual = P.decode_pair(pair, opts, rotation, distortion)
    vp = P._virtual_pair(pair, main_img, uw_img, main_dec, uw_dec, rotation, distortion, opts, uw_virtual)
    cam = vp.camera
    d_min, d_max = disparity_range_px(cam.focal_px, cam.baseline_length_mm, opts.depth_min_mm, opts.depth_max_mm)
    grey = cv2.GaussianBlur(cv2.cvtColor(vp.main, cv2.COLOR_BGR2GRAY).astype(np.float32), (0, 0), 1.0)
    truth = json.loads((pair_dir / "truth.json").read_text())
    z_true, x_stem = truth["tree"]["graft_center_mm"][2], truth["tree"]["graft_center_px"][0]

    def error(box) -> float | None:
        m = match_box(vp.main, vp.ultrawide, box, baseline_dir=cam.baseline_dir, min_disp_px=d_min,
                      max_disp_px=d_max)
        return 100 * (cam.focal_px * cam.baseline_length_mm / m.disparity_px / z_true - 1) if m.ok else None

    out = []
    for o in res["detections"]:
        x1, y1, x2, y2 = o["box_main_px"]
        if o["class"] not in ("trunk", "graft") or not x1 - 50 <= x_stem <= x2 + 50:
            continue
        b = [v * cam.main_scale for v in o["box_main_px"]]
        fx, fy = CLASS_OPTIONS[o["class"]]["center_frac"]
        cx, cy, hw, hh = (b[0] + b[2]) / 2, (b[1] + b[3]) / 2, (b[2] - b[0]) / 2, (b[3] - b[1]) / 2
        core = (round(cx - fx * hw), round(cy - fy * hh), round(cx + fx * hw), round(cy + fy * hh))
        rows = cross_rows(grey, *core)
        before = error(core)
        out.append((bool(rows), before, error(cut_box(core, rows)) if rows else before))
    return out


def median_or_none(v: list[float | None]) -> float | None:
    v = [x for x in v if x is not None]
    return float(np.median(v)) if v else None


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("pairs", type=Path)
    p.add_argument("results", type=Path, help="a run's results_trees folder")
    a = p.parse_args()
    trees = []
    for tj in sorted(a.results.glob("tree_*.json")):
        parts = stem_parts(a.pairs / tj.stem, json.loads(tj.read_text()))
        free = [e for crossed, e, _ in parts if not crossed and e is not None]
        row = (median_or_none([e for _, e, _ in parts]), median_or_none([e for _, _, e in parts]),
               median_or_none(free) if free else median_or_none([e for _, e, _ in parts]))
        trees.append(row)
        print(tj.stem, f"lines across {sum(c for c, _, _ in parts)} of {len(parts)} parts;",
              "median depth error % as matched / cut / drop:", *(None if v is None else round(v, 1) for v in row))
    trees = [t for t in trees if None not in t]
    for k, name in enumerate(("as matched", "cut", "drop")):
        v = [abs(t[k]) for t in trees]
        print(f"{name}: {len(v)} trees, median |error| {np.median(v):.2f} %, over 5 %: {sum(e > 5 for e in v)}, "
              f"over 10 %: {sum(e > 10 for e in v)}")


if __name__ == "__main__":
    main()

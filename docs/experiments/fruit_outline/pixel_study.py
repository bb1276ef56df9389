"""How well do box and outline give a fruit's size in pixels? Both at the fruit's true depth, so only the
pixel extent differs. Fruit boxes come from an earlier ab_options run on the same pairs.

python docs/experiments/fruit_outline/pixel_study.py RESULTS_CSV PAIRS [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from applepheno.device.capture.pair import read_pair
from applepheno.device.measure import evaluate as ev
from applepheno.device.measure import results as res
from applepheno.device.measure.fruit_outline import fit_fruit_outline
from applepheno.device.pipeline import PipelineOptions, decode_pair


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("results", type=Path)
    p.add_argument("pairs", type=Path)
    p.add_argument("--json", type=Path)
    p.add_argument("--trees", type=int, default=0)
    a = p.parse_args()
    rows = res.read_csv(res.fruits_csv_path(a.results))
    out, reasons, t_fit = [], {}, 0.0
    trees = sorted({r["tree"] for r in rows})
    if a.trees:
        trees = trees[:a.trees]
    for tree in trees:
        truth = ev.load_truth(a.pairs, tree)
        trues = ev._truth_fruit(truth, 0.4)
        preds = [r for r in rows if r["tree"] == tree and r["horizontal_mm"]]
        boxes = [tuple(float(q[k]) for k in ("x1", "y1", "x2", "y2")) for q in preds]
        pair = read_pair(a.pairs / tree)
        main_img, _, main_dec, _ = decode_pair(pair, PipelineOptions())
        f_full = pair.main.intrinsics.focal_px
        s = main_dec.focal_px / f_full
        for i, j in ev.match_fruit(boxes, [tuple(f["box"]) for f in trues]):
            b = boxes[i]
            bd = tuple((v + 0.5) * s - 0.5 for v in b)
            t0 = time.perf_counter()
            o = fit_fruit_outline(main_img, bd)
            t_fit += time.perf_counter() - t0
            z = trues[j]["center_mm"][2]
            th, tv = trues[j]["horizontal_diameter_mm"], trues[j]["vertical_diameter_mm"]
            box_h, box_v = (b[2] - b[0]) * z / f_full / th - 1, (b[3] - b[1]) * z / f_full / tv - 1
            if o.ok:
                oh, ov = o.width_px / s * z / f_full / th - 1, o.height_px / s * z / f_full / tv - 1
            else:
                oh, ov = box_h, box_v
                key = o.reason.split(" ")[0] + " " + " ".join(o.reason.split(" ")[1:3])
                reasons[key] = reasons.get(key, 0) + 1
            out.append((box_h, box_v, oh, ov, float(o.ok), trues[j]["visible_fraction"]))
    x = np.array(out)
    n = len(x)
    print(f"{n} fruit, outline accepted {x[:, 4].mean():.1%}, fit {1000 * t_fit / n:.2f} ms per fruit")
    for name, sel in (("all", np.ones(n, bool)), ("visible >= 0.95", x[:, 5] >= 0.95),
                      ("visible 0.6-0.95", (x[:, 5] >= 0.6) & (x[:, 5] < 0.95)), ("visible < 0.6", x[:, 5] < 0.6),
                      ("outline accepted", x[:, 4] > 0)):
        s_ = x[sel]
        if len(s_):
            m = [f"{100 * np.mean(abs(s_[:, k])):5.2f} (bias {100 * np.median(s_[:, k]):+5.1f})" for k in range(4)]
            print(f"{name:18s} n {len(s_):4d}  box H {m[0]} V {m[1]} | outline H {m[2]} V {m[3]}")
    print("refused:", dict(sorted(reasons.items(), key=lambda kv: -kv[1])))
    if a.json:
        a.json.write_text(json.dumps({"rows": out}, indent=0))


if __name__ == "__main__":
    main()

"""Per stem part near the target's stem: its depth error against the truth, and whether a trellis wire crosses
its matched core (the wires re-projected from the simulator's scene, so for tuning pairs only).

    python docs/experiments/stem_refine/wire_parts.py runs/tune_random30 runs/ab_r9201/defaults/results_trees \\
        --seed 9201 --style random --scale 0.5
"""

import argparse
import json
from pathlib import Path

import numpy as np

from applepheno.device.capture.profiles import load_profile
from applepheno.sim.cameras import make_cameras
from applepheno.sim.pairs import pair_scene, tree_seed
from applepheno.sim.randomise import draw_style, style_rng
from applepheno.sim.scene import style_knobs
from applepheno.sim.styles import get_style


def wire_rows(scene, main, x_px: float) -> list[float]:
    """The image rows where the scene's wires pass the column x_px (wires out of view left out)."""
    rows = []
    for w in scene.wires:
        pc = main.to_cam(np.linspace(w.p0, w.p1, 4001))
        px = main.project(pc[pc[:, 2] > 100])
        k = int(np.argmin(np.abs(px[:, 0] - x_px)))
        if abs(px[k, 0] - x_px) < 20:
            rows.append(float(px[k, 1]))
    return rows


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("pairs", type=Path)
    p.add_argument("results", type=Path, help="a run's results_trees folder")
    p.add_argument("--seed", type=int, required=True)
    p.add_argument("--style", default="default")
    p.add_argument("--scale", type=float, default=0.5)
    a = p.parse_args()
    prof = load_profile("realme-gt-neo2")
    crossed_err, free_err = [], []
    for tj in sorted(a.results.glob("tree_*.json")):
        i = int(tj.stem.split("_")[1])
        res = json.loads(tj.read_text())
        truth = json.loads((a.pairs / tj.stem / "truth.json").read_text())
        st = draw_style(style_rng(tree_seed(a.seed, i))) if a.style == "random" else get_style(a.style)
        scene = pair_scene(prof, tree_seed(a.seed, i), style_knobs(st), style=st)
        main_cam, _ = make_cameras(prof, scene.rig, a.scale)
        z_true = truth["tree"]["graft_center_mm"][2]
        x_stem = truth["tree"]["graft_center_px"][0]
        rows = wire_rows(scene, main_cam, x_stem)
        for o in res["detections"]:
            x1, y1, x2, y2 = o["box_main_px"]
            if o["class"] not in ("trunk", "graft") or o.get("depth_mm") is None or not x1 - 50 <= x_stem <= x2 + 50:
                continue
            half = (y2 - y1) / 2 * (0.8 if o["class"] == "graft" else 1.0)  # the matched core (CLASS_OPTIONS)
            crossed = any(abs(r - (y1 + y2) / 2) <= half + 6 for r in rows)
            err = 100 * (o["depth_mm"] / z_true - 1)
            (crossed_err if crossed else free_err).append(abs(err))
            print(f"{tj.stem} {o['class']} {err:+.1f} %{' wire' if crossed else ''}")
    for name, v in (("crossed by a wire", crossed_err), ("not crossed", free_err)):
        print(f"parts {name}: {len(v)}, median |depth error| {np.median(v):.1f} %, over 5 %: {sum(e > 5 for e in v)}")


if __name__ == "__main__":
    main()

"""How far from the target canopy's dense depth the target's own parts lie, and the other trees' parts.

The record behind measure/target.py's AGREE_RANGE. Every pair is measured with nothing dropped; each
detection inside the target's whole-tree box is then labelled by the simulator's truth: a part of the
target (IoU >= 0.5 with one of the target's labels of its class), of another tree, or neither. For each,
the ratio of its matched depth to the canopy depth is tallied, and so is the ratio of the true stem depth.

    python -m applepheno.bench.depth_agreement runs/tune9001 --out runs/depth_agreement
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from applepheno.device.capture.pair import find_pairs
from applepheno.device.detect.detector import load_detector
from applepheno.device.measure.evaluate import box_iou
from applepheno.device.pipeline import PipelineOptions, run_pair

REPO = Path(__file__).resolve().parents[1]


def _owner(det: dict, labels: list[dict], target_tree: int) -> str:
    best, owner = 0.5, "none"
    for lab in labels:
        if lab["name"] != det["class"]:
            continue
        iou = box_iou(tuple(det["box_main_px"]), tuple(lab["box_px"]))
        if iou >= best:
            best, owner = iou, "target" if lab.get("tree") == target_tree else "other"
    return owner


def tally(pairs_root: Path, model: Path, backend: str, from_json: Path | None = None) -> dict:
    """from_json: a folder of per-tree JSON files of a run with the target check on (its detections and
    canopy depth are all this needs), instead of measuring the pairs again."""
    det = None if from_json else load_detector(model, backend=backend)
    ratios: dict[str, list[float]] = {"target": [], "other": [], "none": []}
    stem, back = [], []
    for pair in find_pairs(pairs_root):
        if from_json:
            r = json.loads((from_json / f"{pair.name}.json").read_text())
        else:
            r = run_pair(pair, det, PipelineOptions(target_agree_range=(0.0, float("inf")))).as_dict()
        canopy = (r.get("target") or {}).get("canopy_depth_mm")
        if not canopy:
            continue
        truth = json.loads((pair / "truth.json").read_text())
        stem.append(truth["tree"]["graft_center_mm"][2] / canopy)
        back += [t["graft_center_mm"][2] / canopy for t in truth["trees"] if t["row"] == 1
                 and abs(t["graft_center_px"][0] - truth["tree"]["graft_center_px"][0]) < 2000]
        x1, y1, x2, y2 = r["target"]["box_main_px"]
        for d in r["detections"]:
            if d["depth_mm"] is None or d["class"] == "whole_tree":
                continue
            cx, cy = (d["box_main_px"][0] + d["box_main_px"][2]) / 2, (d["box_main_px"][1] + d["box_main_px"][3]) / 2
            if not (x1 <= cx <= x2 and y1 <= cy <= y2):
                continue
            ratios[_owner(d, truth["labels"], truth["target_tree"])].append(d["depth_mm"] / canopy)
    return {"ratios": ratios, "stem": stem, "back_row_stems": back}


def _q(v: list[float]) -> str:
    if not v:
        return "none"
    a = np.asarray(v)
    qs = np.percentile(a, [1, 5, 50, 95, 99])
    return f"n={a.size}: p1 {qs[0]:.2f}, p5 {qs[1]:.2f}, median {qs[2]:.2f}, p95 {qs[3]:.2f}, p99 {qs[4]:.2f}"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("pairs", type=Path)
    p.add_argument("--model", type=Path, default=REPO / "models" / "yolov5s-apple.yaml")
    p.add_argument("--backend", default="onnxruntime")
    p.add_argument("--out", type=Path, default=None, help="write the tallies as JSON here")
    p.add_argument("--from-json", type=Path, default=None,
                   help="per-tree JSON folder of a run with the target check on, instead of measuring again")
    args = p.parse_args(argv)
    t = tally(args.pairs, args.model, args.backend, args.from_json)
    lines = [f"# python -m applepheno.bench.depth_agreement {' '.join(argv or sys.argv[1:])}",
             "ratio = depth / the target canopy's dense depth (near mode of the box's upper 3/4)",
             f"true target stem:            {_q(t['stem'])}",
             f"true back-row stems in view: {_q(t['back_row_stems'])}"]
    for k, v in t["ratios"].items():
        lines.append(f"matched parts of {k:7s}:    {_q(v)}")
    print("\n".join(lines))
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "depth_agreement.json").write_text(json.dumps(t))
        (args.out / "depth_agreement.txt").write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

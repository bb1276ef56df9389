"""Trunk AP@0.5 with the raw boxes and with the stacks re-tiled (device/detect/trunk_stack.py), over a grid of settings.

The checkpoint runs once over the split(s) at validation thresholds (conf 0.001, IoU 0.6, raw trunk boxes);
each setting is then applied to the same detections and scored with train.metrics. Choose settings on images
no model trained on, not on the split that reports the mAP: the shipped ones were chosen on 120 fresh renders
(`applepheno sim dataset --images 120 --seed 7 --out data/sim120-1280-tune --imgsz 1280`, split train+val;
the alternative lattices also on seed 8, `--out data/sim120-1280-tune8`).

    python -m applepheno.bench.trunk_stack --weights models/yolov5s-apple.pt --data data/sim120-1280-tune \
        --split train+val
"""

from __future__ import annotations

import argparse
import itertools
import sys

import numpy as np

Pairs = list[tuple[np.ndarray, np.ndarray]]


def raw_predictions(weights: str, data: str, splits: list[str]) -> tuple[Pairs, list[str]]:
    """Per image (detections x1 y1 x2 y2 score cls, labels cls x1 y1 x2 y2) in input px, raw trunk boxes."""
    import torch

    from applepheno.train.data import load_data_config
    from applepheno.train.model import load_checkpoint
    from applepheno.train.val import NmsSettings, make_loader, predictions

    model = load_checkpoint(weights, "cpu")
    cfg = load_data_config(data)
    files = [f for s in splits for f in getattr(cfg, s)]
    loader = make_loader(files, cfg.nc, max(model.input_hw), 8, shape=model.input_hw)
    pairs = []
    for _, _, batch in predictions(model, loader, torch.device("cpu"), NmsSettings(trunk_stack=None), progress=True):
        pairs += batch
    return pairs, list(model.names)


def trunk_ap(pairs: Pairs, names: list[str], settings) -> tuple[float, float]:
    """(trunk AP@0.5, mAP@0.5) with `settings` (a TrunkStackSettings, or None for the raw boxes)."""
    from applepheno.train.metrics import compute_metrics
    from applepheno.train.val import apply_trunk_stack

    m = compute_metrics([(apply_trunk_stack(d, names, settings), g) for d, g in pairs], names)
    return float(m.ap[names.index("trunk"), 0]), float(m.map50)


def main(argv: list[str] | None = None) -> int:
    from applepheno.device.detect.trunk_stack import TrunkStackSettings

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--weights", required=True, help="checkpoint from applepheno train")
    p.add_argument("--data", required=True, help="dataset folder or data.yaml")
    p.add_argument("--split", default="val", help="split(s) of data.yaml, joined by '+' (default val)")
    p.add_argument("--pitch", type=float, nargs="+", default=[0.74, 0.77, 0.8, 0.83, 0.86])
    p.add_argument("--min-score", type=float, nargs="+", default=[0.25, 0.4, 0.55])
    p.add_argument("--demote", type=float, nargs="+", default=[0.3, 0.5, 0.7])
    p.add_argument("--alternate", type=float, nargs="+", default=[0.0, 0.8],
                   help="score factors of the alternative lattices (0: none)")
    p.add_argument("--pitch-spread", type=float, nargs="+", default=[0.07],
                   help="alternative lattices at pitch x (1 -+ this)")
    p.add_argument("--graft-offset", type=float, nargs="+", default=[-1.0],
                   help="start from the graft box's top lowered by this many pitches (negative: the trunk box)")
    a = p.parse_args(argv)
    pairs, names = raw_predictions(a.weights, a.data, a.split.split("+"))
    trunk, map50 = trunk_ap(pairs, names, None)
    default = TrunkStackSettings()
    print(f"{len(pairs)} images of {a.data} ({a.split}), {a.weights}")
    print("| pitch / height | min score | demote | alternatives | pitch spread | graft offset | trunk AP@0.5 | "
          "mAP@0.5 |\n|---|---|---|---|---|---|---|---|")
    print(f"| raw boxes | | | | | | {100 * trunk:.2f} | {100 * map50:.2f} |")
    for pitch, smin, dem, alt, spread, graft in itertools.product(a.pitch, a.min_score, a.demote, a.alternate,
                                                                  a.pitch_spread, a.graft_offset):
        s = TrunkStackSettings(min_score=smin, pitch_over_height=pitch, demote=dem, alternate=alt,
                               pitch_spread=spread, graft_offset=graft if graft >= 0 else None)
        trunk, map50 = trunk_ap(pairs, names, s)
        mark = " (default)" if s == default else ""
        print(f"| {pitch:g} | {smin:g} | {dem:g} | {alt:g} | {spread:g} | {graft if graft >= 0 else '-'}{mark} | "
              f"{100 * trunk:.2f} | {100 * map50:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

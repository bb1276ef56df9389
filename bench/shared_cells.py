"""How often YOLOv5's target assignment gives one prediction (level, cell, anchor) to two targets, per class.

The loss trains such a shared prediction towards both boxes; `hyp unique_cells` keeps only the nearest
(train/loss.py). Targets come from the training split through validation's letterbox (no augmentation), at
the checkpoint's input.

    python -m applepheno.bench.shared_cells --weights models/yolov5s-apple.pt --data data/sim300-960-paper --images 300
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter

import torch


def shared_counts(loss, raw: list[torch.Tensor], targets: torch.Tensor) -> tuple[Counter, Counter]:
    """(assignments, shared assignments) per (level, class) for one batch."""
    total, shared = Counter(), Counter()
    for level, t in enumerate(loss.build_targets(raw, targets)):
        key = torch.stack((t.image, t.anchor, t.gj, t.gi), 1)
        _, inverse, counts = torch.unique(key, dim=0, return_inverse=True, return_counts=True)
        for c, n in zip(t.cls.tolist(), counts[inverse].tolist()):
            total[(level, c)] += 1
            shared[(level, c)] += n > 1
    return total, shared


def main(argv: list[str] | None = None) -> int:
    from applepheno.train.data import load_data_config
    from applepheno.train.loss import YoloLoss
    from applepheno.train.model import load_checkpoint
    from applepheno.train.val import make_loader

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--weights", required=True, help="checkpoint (for its anchors and input size)")
    p.add_argument("--data", required=True, help="dataset folder or data.yaml (its train split is used)")
    p.add_argument("--images", type=int, default=300, help="first N training images (default 300)")
    a = p.parse_args(argv)
    model = load_checkpoint(a.weights, "cpu")
    cfg = load_data_config(a.data)
    h, w = model.input_hw
    loss = YoloLoss(model.anchors_grid, cfg.nc, {}, max(h, w))
    total, shared = Counter(), Counter()
    for _, targets, _ in make_loader(cfg.train[:a.images], cfg.nc, max(h, w), 8, shape=model.input_hw):
        raw = [torch.zeros(1, 1, h // s, w // s) for s in (int(v) for v in model.stride)]
        t, s = shared_counts(loss, raw, targets)
        total.update(t)
        shared.update(s)
    print("| level | class | assignments | shared with another target |\n|---|---|---|---|")
    for (level, c), n in sorted(total.items()):
        print(f"| P{level + 3} | {cfg.names[c]} | {n} | {shared[(level, c)] / n:.1%} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

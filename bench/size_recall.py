"""Recall per class and object size, and what a class's unmatched detections are: misses or misplacements.

Each label of the val split is matched to the best-overlapping detection of its class (conf >= --conf, greedy
NMS at IoU 0.6) and counted as found at IoU 0.5, and also at a looser 0.3. A box that is found at 0.3 but
not at 0.5 is found but badly placed. Sizes are the label's long side, rescaled to a 640 px long image side
so that renders at different resolutions share the bins.

With --kinds CLASS, each detection of that class (best score first) is put in one of four kinds: it matches
a free label at IoU 0.5 (true positive), a label already taken (duplicate), overlaps a label at IoU 0.1-0.5
(misplaced), or none (elsewhere). For the trunk's stacked sections, many duplicates and misplacements mean the
detector draws sections at other positions along the stem, not that it misses trunks. The misplaced boxes'
median 1-D overlap with their label, across (x) and along (y) the image, says which way they are off.

    python -m applepheno.bench.size_recall --weights models/yolov5s-apple.pt --data data/sim300-960-paper --kinds trunk
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

BINS_PX = (0, 6, 8, 12, 20, float("inf"))


def size_recall(weights: str, data: str, conf: float = 0.25, bins_px: tuple[float, ...] = BINS_PX,
                kinds_class: str | None = None) -> tuple[list[dict], dict[str, int], np.ndarray]:
    """Rows of class, size bin, label count and recall at IoU 0.5 and 0.3; the detection kinds of
    `kinds_class` (empty without it); and the (x, y) 1-D IoUs of its misplaced boxes, one row each."""
    import torch

    from applepheno.train.data import load_data_config
    from applepheno.train.metrics import box_iou_np
    from applepheno.train.model import load_checkpoint
    from applepheno.train.val import NmsSettings, make_loader, predictions

    model = load_checkpoint(weights, "cpu")
    cfg = load_data_config(data)
    loader = make_loader(cfg.val, cfg.nc, max(model.input_hw), 8, shape=model.input_hw)
    long_side = max(model.input_hw)
    found: dict[int, list[tuple[float, float]]] = {c: [] for c in range(cfg.nc)}
    kinds = {"true positive": 0, "duplicate": 0, "misplaced": 0, "elsewhere": 0}
    misplaced: list[tuple[float, float]] = []
    kc = cfg.names.index(kinds_class) if kinds_class else -1
    nms = NmsSettings(conf_thres=conf, multi_label=False, trunk_stack=None)  # the detector's own boxes
    for _, _, pairs in predictions(model, loader, torch.device("cpu"), nms):
        for det, labels in pairs:
            gcls, gt = labels[:, 0].astype(int), labels[:, 1:5]
            for c in range(cfg.nc):
                g, p = gt[gcls == c], det[det[:, 5] == c]
                if not len(g):
                    continue
                best = box_iou_np(g, p[:, :4]).max(1) if len(p) else np.zeros(len(g))
                # the image's long side is the letterbox's long side (the photo fills it)
                size = np.maximum(g[:, 2] - g[:, 0], g[:, 3] - g[:, 1]) * 640.0 / long_side
                found[c] += list(zip(size.tolist(), best.tolist()))
                if c == kc:
                    _count_kinds(g, p[np.argsort(-p[:, 4])], kinds, misplaced)
    rows = []
    for c, pairs in found.items():
        a = np.array(pairs).reshape(-1, 2)
        for lo, hi in zip(bins_px[:-1], bins_px[1:]):
            sel = (a[:, 0] >= lo) & (a[:, 0] < hi)
            if sel.any():
                rows.append({"class": cfg.names[c], "size_px": (lo, hi), "labels": int(sel.sum()),
                             "recall_iou50": float((a[sel, 1] >= 0.5).mean()),
                             "recall_iou30": float((a[sel, 1] >= 0.3).mean())})
    return rows, (kinds if kinds_class else {}), np.array(misplaced).reshape(-1, 2)


def _overlap_1d(lo1: float, hi1: float, lo2: float, hi2: float) -> float:
    inter = max(0.0, min(hi1, hi2) - max(lo1, lo2))
    return inter / max(1e-9, max(hi1, hi2) - min(lo1, lo2))


def _count_kinds(gt: np.ndarray, det_by_score: np.ndarray, kinds: dict[str, int],
                 misplaced: list[tuple[float, float]] | None = None) -> None:
    from applepheno.train.metrics import box_iou_np

    taken: set[int] = set()
    for b in det_by_score:
        iou = box_iou_np(b[None, :4], gt)[0]
        j = int(iou.argmax())
        if iou[j] >= 0.5 and j not in taken:
            kinds["true positive"] += 1
            taken.add(j)
        elif iou[j] >= 0.5:
            kinds["duplicate"] += 1
        elif iou[j] >= 0.1:
            kinds["misplaced"] += 1
            if misplaced is not None:
                g = gt[j]
                misplaced.append((_overlap_1d(b[0], b[2], g[0], g[2]), _overlap_1d(b[1], b[3], g[1], g[3])))
        else:
            kinds["elsewhere"] += 1


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--weights", required=True, help="checkpoint from applepheno train")
    p.add_argument("--data", required=True, help="dataset folder or data.yaml (its val split is used)")
    p.add_argument("--conf", type=float, default=0.25, help="detection confidence threshold (default 0.25)")
    p.add_argument("--kinds", metavar="CLASS", help="also sort this class's detections into kinds (see above)")
    a = p.parse_args(argv)
    rows, kinds, misplaced = size_recall(a.weights, a.data, a.conf, kinds_class=a.kinds)
    print("| class | long side px (at 640) | labels | recall IoU 0.5 | recall IoU 0.3 |\n|---|---|---|---|---|")
    for r in rows:
        lo, hi = r["size_px"]
        span = f"{lo:g}+" if hi == float("inf") else f"{lo:g}-{hi:g}"
        print(f"| {r['class']} | {span} | {r['labels']} | {r['recall_iou50']:.3f} | {r['recall_iou30']:.3f} |")
    if kinds:
        print(f"\n{a.kinds} detections at conf >= {a.conf:g}: " + ", ".join(f"{k} {v}" for k, v in kinds.items()))
    if len(misplaced):
        mx, my = np.median(misplaced, axis=0)
        print(f"misplaced {a.kinds} boxes, median 1-D IoU with their label: across (x) {mx:.2f}, along (y) {my:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

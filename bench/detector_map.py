"""mAP@0.5 of an exported detector (any device backend) on a YOLO-format split, torch-free.

The device detector runs at validation thresholds (conf 0.001, IoU 0.6) on each image of the split and is
scored with train.metrics (COCO-style 101-point AP, the numbers `applepheno val` prints), boxes in
original-image px against the normalised labels scaled to each image.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from applepheno.errors import UserError

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")
VAL_CONF, VAL_IOU = 0.001, 0.6


def split_images(data_yaml: str | Path, split: str = "val") -> list[Path]:
    """Image files of a split named in an Ultralytics data.yaml (a folder, a list file, or a list of either).

    `split` may join several with '+', e.g. "train+val" for a fresh set no model was trained on.
    """
    data_yaml = Path(data_yaml)
    if not data_yaml.is_file():
        raise UserError(f"{data_yaml}: dataset YAML not found")
    cfg = yaml.safe_load(data_yaml.read_text()) or {}
    root = Path(cfg.get("path") or data_yaml.parent)
    if not root.is_absolute():
        root = (data_yaml.parent / root).resolve()
    entries = []
    for name in split.split("+"):
        if name not in cfg:
            raise UserError(f"{data_yaml}: no '{name}' split")
        entries += cfg[name] if isinstance(cfg[name], list) else [cfg[name]]
    files: list[Path] = []
    for e in entries:
        p = root / e
        if p.is_dir():
            files += sorted(q for q in p.rglob("*") if q.suffix.lower() in IMAGE_SUFFIXES)
        elif p.is_file():
            files += [(root / line.strip()) for line in p.read_text().splitlines() if line.strip()]
    return files


def label_path(image: Path) -> Path:
    parts = list(image.parts)
    idx = len(parts) - 1 - parts[::-1].index("images") if "images" in parts else None
    if idx is None:
        return image.with_suffix(".txt")
    parts[idx] = "labels"
    return Path(*parts).with_suffix(".txt")


def read_labels(path: Path, width: int, height: int) -> np.ndarray:
    """(m, 5) cls x1 y1 x2 y2 in px from a YOLO label file (missing file = no objects)."""
    if not path.is_file():
        return np.zeros((0, 5))
    rows = [line.split() for line in path.read_text().splitlines() if line.strip()]
    if not rows:
        return np.zeros((0, 5))
    a = np.asarray(rows, dtype=np.float64)[:, :5]
    xc, yc, w, h = a[:, 1] * width, a[:, 2] * height, a[:, 3] * width, a[:, 4] * height
    return np.stack((a[:, 0], xc - w / 2, yc - h / 2, xc + w / 2, yc + h / 2), 1)


def _inside_trees(dets: np.ndarray, labels: np.ndarray, tree_cls: int) -> tuple[np.ndarray, np.ndarray]:
    """Keep the tree rows, and the other rows whose box centre lies in a labelled tree box (labels: cls x1 y1
    x2 y2; detections: x1 y1 x2 y2 score cls)."""
    trees = labels[labels[:, 0] == tree_cls, 1:5]

    def inside(xyxy: np.ndarray) -> np.ndarray:
        cx, cy = (xyxy[:, 0] + xyxy[:, 2]) / 2, (xyxy[:, 1] + xyxy[:, 3]) / 2
        return np.any((cx[:, None] >= trees[None, :, 0]) & (cx[:, None] <= trees[None, :, 2])
                      & (cy[:, None] >= trees[None, :, 1]) & (cy[:, None] <= trees[None, :, 3]), 1)

    keep_l = (labels[:, 0] == tree_cls) | inside(labels[:, 1:5])
    keep_d = (dets[:, 5] == tree_cls) | inside(dets[:, :4])
    return dets[keep_d], labels[keep_l]


def detector_map50(sidecar: str | Path, backend: str, data_yaml: str | Path, split: str = "val",
                   threads: int = 2, limit: int | None = None, trunk_stack: bool = True,
                   two_pass: object | None = None, inside_tree: bool = False) -> dict:
    """mAP@0.5 (and per-class AP@0.5) of the exported detector on the split; trunk stacks re-tiled as
    `applepheno val` does by default, unless trunk_stack is False. With `two_pass` (TwoPassSettings) the
    detector runs as device/detect/two_pass.py lays it out, and the mean network input per image comes back.
    With `inside_tree`, labels and detections of the other classes count only when their centre lies inside a
    labelled whole-tree box: what measuring a tree uses (a neighbour's fruit is not the target's); the scores
    over every label then come back under "all_labels"."""
    import cv2

    from applepheno.device.detect.detector import load_detector
    from applepheno.device.detect.trunk_stack import TrunkStackSettings
    from applepheno.train.metrics import compute_metrics

    images = split_images(data_yaml, split)[:limit]
    if not images:
        raise UserError(f"{data_yaml}: the '{split}' split has no images")
    det = load_detector(sidecar, backend=backend, threads=threads, conf_thres=VAL_CONF, iou_thres=VAL_IOU,
                        passes="single")
    det.trunk_stack = TrunkStackSettings() if trunk_stack else None
    base, pixels = det, []
    if two_pass is not None:
        from applepheno.device.detect.two_pass import TwoPassDetector

        det = TwoPassDetector(base, two_pass)
    stats, stats_all = [], []
    for img_path in images:
        img = cv2.imread(str(img_path), cv2.IMREAD_COLOR)
        if img is None:
            raise UserError(f"{img_path}: cannot decode image")
        dets = det(img)
        pixels.append(sum(h * w for h, w in det.last_inputs) if two_pass is not None else int(np.prod(
            base.input_hw_for(*img.shape[:2]))))
        d = np.asarray([[*x.box, x.score, x.cls] for x in dets], dtype=np.float64).reshape(-1, 6)
        labels = read_labels(label_path(img_path), img.shape[1], img.shape[0])
        stats_all.append((d, labels))
        if inside_tree and "whole_tree" in base.spec.names:
            d, labels = _inside_trees(d, labels, base.spec.names.index("whole_tree"))
        stats.append((d, labels))

    def summary(st: list) -> dict:
        m = compute_metrics(st, base.spec.names)
        return {"map50": round(m.map50, 4), "map50_95": round(m.map, 4),
                "ap50_per_class": {n: (None if not m.present[c] else round(float(m.ap[c, 0]), 4))
                                   for c, n in enumerate(m.names)}}

    return {**summary(stats), "all_labels": summary(stats_all) if inside_tree else None,
            "images": len(images), "split": split, "data": str(data_yaml), "backend": backend,
            "sidecar": str(sidecar), "conf_thres": VAL_CONF, "iou_thres": VAL_IOU,
            "trunk_stack": base.trunk_stack.describe() if base.trunk_stack else "raw trunk boxes",
            "input_px_mean": round(float(np.mean(pixels))),
            "two_pass": None if two_pass is None else two_pass.as_dict()}

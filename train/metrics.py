"""Detection metrics the way COCO computes them: greedy matching, 101-point interpolated AP.

Matching (per image and class, as pycocotools): detections in descending score order each take the
still-unmatched ground truth of their class with the highest IoU >= the threshold. AP is the mean over
the 101 recall points 0, 0.01, .., 1 of the precision envelope (max precision at any recall >= r),
0 where that recall is never reached. mAP averages over classes with at least one ground-truth box;
mAP@0.5:0.95 also averages over the IoU thresholds 0.50, 0.55, .., 0.95.
P and R are given at the one confidence threshold that maximises the mean F1 over classes at IoU 0.5
(the operating point YOLOv5 reports).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

IOU_THRESHOLDS = np.linspace(0.5, 0.95, 10)
RECALL_POINTS = np.linspace(0.0, 1.0, 101)


def box_iou_np(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pairwise IoU of xyxy boxes (N, 4) x (M, 4) -> (N, M), areas as w*h (the pycocotools convention)."""
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    lt = np.maximum(a[:, None, :2], b[None, :, :2])
    rb = np.minimum(a[:, None, 2:], b[None, :, 2:])
    inter = np.clip(rb - lt, 0, None).prod(-1)
    return inter / np.maximum(area_a[:, None] + area_b[None, :] - inter, 1e-12)


def match_image(det: np.ndarray, gt: np.ndarray, iou_thresholds: np.ndarray = IOU_THRESHOLDS) -> np.ndarray:
    """det: (n, 6) x1 y1 x2 y2 score cls; gt: (m, 5) cls x1 y1 x2 y2. Returns (n, T) true-positive flags
    in det's row order."""
    n, nt = len(det), len(iou_thresholds)
    correct = np.zeros((n, nt), bool)
    if n == 0 or len(gt) == 0:
        return correct
    iou = box_iou_np(det[:, :4], gt[:, 1:5])
    iou[det[:, 5][:, None] != gt[:, 0][None, :]] = -1.0  # only the same class can match
    taken = np.zeros((len(gt), nt), bool)
    cols = np.arange(nt)
    for d in np.argsort(-det[:, 4], kind="mergesort"):
        cand = np.where(~taken & (iou[d][:, None] >= iou_thresholds[None, :]), iou[d][:, None], -1.0)
        best = cand.argmax(0)
        ok = cand[best, cols] >= 0
        taken[best[ok], cols[ok]] = True
        correct[d, ok] = True
    return correct


def coco_ap(tp: np.ndarray, conf: np.ndarray, n_gt: int) -> tuple[float, np.ndarray, np.ndarray]:
    """101-point AP of one class at one IoU threshold; also the recall and the precision envelope."""
    if n_gt == 0 or len(tp) == 0:
        return 0.0, np.zeros(0), np.zeros(0)
    order = np.argsort(-conf, kind="mergesort")
    tpc = np.cumsum(tp[order])
    fpc = np.cumsum(~tp[order])
    recall = tpc / n_gt
    precision = tpc / (tpc + fpc)
    envelope = np.maximum.accumulate(precision[::-1])[::-1]
    idx = np.searchsorted(recall, RECALL_POINTS, side="left")
    q = np.where(idx < len(recall), envelope[np.minimum(idx, len(recall) - 1)], 0.0)
    return float(q.mean()), recall, envelope


@dataclass
class DetectionMetrics:
    names: list[str]
    n_images: int
    n_gt: np.ndarray  # (nc,) ground-truth boxes per class
    precision: np.ndarray  # (nc,) at the best-mean-F1 confidence
    recall: np.ndarray  # (nc,)
    ap: np.ndarray  # (nc, 10) AP per class per IoU threshold; NaN for classes without ground truth
    conf_best_f1: float
    pr_curves: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)  # cls -> (R, P) @0.5

    @property
    def present(self) -> np.ndarray:
        return self.n_gt > 0

    @property
    def ap50(self) -> np.ndarray:
        return self.ap[:, 0]

    @property
    def map50(self) -> float:
        return float(np.nanmean(self.ap[self.present, 0])) if self.present.any() else 0.0

    @property
    def map(self) -> float:
        return float(np.nanmean(self.ap[self.present])) if self.present.any() else 0.0

    @property
    def mp(self) -> float:
        return float(self.precision[self.present].mean()) if self.present.any() else 0.0

    @property
    def mr(self) -> float:
        return float(self.recall[self.present].mean()) if self.present.any() else 0.0

    @property
    def fitness(self) -> float:
        """YOLOv5's model-selection score."""
        return 0.1 * self.map50 + 0.9 * self.map


def compute_metrics(stats: list[tuple[np.ndarray, np.ndarray]], names: list[str]) -> DetectionMetrics:
    """stats: per image (det (n, 6) xyxy score cls, gt (m, 5) cls xyxy), boxes in the same px frame."""
    nc = len(names)
    correct, conf, pcls, tcls = [], [], [], []
    for det, gt in stats:
        correct.append(match_image(det, gt))
        conf.append(det[:, 4])
        pcls.append(det[:, 5].astype(int))
        tcls.append(gt[:, 0].astype(int))
    correct = np.concatenate(correct) if correct else np.zeros((0, 10), bool)
    conf = np.concatenate(conf) if conf else np.zeros(0)
    pcls = np.concatenate(pcls) if pcls else np.zeros(0, int)
    tcls = np.concatenate(tcls) if tcls else np.zeros(0, int)
    n_gt = np.bincount(tcls, minlength=nc)[:nc]

    ap = np.full((nc, len(IOU_THRESHOLDS)), np.nan)
    thresholds = np.linspace(0, 1, 1000)
    p_at = np.zeros((nc, len(thresholds)))
    r_at = np.zeros((nc, len(thresholds)))
    curves = {}
    for c in range(nc):
        sel = pcls == c
        if n_gt[c] == 0:
            continue
        for t in range(len(IOU_THRESHOLDS)):
            ap[c, t], rec, env = coco_ap(correct[sel, t], conf[sel], int(n_gt[c]))
            if t == 0:
                curves[c] = (rec, env)
        if sel.any():
            # precision and recall if we kept only detections with conf > threshold
            order = np.argsort(-conf[sel], kind="mergesort")
            cs, tp = conf[sel][order], correct[sel, 0][order]
            tpc, fpc = np.cumsum(tp), np.cumsum(~tp)
            k = np.searchsorted(-cs, -thresholds, side="left")  # number of detections with conf > thr
            tpk = np.where(k > 0, tpc[np.maximum(k - 1, 0)], 0)
            fpk = np.where(k > 0, fpc[np.maximum(k - 1, 0)], 0)
            p_at[c] = np.where(tpk + fpk > 0, tpk / np.maximum(tpk + fpk, 1), 1.0)
            r_at[c] = tpk / n_gt[c]
    present = n_gt > 0
    if present.any():
        f1 = 2 * p_at * r_at / np.maximum(p_at + r_at, 1e-16)
        best = int(f1[present].mean(0).argmax())
    else:
        best = 0
    return DetectionMetrics(names=list(names), n_images=len(stats), n_gt=n_gt, precision=p_at[:, best],
                            recall=r_at[:, best], ap=ap, conf_best_f1=float(thresholds[best]),
                            pr_curves=curves)

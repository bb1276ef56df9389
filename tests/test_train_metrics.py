"""Our mAP against pycocotools' COCOeval on the same detections (AP50 and AP50:95, 101-point)."""

import contextlib
import io

import numpy as np
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from applepheno.train.metrics import coco_ap, compute_metrics, match_image

NAMES = ["fruit", "graft", "trunk"]


def synthetic_predictions(seed: int, n_images: int = 12):
    """Ground truth boxes and detections of varying quality: jittered hits, duplicates, misses, false alarms."""
    rng = np.random.default_rng(seed)
    stats = []
    for _ in range(n_images):
        m = int(rng.integers(1, 9))
        xy = rng.uniform(0, 500, (m, 2))
        wh = rng.uniform(15, 120, (m, 2))
        gt = np.concatenate([rng.integers(0, len(NAMES), (m, 1)), xy, xy + wh], 1)
        dets = []
        for g in gt:
            if rng.random() < 0.15:
                continue  # missed
            for _ in range(1 + int(rng.random() < 0.2)):  # sometimes a duplicate
                w, h = g[3] - g[1], g[4] - g[2]
                jitter = rng.normal(0, 0.12, 4) * [w, h, w, h]
                cls = g[0] if rng.random() > 0.1 else (g[0] + 1) % len(NAMES)
                dets.append([*(g[1:] + jitter), rng.uniform(0.05, 1.0), cls])
        for _ in range(int(rng.integers(0, 6))):  # false alarms
            p = rng.uniform(0, 500, 2)
            dets.append([*p, *(p + rng.uniform(10, 80, 2)), rng.uniform(0.0, 0.7), rng.integers(0, len(NAMES))])
        det = np.array(dets, float).reshape(-1, 6)
        det[:, 2:4] = np.maximum(det[:, 2:4], det[:, 0:2] + 1)
        stats.append((det, gt))
    return stats


def cocoeval_ap(stats) -> tuple[float, float]:
    images, anns, results = [], [], []
    for img_id, (det, gt) in enumerate(stats, 1):
        images.append({"id": img_id, "width": 640, "height": 640})
        for g in gt:
            w, h = g[3] - g[1], g[4] - g[2]
            anns.append({"id": len(anns) + 1, "image_id": img_id, "category_id": int(g[0]) + 1,
                         "bbox": [g[1], g[2], w, h], "area": w * h, "iscrowd": 0})
        for d in det:
            results.append({"image_id": img_id, "category_id": int(d[5]) + 1,
                            "bbox": [d[0], d[1], d[2] - d[0], d[3] - d[1]], "score": float(d[4])})
    gt_coco = COCO()
    gt_coco.dataset = {"images": images, "annotations": anns,
                       "categories": [{"id": i + 1, "name": n} for i, n in enumerate(NAMES)]}
    with contextlib.redirect_stdout(io.StringIO()):
        gt_coco.createIndex()
        dt_coco = gt_coco.loadRes(results)
        ev = COCOeval(gt_coco, dt_coco, iouType="bbox")
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    return float(ev.stats[1]), float(ev.stats[0])  # AP@0.5, AP@0.5:0.95 (area all, 100 dets)


def test_map_matches_pycocotools_within_half_a_point():
    for seed in (0, 1, 2):
        stats = synthetic_predictions(seed)
        assert max(len(d) for d, _ in stats) < 100  # COCOeval keeps 100 detections per image
        ours = compute_metrics(stats, NAMES)
        ref50, ref = cocoeval_ap(stats)
        assert 0.2 < ref50 < 0.95  # a case with something to get wrong
        assert abs(ours.map50 - ref50) < 0.005, (seed, ours.map50, ref50)
        assert abs(ours.map - ref) < 0.005, (seed, ours.map, ref)


def test_greedy_matching_by_score_and_iou():
    gt = np.array([[0, 0, 0, 10, 10], [0, 20, 0, 30, 10]], float)
    det = np.array([[0, 0, 10, 10, 0.5, 0],  # exact hit on gt 0
                    [1, 0, 11, 10, 0.9, 0],  # higher score: takes gt 0 first where IoU 0.82 suffices
                    [20, 0, 30, 10, 0.3, 1]],  # right place, wrong class
                   float)
    correct = match_image(det, gt, np.array([0.5, 0.9]))
    # at IoU 0.5 the 0.9-score box wins gt 0 and the exact box is a duplicate; at 0.9 only the exact box fits
    assert correct.tolist() == [[False, True], [True, False], [False, False]]


def test_ap_of_a_perfect_and_of_a_half_detector():
    assert coco_ap(np.array([True, True]), np.array([0.9, 0.8]), 2)[0] == 1.0
    # one hit at the top, then a false alarm: recall 0.5 at precision 1, never more
    ap, _, _ = coco_ap(np.array([True, False]), np.array([0.9, 0.8]), 2)
    assert abs(ap - 51 / 101) < 1e-9

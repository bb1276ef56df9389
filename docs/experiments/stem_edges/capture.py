"""Record, per pair, what the stem-edge reading sees: the virtual main image (colour and grey), the target's
objects, the camera and the options, with the pair's result and truth. Pickled for studies that need no
detector (px_study.py).

    python docs/experiments/stem_edges/capture.py PAIRS OUT.pkl [--backend ncnn]
"""

from __future__ import annotations

import argparse
import json
import pickle
import sys

import cv2

from applepheno.bench.ab_options import REPO, CachedDetector
from applepheno.device import pipeline
from applepheno.device.capture.pair import find_pairs
from applepheno.device.detect.detector import load_detector


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("pairs")
    p.add_argument("out")
    p.add_argument("--backend", default="ncnn")
    a = p.parse_args()
    det = CachedDetector(load_detector(REPO / "models" / "yolov5s-apple.yaml", backend=a.backend))
    seen = {}
    real = pipeline.read_stem_edges

    def spy(vp, objects, main_cam, opts):
        gray = cv2.cvtColor(vp.main, cv2.COLOR_BGR2GRAY) if vp.main.ndim == 3 else vp.main
        seen["call"] = dict(gray=gray, colour=vp.main, objects=objects, main_cam=main_cam, opts=opts, camera=vp.camera)
        return real(vp, objects, main_cam, opts)

    pipeline.read_stem_edges = spy
    records = []
    for k, pair in enumerate(find_pairs(a.pairs)):
        seen.clear()
        d = pipeline.run_pair(pair, det).as_dict()
        truth = json.loads((pair / "truth.json").read_text())
        rec = dict(name=pair.name, result=d, truth=truth, **seen.get("call", {}))
        records.append(rec)
        print(f"capture {k + 1} {pair.name}", file=sys.stderr)
    with open(a.out, "wb") as f:
        pickle.dump(records, f)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

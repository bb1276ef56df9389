"""A detector that returns the simulator's true boxes: for testing matching and measuring alone.

It is the one place in device/ that reads truth.json, and only because a test or an accuracy study asks
for it by name; `applepheno measure` never uses it.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from applepheno.device.detect.detector import Detection

NAMES = ["fruit", "graft", "trunk", "whole_tree"]


class OracleDetector:
    """Returns truth boxes of one pair, scaled to whatever image the pipeline hands it."""

    def __init__(self, truth_path: str | Path, all_trees: bool = True, jitter_px: float = 0.0, seed: int = 0):
        truth = json.loads(Path(truth_path).read_text())
        self.main_width_px = truth["camera"]["main"]["width_px"]
        self.labels = [lab for lab in truth["labels"] if all_trees or lab.get("tree") == truth["target_tree"]]
        self.jitter_px = jitter_px
        self.rng = np.random.default_rng(seed)

    def __call__(self, image_bgr: np.ndarray) -> list[Detection]:
        s = image_bgr.shape[1] / self.main_width_px
        out = []
        for lab in self.labels:
            box = (np.asarray(lab["box_px"], float) + 0.5) * s - 0.5
            if self.jitter_px:
                box = box + self.rng.normal(0.0, self.jitter_px, 4)
            out.append(Detection(int(lab["cls"]), NAMES[int(lab["cls"])], 0.99, tuple(float(v) for v in box)))
        return out

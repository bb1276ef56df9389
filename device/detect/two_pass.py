"""Two passes instead of one large one: the whole view small for the tree, the canopy at full detector scale.

A single 1280x960 pass spends most of its work on sky, ground and the neighbours. The whole-tree box is large
and a 640x480 view serves it (a model trained on 640 px views of the photo finds it best there). Fruit, graft
and trunk sections are small and want the 1280 px scale, but only inside the target's canopy. So:

1. the whole photo letterboxed to `view_hw` gives the classes of `view_classes` (the whole tree);
2. the photo at `fine_long_px` on its long side is cut into windows over the best whole-tree box (with
   `margin` of its size around it, the whole frame when no tree is found or `region` is "frame"), each
   window run at its own size, and gives every other class; windows overlap by `overlap_px` (at the fine
   scale), more than the largest fruit, so no fruit is only ever seen cut, and their boxes go through one
   class-wise NMS.

`last_inputs` lists the network inputs of the last call, from which bench/two_pass.py counts its cost. The
settings travel in the model's sidecar under `two_pass:` and are read by `TwoPassSettings.from_sidecar`. Measured
in docs/experiments.md ("Two passes"): on default-look trees the crown fills most of the frame, so the canopy
windows save little and lose fruit at the crown's edge; `region: frame` keeps one pass's fine detections.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

from applepheno.device.detect.detector import Detection, Detector
from applepheno.device.detect.nms import batched_nms


@dataclass(frozen=True)
class TwoPassSettings:
    view_hw: tuple[int, int] = (640, 480)  # (long, short) of the whole-view input; turned for a landscape photo
    view_classes: tuple[str, ...] = ("whole_tree",)
    fine_long_px: int = 1280  # the long side the photo has at the scale the fine windows are cut
    window_px: int = 640  # the longest window side at that scale (a multiple of 32); a larger region is tiled
    overlap_px: int = 96  # between neighbouring windows, at the fine scale
    # around the whole-tree box, as a share of its width and height. Chosen on the first 12 default-look val
    # images, counting fruit inside the labelled tree (runs/twopass_try.py): 0.05 lost 2.1 points of fruit AP
    # against one 1280 pass (fruit at the crown's edge, outside the view pass's box), 0.10 lost 0.5
    margin: float = 0.10
    drop_cut: bool = True  # leave out boxes cut at an edge shared with another window (see __call__)
    # "tree": windows over the view's best whole-tree box (the cost follows the canopy, but a misplaced box
    # loses the crown's parts); "frame": over the whole photo (with window_px >= fine_long_px, one fine pass)
    region: str = "tree"

    @classmethod
    def from_sidecar(cls, meta: dict | None) -> TwoPassSettings | None:
        if not meta:
            return None
        unknown = sorted(set(meta) - set(cls.__dataclass_fields__))
        if unknown:
            raise TypeError(f"unknown key(s) {', '.join(unknown)}")
        known = dict(meta)
        if known.get("region", "tree") not in ("tree", "frame"):
            raise TypeError(f"region {known['region']!r}: tree or frame")
        for key in ("view_hw", "view_classes"):
            if key in known:
                known[key] = tuple(known[key])
        return cls(**known)

    def as_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}


def _spans(lo: float, hi: float, size: int, overlap: int, limit: int) -> list[tuple[int, int]]:
    """Windows of at most `size` px covering [lo, hi) inside [0, limit), overlapping by `overlap`, evenly laid."""
    lo, hi = max(0, int(math.floor(lo))), min(limit, int(math.ceil(hi)))
    length = hi - lo
    if length <= size:
        return [(lo, hi)]
    n = math.ceil((length - overlap) / (size - overlap))
    step = (length - size) / (n - 1)
    return [(lo + round(k * step), lo + round(k * step) + size) for k in range(n)]


def _cut_at_inner_edge(box: tuple[float, float, float, float], window_wh: tuple[int, int],
                       inner: tuple[bool, bool, bool, bool], overlap_px: int, touch_px: float = 2.0) -> bool:
    x1, y1, x2, y2 = box
    w, h = window_wh
    small_x, small_y = x2 - x1 < overlap_px, y2 - y1 < overlap_px
    return bool((inner[0] and x1 <= touch_px and small_x) or (inner[2] and x2 >= w - touch_px and small_x)
                or (inner[1] and y1 <= touch_px and small_y) or (inner[3] and y2 >= h - touch_px and small_y))


def _to_stride(a: int, c: int, limit: int, stride: int = 32) -> tuple[int, int]:
    """The span widened to a multiple of the network's stride (centred, kept inside the image), so that the
    window runs at exactly the fine scale, without a resize."""
    size = min(int(math.ceil((c - a) / stride) * stride), limit // stride * stride)
    a = int(np.clip(round((a + c - size) / 2), 0, limit - size))
    return a, a + size


def windows(region_px: tuple[float, float, float, float], image_wh: tuple[int, int], s: TwoPassSettings
            ) -> list[tuple[int, int, int, int]]:
    """The fine-scale windows (x1, y1, x2, y2, in fine-scale px, sides multiples of 32) over a region of the
    fine-scale image."""
    x1, y1, x2, y2 = region_px
    w, h = image_wh
    rows = [_to_stride(b, d, h) for b, d in _spans(y1, y2, s.window_px, s.overlap_px, h)]
    cols = [_to_stride(a, c, w) for a, c in _spans(x1, x2, s.window_px, s.overlap_px, w)]
    return [(a, b, c, d) for (b, d) in rows for (a, c) in cols]


class TwoPassDetector:
    """Wraps a backend's detector; calls like one, returns boxes in original-image px."""

    def __init__(self, base: Detector, settings: TwoPassSettings):
        if not base.free_input_shape:
            raise ValueError(f"{base.backend}: this model takes one input shape only; the two passes need any")
        self.base, self.settings = base, settings
        self.spec = base.spec
        self.last_inputs: list[tuple[int, int]] = []  # the network inputs (h, w) of the last call

    # the one-pass detector's settings (backend, thresholds, NMS, trunk stacks) are the wrapped one's
    def __getattr__(self, name: str):
        return getattr(self.__dict__["base"], name)

    def __setattr__(self, name: str, value) -> None:
        if name in ("base", "settings", "spec", "last_inputs"):
            object.__setattr__(self, name, value)
        else:
            setattr(self.base, name, value)

    def __call__(self, image_bgr: np.ndarray) -> list[Detection]:
        import cv2

        s, base = self.settings, self.base
        h, w = image_bgr.shape[:2]
        long_, short = s.view_hw
        view_hw = (long_, short) if h >= w else (short, long_)
        scale = s.fine_long_px / max(h, w)  # fine px per original px
        fine = image_bgr if scale == 1 else cv2.resize(image_bgr, (round(w * scale), round(h * scale)),
                                                       interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)
        # The view is cut from the fine image when that is smaller than the photo: one resize of a 12 MP
        # virtual photo (~30 ms on 2 cores) instead of two; its boxes come back in the photo's px.
        if scale < 1:
            view = [replace(d, box=tuple(v / scale for v in d.box))  # as the windows' boxes are mapped
                    for d in base.detect(fine, view_hw) if d.name in s.view_classes]
        else:
            view = [d for d in base.detect(image_bgr, view_hw) if d.name in s.view_classes]
        self.last_inputs = [view_hw]
        trees = [d for d in view if d.name == "whole_tree"]
        # padded, centred, to the network's stride as a letterbox pads it: a side of 955 px is read whole
        ph, pw = (int(math.ceil(v / 32.0) * 32) for v in fine.shape[:2])
        oy, ox = (ph - fine.shape[0]) // 2, (pw - fine.shape[1]) // 2
        if (ph, pw) != fine.shape[:2]:
            fine = cv2.copyMakeBorder(fine, oy, ph - fine.shape[0] - oy, ox, pw - fine.shape[1] - ox,
                                      cv2.BORDER_CONSTANT, value=self.spec.pad_color)
        fh, fw = fine.shape[:2]
        if trees and s.region == "tree":
            x1, y1, x2, y2 = (v * scale for v in max(trees, key=lambda d: d.score).box)
            mx, my = s.margin * (x2 - x1), s.margin * (y2 - y1)
            region = (x1 - mx + ox, y1 - my + oy, x2 + mx + ox, y2 + my + oy)
        else:
            region = (0, 0, fw, fh)
        boxes, scores, classes = [], [], []
        for a, b, c, d in windows(region, (fw, fh), s):
            hw = (d - b, c - a)
            self.last_inputs.append(hw)
            # edges shared with another window: a box cut there and smaller than the overlap is whole in the
            # neighbour, so the cut copy (a false positive at a loose IoU) is left out
            inner = (a > 0, b > 0, c < fw, d < fh)
            for det in base.detect(fine[b:d, a:c], hw):
                if det.name in s.view_classes:
                    continue
                bx1, by1, bx2, by2 = det.box
                if s.drop_cut and _cut_at_inner_edge(det.box, (c - a, d - b), inner, s.overlap_px):
                    continue
                ax, by = a - ox, b - oy
                boxes.append(((bx1 + ax) / scale, (by1 + by) / scale, (bx2 + ax) / scale, (by2 + by) / scale))
                scores.append(det.score)
                classes.append(det.cls)
        if not boxes:
            return view
        xyxy, score, cls = np.asarray(boxes), np.asarray(scores), np.asarray(classes)
        keep = batched_nms(xyxy, score, cls, base.iou_thres)
        names = self.spec.names
        fine_dets = [Detection(int(cls[i]), names[int(cls[i])], float(score[i]), tuple(float(v) for v in xyxy[i]))
                     for i in keep]
        return view + fine_dets


def mark_sidecar(sidecar: str | Path, settings: TwoPassSettings | None = None) -> Path:
    """Add (or replace) the `two_pass:` settings of an exported model's sidecar, written whole."""
    import yaml

    sidecar = Path(sidecar)
    meta = yaml.safe_load(sidecar.read_text())
    meta["two_pass"] = (settings or TwoPassSettings()).as_dict()
    tmp = sidecar.with_name(f".{sidecar.name}.tmp")
    tmp.write_text(yaml.safe_dump(meta, sort_keys=False, default_flow_style=None, width=120))
    tmp.replace(sidecar)
    return sidecar

"""A YOLOv5s with random but *lively* weights, for export tests and benchmarks before a trained model exists.

Freshly initialised weights make every activation tiny and the heads bias-dominated, so a parity check on
them proves little and nothing is ever detected. Here the BatchNorm statistics are calibrated on real
images (as training would leave them: each channel normalised), the head convolutions are rescaled to
anchor-sized boxes and decisive objectness/class logits, and the objectness bias is set so that in a
typical image about `fire_fraction` of the anchors have objectness above 0.5: the network then "detects"
a handful of boxes, and fp16 errors have something to move. Such a random network is less well
conditioned than a trained one: on inputs that drive its logits beyond ~20, plain fp32 (torch fp32
against fp64) already differs by more than 1e-4.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import torch

from applepheno.device.detect.letterbox import letterbox

CLASS_NAMES = ["fruit", "graft", "trunk", "whole_tree"]
SHARED_APPLES = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "apples" / "images"


def calibration_batch(imgsz: int = 320, n: int = 8, images: list[Path] | None = None) -> torch.Tensor:
    """n letterboxed RGB images as a (n, 3, imgsz, imgsz) float tensor in [0, 1]."""
    paths = images or sorted(SHARED_APPLES.glob("*.jpg"))[:n]
    rng = np.random.default_rng(0)
    out = []
    for p in paths[:n]:
        img = cv2.imread(str(p))
        if img is None:  # no shared photos here: textured noise still calibrates the statistics
            img = (rng.random((imgsz, imgsz, 3)) * 255).astype(np.uint8)
        box, _ = letterbox(img, (imgsz, imgsz))
        out.append(torch.from_numpy(np.ascontiguousarray(box[:, :, ::-1].transpose(2, 0, 1))).float() / 255)
    while len(out) < n:
        out.append(torch.from_numpy(rng.random((3, imgsz, imgsz), dtype=np.float32)))
    return torch.stack(out)


@torch.no_grad()
def lively_model(seed: int = 0, imgsz: int = 320, fire_fraction: float = 0.002, names: list[str] | None = None,
                 variant: str | None = None):
    """A train.model.Model (fp32, eval) with calibrated statistics; see the module docstring."""
    from applepheno.train.model import Model

    torch.manual_seed(seed)
    model = Model(names=names or CLASS_NAMES, variant=variant, verbose=False)
    x = calibration_batch(imgsz)
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.reset_running_stats()
            m.momentum = None  # cumulative average over the calibration pass
            m.weight.uniform_(0.4, 0.8)
            m.bias.normal_(0, 0.2)
    model.train()
    model(x)
    model.eval()
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            # a near-constant channel normalised to unit variance amplifies rounding noise a thousandfold;
            # trained networks do not have such channels, so floor each variance at a tenth of the mean
            m.running_var.clamp_(min=0.1 * float(m.running_var.mean()))
    det = model.detect
    raw = model(x)
    no = det.nc + 5
    # target logit spread per field: x, y moderate; w, h small (anchor-sized boxes); obj, classes decisive
    target = torch.tensor([1.0, 1.0, 0.5, 0.5, 2.0] + [2.0] * det.nc).repeat(det.na)
    for conv, r in zip(det.m, raw):
        flat = r.transpose(0, 1).reshape(r.shape[1], -1)
        gain = target / flat.std(1).clamp_min(1e-6)
        conv.weight.mul_(gain.view(-1, 1, 1, 1))
        conv.bias.copy_((conv.bias - flat.mean(1)) * gain)
    raw = model(x)
    obj = torch.cat([r.view(r.shape[0], det.na, no, -1)[:, :, 4].reshape(r.shape[0], -1) for r in raw], 1)
    shift = torch.quantile(obj, 1 - fire_fraction, dim=1).median()  # per image, so every image fires a few
    for conv in det.m:
        conv.bias.view(det.na, no)[:, 4] -= shift
    return model

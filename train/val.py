"""Validation: run a model over a split, decode, NMS, and score with train.metrics.

Boxes are compared in the letterboxed network-input frame; letterboxing is a uniform scale and shift, so
IoUs (and hence AP) are the same as in original-image pixels.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from applepheno.device.detect.trunk_stack import TrunkStackSettings, retile_trunks
from applepheno.errors import UserError
from applepheno.train.boxes import xywh_to_xyxy
from applepheno.train.data import YoloDataset, batch_to_float, collate, input_shape, load_data_config
from applepheno.train.metrics import DetectionMetrics, compute_metrics
from applepheno.train.model import Model, load_checkpoint, unwrap
from applepheno.train.postprocess import decode, non_max_suppression


@dataclass(frozen=True)
class NmsSettings:
    conf_thres: float = 0.001  # validation keeps low-confidence boxes so the P-R curve reaches high recall
    iou_thres: float = 0.6
    max_det: int = 300
    multi_label: bool = True
    trunk_stack: TrunkStackSettings | None = TrunkStackSettings()  # None: the detector's raw trunk boxes

    def describe(self) -> str:
        text = (f"NMS: conf>{self.conf_thres:g}, IoU {self.iou_thres:g}, class-wise, max_det {self.max_det}, "
                f"{'multi' if self.multi_label else 'single'}-label; score = obj * cls")
        return text + (f"; {self.trunk_stack.describe()}" if self.trunk_stack else "; raw trunk boxes")


def apply_trunk_stack(det: np.ndarray, names: list[str], settings: TrunkStackSettings | None) -> np.ndarray:
    """(n, 6) detections with the trunk stacks re-tiled (device/detect/trunk_stack.py), if the model has a trunk."""
    if settings is None or "trunk" not in names or not len(det):
        return det
    graft = names.index("graft") if "graft" in names else None
    boxes, scores, classes = retile_trunks(det[:, :4], det[:, 4], det[:, 5], names.index("trunk"), settings, graft)
    return np.concatenate((boxes, scores[:, None], classes[:, None]), 1)


@torch.no_grad()
def predictions(net: Model, loader: torch.utils.data.DataLoader, device: torch.device,
                nms: NmsSettings = NmsSettings(), progress: bool = False):
    """Per batch: the raw head maps, the targets, and per image (detections, labels) as float64 arrays in
    input px; detections x1 y1 x2 y2 score cls, labels cls x1 y1 x2 y2."""
    ds = loader.dataset
    partly = isinstance(ds, YoloDataset) and not ds.labelled.all()
    for imgs, targets, paths in tqdm(loader, desc="val", disable=not progress, leave=False):
        labelled = ds.labelled_mask(paths).numpy() if partly else None
        x = batch_to_float(imgs, device)
        targets = targets.to(device)
        raw = net(x)
        dets = non_max_suppression(decode(raw, net.anchors_px, net.stride), nms.conf_thres, nms.iou_thres,
                                   multi_label=nms.multi_label, max_det=nms.max_det)
        h, w = x.shape[-2:]
        scale = torch.tensor([w, h, w, h], device=device, dtype=torch.float32)
        pairs = []
        for k, det in enumerate(dets):
            t = targets[targets[:, 0] == k]
            gt = torch.cat((t[:, 1:2], xywh_to_xyxy(t[:, 2:6] * scale)), 1)
            det = apply_trunk_stack(det.cpu().numpy().astype(np.float64), net.names, nms.trunk_stack)
            if labelled is not None:  # a class this image's labels do not cover can be neither hit nor miss
                det = det[labelled[k][det[:, 5].astype(int)]]
            pairs.append((det, gt.cpu().numpy().astype(np.float64)))
        yield raw, targets, pairs


@torch.no_grad()
def evaluate(model: torch.nn.Module, loader: torch.utils.data.DataLoader, device: torch.device,
             nms: NmsSettings = NmsSettings(), loss_fn=None, progress: bool = False,
             ) -> tuple[DetectionMetrics, np.ndarray]:
    """Metrics and the mean (box, obj, cls) loss over the loader (zeros without loss_fn)."""
    net: Model = unwrap(model)
    was_training = net.training
    net.eval()
    stats, loss_sum, n_batches = [], torch.zeros(3, device=device), 0
    for raw, targets, pairs in predictions(net, loader, device, nms, progress):
        if loss_fn is not None:
            loss_sum += loss_fn([r.float() for r in raw], targets)[1]
            n_batches += 1
        stats += pairs
    net.train(was_training)
    losses = (loss_sum / max(n_batches, 1)).cpu().numpy()
    return compute_metrics(stats, net.names), losses


def format_metrics(m: DetectionMetrics, nms: NmsSettings | None = None) -> str:
    lines = [f"{'class':<12}{'images':>8}{'labels':>8}{'P':>8}{'R':>8}{'AP50':>8}{'AP50-95':>9}"]
    present = m.present
    lines.append(f"{'all':<12}{m.n_images:>8}{int(m.n_gt.sum()):>8}{m.mp:>8.3f}{m.mr:>8.3f}"
                 f"{m.map50:>8.3f}{m.map:>9.3f}")
    for c, name in enumerate(m.names):
        if present[c]:
            lines.append(f"{name:<12}{'':>8}{int(m.n_gt[c]):>8}{m.precision[c]:>8.3f}{m.recall[c]:>8.3f}"
                         f"{m.ap[c, 0]:>8.3f}{np.mean(m.ap[c]):>9.3f}")
        else:
            lines.append(f"{name:<12}{'':>8}{0:>8}  (no labels in this split)")
    lines.append(f"P/R at conf {m.conf_best_f1:.3f} (best mean F1); AP: COCO 101-point interpolation, "
                 "mAP over classes with labels")
    if nms:
        lines.append(nms.describe())
    return "\n".join(lines)


def make_loader(files: list[Path], nc: int, imgsz: int, batch: int, workers: int = 0,
                cache: bool = False, shape: tuple[int, int] | None = None,
                partial: dict[Path, list[int]] | None = None) -> torch.utils.data.DataLoader:
    ds = YoloDataset(files, nc, imgsz, augment=False, cache=cache, shape=shape, partial=partial)
    return torch.utils.data.DataLoader(ds, batch_size=batch, shuffle=False, num_workers=workers,
                                       collate_fn=collate, persistent_workers=False)


def run_val(weights: str | Path, data: str | Path, imgsz: int | None = None, batch: int = 8,
            nms: NmsSettings = NmsSettings(), device: str = "cpu", split: str = "val",
            workers: int = 0, rect: bool | None = None) -> DetectionMetrics:
    """Metrics of a checkpoint on a split. imgsz None: the model's own input; rect None: non-square as the
    model's input is (a 640 px fine-tune is scored on 1280 px photos with imgsz=1280, rect=True)."""
    model = load_checkpoint(weights, device)
    cfg = load_data_config(data)
    if cfg.nc > model.nc:
        raise UserError(f"{cfg.yaml_path}: {cfg.nc} classes but {weights} was trained for {model.nc}")
    if cfg.names != model.names[:cfg.nc]:
        print(f"warning: dataset names {cfg.names} differ from the model's {model.names}; using class ids")
    files = getattr(cfg, split)
    if imgsz is None:  # the input the model was validated at in training
        imgsz, shape = max(model.input_hw), model.input_hw
    else:
        rect = model.input_hw[0] != model.input_hw[1] if rect is None else rect
        shape = input_shape(imgsz, rect, files[0] if files else None)
    loader = make_loader(files, cfg.nc, imgsz, batch, workers, shape=shape, partial=cfg.partial)
    metrics, _ = evaluate(model, loader, torch.device(device), nms, progress=True)
    return metrics

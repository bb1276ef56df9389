"""YOLOv5 (v6.0+ layout) built from a model YAML, plus the checkpoint format.

`Model.forward(x)` always returns the three raw head maps, in training, evaluation and export alike:
a list of tensors (B, na*(5+nc), H/s, W/s) for s = 8, 16, 32, with NO sigmoid and NO grid decode;
channel `a*(5+nc)+k` is field k (x, y, w, h, obj, cls0..) of anchor a. This is the `raw_conv` layout of
docs/INTERFACES.md, so the exporter can trace the module as it is. Decoding lives in
`applepheno.train.postprocess.decode` (the formula of INTERFACES.md).

Checkpoint format (a dict saved with torch.save):
    model_yaml     dict: the resolved model YAML (nc, depth/width multiples of the variant, anchors, layers)
    state_dict     the model's weights: fp32 while training; fp16 (and the EMA weights) in a shipped file
    names          list[str] class names, index = class id
    imgsz          int, the training input's long side in px
    input_hw       [height, width] of the training and validation input (absent in old files: imgsz square)
    epoch          int, the last completed epoch (0-based); -1 in a checkpoint saved before any epoch
    best_fitness   float, best 0.1*mAP@0.5 + 0.9*mAP@0.5:0.95 so far
    optimizer      the SGD state_dict while training; None in a shipped file
    ema            {"state_dict": fp32 EMA weights, "updates": int} while training; None in a shipped file
    train_args     dict of the training configuration (TrainConfig fields and the hyperparameters)
`load_checkpoint` builds the model from `model_yaml` and loads the EMA weights if present (those are the
ones validated and shipped), otherwise `state_dict`; it returns an fp32 model in eval mode.
"""

from __future__ import annotations

import copy
import math
import os
from pathlib import Path

import torch
import torch.nn as nn
import yaml

from applepheno.errors import UserError

DEFAULT_YAML = Path(__file__).with_name("yolov5s.yaml")


# ---------------------------------------------------------------------------------------------- blocks
def autopad(k: int, p: int | None = None) -> int:
    return k // 2 if p is None else p


class Conv(nn.Module):
    """Conv2d -> BatchNorm -> SiLU, the YOLOv5 unit."""

    def __init__(self, c1: int, c2: int, k: int = 1, s: int = 1, p: int | None = None, g: int = 1):
        super().__init__()
        self.conv = nn.Conv2d(c1, c2, k, s, autopad(k, p), groups=g, bias=False)
        self.bn = nn.BatchNorm2d(c2, eps=1e-3, momentum=0.03)  # YOLOv5's BN settings
        self.act = nn.SiLU()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.bn(self.conv(x)))


class Bottleneck(nn.Module):
    def __init__(self, c1: int, c2: int, shortcut: bool = True, e: float = 0.5):
        super().__init__()
        c_ = int(c2 * e)
        self.cv1 = Conv(c1, c_, 1, 1)
        self.cv2 = Conv(c_, c2, 3, 1)
        self.add = shortcut and c1 == c2

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.cv2(self.cv1(x))
        return x + y if self.add else y


class C3(nn.Module):
    """CSP bottleneck with 3 convolutions: two 1x1 branches, n bottlenecks on one, 1x1 fuse."""

    def __init__(self, c1: int, c2: int, n: int = 1, shortcut: bool = True, e: float = 0.5):
        super().__init__()
        c_ = int(c2 * e)
        self.cv1 = Conv(c1, c_, 1, 1)
        self.cv2 = Conv(c1, c_, 1, 1)
        self.cv3 = Conv(2 * c_, c2, 1)
        self.m = nn.Sequential(*(Bottleneck(c_, c_, shortcut, e=1.0) for _ in range(n)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.cv3(torch.cat((self.m(self.cv1(x)), self.cv2(x)), 1))


class SPPF(nn.Module):
    """Spatial pyramid pooling, fast: three chained 5x5 max-pools equal SPP's 5/9/13 pools."""

    def __init__(self, c1: int, c2: int, k: int = 5):
        super().__init__()
        c_ = c1 // 2
        self.cv1 = Conv(c1, c_, 1, 1)
        self.cv2 = Conv(c_ * 4, c2, 1, 1)
        self.m = nn.MaxPool2d(kernel_size=k, stride=1, padding=k // 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.cv1(x)
        y1 = self.m(x)
        y2 = self.m(y1)
        return self.cv2(torch.cat((x, y1, y2, self.m(y2)), 1))


class Concat(nn.Module):
    def __init__(self, dim: int = 1):
        super().__init__()
        self.d = dim

    def forward(self, x: list[torch.Tensor]) -> torch.Tensor:
        return torch.cat(x, self.d)


class Upsample(nn.Upsample):
    def __init__(self, scale: int = 2):
        super().__init__(scale_factor=scale, mode="nearest")


class Detect(nn.Module):
    """Three 1x1 convolutions, one per level, producing raw logits in the `raw_conv` layout."""

    def __init__(self, nc: int, anchors: list[list[float]], ch: tuple[int, ...]):
        super().__init__()
        self.nc = nc
        self.no = nc + 5  # outputs per anchor
        self.nl = len(anchors)
        self.na = len(anchors[0]) // 2
        self.m = nn.ModuleList(nn.Conv2d(c, self.no * self.na, 1) for c in ch)

    def forward(self, x: list[torch.Tensor]) -> list[torch.Tensor]:
        return [self.m[i](x[i]) for i in range(self.nl)]


BLOCKS = {"Conv": Conv, "C3": C3, "SPPF": SPPF, "Concat": Concat, "Upsample": Upsample, "Detect": Detect}


def make_divisible(x: float, divisor: int = 8) -> int:
    return int(math.ceil(x / divisor) * divisor)


# ---------------------------------------------------------------------------------------------- model
def resolve_yaml(cfg: dict | str | Path | None = None, nc: int | None = None,
                 variant: str | None = None) -> dict:
    """Load the model YAML and apply the class count and the n/s/m/l/x scale; the result rebuilds exactly."""
    if cfg is None or isinstance(cfg, (str, Path)):
        with open(cfg or DEFAULT_YAML) as f:
            cfg = yaml.safe_load(f)
    cfg = copy.deepcopy(cfg)
    if variant:
        scales = cfg.get("scales", {})
        if variant not in scales:
            raise ValueError(f"unknown variant {variant!r}; the YAML has {sorted(scales)}")
        cfg["depth_multiple"], cfg["width_multiple"] = scales[variant]
        cfg["variant"] = variant
    if nc is not None:
        cfg["nc"] = int(nc)
    return cfg


def scale_anchors(cfg: dict, factor: float) -> dict:
    """The model YAML with every anchor times `factor`, in whole px. A model fine-tuned at a larger input than
    its init was trained at (1280 from 960: 4/3) keeps each object's anchor ratio, and so stays clear of the
    (2 sigmoid)^2 <= 4x-anchor cap on its box size."""
    if factor <= 0:
        raise UserError(f"anchor scale {factor}: must be positive")
    cfg = copy.deepcopy(cfg)
    cfg["anchors"] = [[round(a * factor) for a in row] for row in cfg["anchors"]]
    return cfg


def build_layers(cfg: dict, ch_in: int = 3) -> tuple[nn.Sequential, list[int]]:
    """Turn the [from, repeats, module, args] rows into modules; returns them and the outputs to keep."""
    gd, gw, nc, anchors = cfg["depth_multiple"], cfg["width_multiple"], cfg["nc"], cfg["anchors"]
    layers, save, ch = [], [], [ch_in]
    for i, (f, n, name, args) in enumerate(cfg["backbone"] + cfg["head"]):
        block = BLOCKS[name]
        n = max(round(n * gd), 1) if n > 1 else n
        args = [{"nc": nc, "anchors": anchors}.get(a, a) if isinstance(a, str) else a for a in args]
        if block in (Conv, C3, SPPF):
            c1, c2 = ch[f], make_divisible(args[0] * gw)
            args = [c1, c2, *args[1:]]
            if block is C3:
                args.insert(2, n)  # C3(c1, c2, n, shortcut)
                n = 1
        elif block is Concat:
            c2 = sum(ch[x] for x in f)
        elif block is Detect:
            args.append(tuple(ch[x] for x in f))
            c2 = None
        else:
            c2 = ch[f]
        m = nn.Sequential(*(block(*args) for _ in range(n))) if n > 1 else block(*args)
        m.i, m.f = i, f
        layers.append(m)
        save.extend(x % i for x in ([f] if isinstance(f, int) else f) if x != -1)
        if i == 0:
            ch = []
        ch.append(c2)
    return nn.Sequential(*layers), sorted(set(save))


class Model(nn.Module):
    """YOLOv5 detector. Attributes: names, nc, stride (tensor [8,16,32]), anchors_px (nl x na x 2, px)."""

    export_mode = True  # forward() always returns raw maps; kept so export code may set it harmlessly

    def __init__(self, cfg: dict | str | Path | None = None, nc: int | None = None,
                 variant: str | None = None, names: list[str] | None = None, verbose: bool = True):
        super().__init__()
        if nc is None and names is not None:
            nc = len(names)  # the names decide the class count unless told otherwise
        self.yaml = resolve_yaml(cfg, nc, variant)
        self.nc = int(self.yaml["nc"])
        self.names = list(names) if names is not None else [str(i) for i in range(self.nc)]
        if len(self.names) != self.nc:
            raise ValueError(f"{len(self.names)} names for nc={self.nc}")
        self.model, self.save = build_layers(self.yaml)
        det = self.detect
        anchors = torch.tensor(self.yaml["anchors"], dtype=torch.float32).view(det.nl, det.na, 2)
        self.register_buffer("anchors_px", anchors, persistent=False)
        with torch.no_grad():
            s = 256
            outs = self.forward(torch.zeros(1, 3, s, s))
        self.register_buffer("stride", torch.tensor([s / o.shape[-2] for o in outs]), persistent=False)
        self._init_detect_biases()
        if verbose:
            print(self.info())

    @property
    def detect(self) -> Detect:
        return self.model[-1]

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        y: list[torch.Tensor | None] = []
        for m in self.model:
            if m.f != -1:
                x = y[m.f] if isinstance(m.f, int) else [x if j == -1 else y[j] for j in m.f]
            x = m(x)
            y.append(x if m.i in self.save else None)
        return x

    forward_raw = forward  # the export engineer's name for the same raw-map output

    @property
    def anchors_grid(self) -> torch.Tensor:
        """Anchors in grid units of their own level (what the loss matches against)."""
        return self.anchors_px / self.stride.view(-1, 1, 1)

    def _init_detect_biases(self) -> None:
        # YOLOv5's prior: about 8 objects per 640x640 image spread over the cells of each level, and a
        # class prior of 0.6 split over the classes, so the first steps see sensible objectness/class logits.
        det = self.detect
        for conv, s in zip(det.m, self.stride):
            b = conv.bias.view(det.na, -1)
            b.data[:, 4] += math.log(8 / (640 / float(s)) ** 2)
            b.data[:, 5:5 + det.nc] += math.log(0.6 / (det.nc - 0.99999))  # b is a view: edits conv.bias

    @torch.no_grad()
    def fuse(self) -> Model:
        """Fold every BatchNorm into its convolution (inference/export only; same outputs, fewer ops)."""
        for m in self.modules():
            if isinstance(m, Conv) and isinstance(m.bn, nn.BatchNorm2d):
                m.conv = fuse_conv_bn(m.conv, m.bn)
                m.bn = nn.Identity()
        return self

    def info(self, imgsz: int = 640) -> str:
        n_params = sum(p.numel() for p in self.parameters())
        return (f"YOLOv5{self.yaml.get('variant', '')} nc={self.nc}: {len(self.model)} layers, "
                f"{n_params:,} parameters, {gflops(self, imgsz):.1f} GFLOPs at {imgsz}x{imgsz}")


def gflops(model: nn.Module, imgsz: int = 640) -> float:
    """Forward FLOPs (2 x multiply-accumulates of the convolutions) for one imgsz x imgsz image.

    Counted at 256 px and scaled by area, exact for a fully convolutional net whose sizes divide evenly.
    """
    macs = 0

    def hook(m: nn.Conv2d, _inp, out):
        nonlocal macs
        macs += out.numel() * (m.in_channels // m.groups) * m.kernel_size[0] * m.kernel_size[1]

    hooks = [m.register_forward_hook(hook) for m in model.modules() if isinstance(m, nn.Conv2d)]
    p = next(model.parameters())
    was_training = model.training
    model.eval()
    with torch.no_grad():
        model(torch.zeros(1, 3, 256, 256, device=p.device, dtype=p.dtype))
    model.train(was_training)
    for h in hooks:
        h.remove()
    return 2 * macs * (imgsz / 256) ** 2 / 1e9


def fuse_conv_bn(conv: nn.Conv2d, bn: nn.BatchNorm2d) -> nn.Conv2d:
    """conv then bn (running statistics) as one convolution with bias."""
    fused = nn.Conv2d(conv.in_channels, conv.out_channels, conv.kernel_size, conv.stride, conv.padding,
                      groups=conv.groups, bias=True).to(conv.weight.device)
    scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    fused.weight.copy_(conv.weight * scale.view(-1, 1, 1, 1))
    bias = conv.bias if conv.bias is not None else torch.zeros_like(bn.running_mean)
    fused.bias.copy_(bn.bias + (bias - bn.running_mean) * scale)
    return fused.requires_grad_(False)


def unwrap(model: nn.Module) -> Model:
    """The bare Model inside a DistributedDataParallel wrapper."""
    return model.module if hasattr(model, "module") else model


# ---------------------------------------------------------------------------------------------- checkpoints
def save_checkpoint(ckpt: dict, path: str | Path) -> None:
    """Write atomically: a killed process leaves either the old file or the new one, never half of one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    torch.save(ckpt, tmp)
    os.replace(tmp, path)


def read_checkpoint(path: str | Path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: no such checkpoint")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # a truncated or foreign file
        raise UserError(f"{path}: not a readable checkpoint ({exc.__class__.__name__})") from exc
    if not isinstance(ckpt, dict) or "model_yaml" not in ckpt or "state_dict" not in ckpt:
        raise UserError(f"{path}: not an applepheno checkpoint (no model_yaml/state_dict)")
    return ckpt


def checkpoint_input_hw(ckpt: dict) -> tuple[int, int]:
    """(height, width) a checkpoint dict was trained and validated at; older files: imgsz square."""
    size = int(ckpt.get("imgsz", 640))
    return tuple(int(v) for v in ckpt.get("input_hw") or (size, size))


def load_checkpoint(path: str | Path, device: str | torch.device = "cpu") -> Model:
    """The fp32 model of a checkpoint in eval mode, EMA weights preferred (see the module docstring)."""
    ckpt = read_checkpoint(path)
    model = Model(ckpt["model_yaml"], names=ckpt.get("names"), verbose=False)
    ema = ckpt.get("ema")
    sd = ema["state_dict"] if ema else ckpt["state_dict"]
    model.load_state_dict({k: v.float() for k, v in sd.items()})
    model.imgsz = int(ckpt.get("imgsz", 640))
    model.input_hw = checkpoint_input_hw(ckpt)
    return model.to(device).eval()


def strip_checkpoint(src: str | Path, dst: str | Path | None = None) -> Path:
    """Write the small shipping file: EMA (or model) weights in fp16, no optimizer, no EMA copy."""
    ckpt = read_checkpoint(src)
    ema = ckpt.get("ema")
    sd = ema["state_dict"] if ema else ckpt["state_dict"]
    ckpt["state_dict"] = {k: v.half() if v.is_floating_point() else v for k, v in sd.items()}
    ckpt["optimizer"] = None
    ckpt["ema"] = None
    dst = Path(dst or src)
    save_checkpoint(ckpt, dst)
    return dst

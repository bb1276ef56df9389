"""The training loop: SGD with warm-up and a linear/cosine schedule, EMA, mixed precision, DDP under torchrun.

Mixed precision (--amp auto): fp16 with a gradient scaler on CUDA; bf16 autocast on a CPU with native bf16 (AVX-512
BF16 or AMX), where it trains YOLOv5s about 2.4x faster than fp32 on one core. CPU runs also use channels-last
memory, which oneDNN's convolutions prefer.

Run outputs (save_dir = project/name, default runs/train/exp, numbered exp2, exp3.. when taken):
    weights/last.pt   full checkpoint after every epoch (written atomically; resume from it)
    weights/best.pt   the epoch with the best fitness = 0.1*mAP@0.5 + 0.9*mAP@0.5:0.95 (YOLOv5's rule),
                      stripped to fp16 EMA weights when training ends
    results.csv       one row per epoch, flushed as it is written; AP_0.5/<class> columns per class
    results.png       loss and mAP curves (paper Fig. 11); PR_curve.png per-class P-R of best.pt (Fig. 12)
    val_best.txt      the per-class table of best.pt; args.yaml the full configuration
"""

from __future__ import annotations

import copy
import csv
import math
import os
import random
import sys
import time
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
import torch.nn as nn
import yaml
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DataLoader, DistributedSampler
from tqdm import tqdm

from applepheno.errors import UserError
from applepheno.train.data import (
    YoloDataset,
    batch_to_float,
    collate,
    input_shape,
    load_data_config,
    refuse_held_out,
    seed_worker,
)
from applepheno.train.loss import YoloLoss
from applepheno.train.model import (
    DEFAULT_YAML,
    Model,
    load_checkpoint,
    read_checkpoint,
    resolve_yaml,
    save_checkpoint,
    scale_anchors,
    strip_checkpoint,
    unwrap,
)
from applepheno.train.plots import plot_pr_curves, plot_results
from applepheno.train.val import NmsSettings, evaluate, format_metrics, make_loader

DEFAULT_HYP = Path(__file__).with_name("hyp.paper.yaml")
RESULT_COLUMNS = ["epoch", "train/box_loss", "train/obj_loss", "train/cls_loss", "metrics/precision",
                  "metrics/recall", "metrics/mAP_0.5", "metrics/mAP_0.5:0.95", "val/box_loss", "val/obj_loss",
                  "val/cls_loss", "x/lr0", "x/lr1", "x/lr2", "time_s"]


@dataclass
class TrainConfig:
    data: str = ""  # dataset folder with data.yaml, or the YAML
    epochs: int = 100
    imgsz: int = 640
    rect: bool = False  # non-square input: the images' aspect, long side imgsz (data.input_shape)
    batch: int | None = None  # None: the hyp file's `batch` (Table 1: 4)
    variant: str = "s"  # n, s, m, l, x scale of the model YAML
    model_yaml: str = str(DEFAULT_YAML)
    hyp: str = str(DEFAULT_HYP)
    hyp_set: dict = field(default_factory=dict)  # overrides of hyp keys
    cos_lr: bool = False  # cosine instead of linear lr decay (YOLOv5's default is linear)
    device: str = ""  # "" = CUDA if present else CPU; "cpu"; "0" / "cuda:0"
    workers: int = 2
    threads: int = 0  # torch CPU threads; 0 = torch's default. 1 is faster on a shared, busy CPU
    cache: bool = True  # keep the resized images in RAM
    project: str = "runs/train"
    name: str = "exp"
    exist_ok: bool = False
    seed: int = 0
    val_batch: int = 8
    weights: str = ""  # start from this checkpoint's weights (fine-tuning), not a resume
    anchor_scale: float = 1.0  # every anchor of model_yaml times this (model.scale_anchors)
    amp: str = "auto"  # auto (fp16 on CUDA, bf16 on a bf16-capable CPU), fp16, bf16 or off

    @classmethod
    def from_dict(cls, d: dict) -> TrainConfig:
        known = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in d.items() if k in known})


def config_for_resume(last_pt: str | Path, overrides: dict | None = None) -> TrainConfig:
    """The configuration saved in a last.pt, with the given fields replaced (e.g. device, workers, epochs)."""
    args = dict(read_checkpoint(last_pt).get("train_args") or {})
    args.update({k: v for k, v in (overrides or {}).items() if v is not None})
    return TrainConfig.from_dict(args)


def load_hyp(path: str | Path, overrides: dict | None = None) -> dict:
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: no such hyperparameter file")
    hyp = yaml.safe_load(path.read_text()) or {}
    for k, v in (overrides or {}).items():
        if k not in hyp:
            raise UserError(f"{path}: unknown hyperparameter {k!r} (known: {', '.join(sorted(hyp))})")
        try:
            hyp[k] = type(hyp[k])(v) if not isinstance(hyp[k], bool) else str(v).lower() in ("1", "true", "yes")
        except ValueError:
            raise UserError(f"--hyp-set {k}={v}: expected a {type(hyp[k]).__name__}") from None
    return hyp


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def select_device(spec: str, local_rank: int = -1) -> torch.device:
    spec = (spec or "").lower().strip()
    if spec == "cpu":
        return torch.device("cpu")
    if spec in ("", "cuda") and not torch.cuda.is_available():
        return torch.device("cpu")
    if not torch.cuda.is_available():
        raise UserError(f"--device {spec}: CUDA is not available on this machine")
    if local_rank >= 0:
        return torch.device("cuda", local_rank)
    index = spec.replace("cuda:", "") or "0"
    return torch.device("cuda", int(index))


def increment_dir(path: Path, exist_ok: bool) -> Path:
    if exist_ok or not path.exists():
        return path
    for n in range(2, 10000):
        p = path.with_name(f"{path.name}{n}")
        if not p.exists():
            return p
    raise UserError(f"{path}: too many runs with this name")


class ModelEMA:
    """Exponential moving average of the weights; the ramp keeps early averages from lagging the model."""

    def __init__(self, model: nn.Module, decay: float = 0.9999, tau: float = 2000.0, updates: int = 0):
        self.ema = copy.deepcopy(unwrap(model)).eval()
        self.decay, self.tau, self.updates = decay, tau, updates
        for p in self.ema.parameters():
            p.requires_grad_(False)

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        self.updates += 1
        d = self.decay * (1 - math.exp(-self.updates / self.tau))
        msd = unwrap(model).state_dict()
        for k, v in self.ema.state_dict().items():
            if v.dtype.is_floating_point:
                v.mul_(d).add_(msd[k].detach(), alpha=1 - d)


def make_optimizer(model: nn.Module, hyp: dict, weight_decay: float) -> torch.optim.SGD:
    """Three groups as YOLOv5: biases (no decay, own warm-up lr), weights (decay), BatchNorm weights (none)."""
    biases, weights, bn = [], [], []
    for module in model.modules():
        for name, p in module.named_parameters(recurse=False):
            if name == "bias":
                biases.append(p)
            elif isinstance(module, nn.BatchNorm2d):
                bn.append(p)
            else:
                weights.append(p)
    opt = torch.optim.SGD(biases, lr=hyp["lr0"], momentum=hyp["momentum"], nesterov=True)
    opt.add_param_group({"params": weights, "weight_decay": weight_decay})
    opt.add_param_group({"params": bn, "weight_decay": 0.0})
    for g in opt.param_groups:
        g["initial_lr"] = hyp["lr0"]
    return opt


def lr_lambda(cos_lr: bool, epochs: int, lrf: float):
    if cos_lr:
        return lambda x: ((1 - math.cos(x * math.pi / epochs)) / 2) * (lrf - 1) + 1
    return lambda x: (1 - x / epochs) * (1.0 - lrf) + lrf


def ddp_env() -> tuple[int, int, int]:
    """(rank, local_rank, world_size) as torchrun sets them; (-1, -1, 1) in a plain process."""
    return (int(os.environ.get("RANK", -1)), int(os.environ.get("LOCAL_RANK", -1)),
            int(os.environ.get("WORLD_SIZE", 1)))


def autocast_dtype(spec: str, device: torch.device) -> torch.dtype | None:
    """The autocast dtype for --amp SPEC on DEVICE, or None for plain fp32."""
    spec = (spec or "auto").lower()
    if spec == "off":
        return None
    if spec == "auto":
        if device.type == "cuda":
            return torch.float16
        return torch.bfloat16 if cpu_has_native_bf16() else None
    if spec not in ("fp16", "bf16"):
        raise UserError(f"--amp {spec}: expected auto, fp16, bf16 or off")
    if spec == "fp16" and device.type != "cuda":
        raise UserError("--amp fp16 needs CUDA; on a CPU use bf16")
    return torch.float16 if spec == "fp16" else torch.bfloat16


def cpu_has_native_bf16() -> bool:
    # without AVX-512 BF16 / AMX, bf16 is emulated and slower than fp32
    try:
        return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
    except (AttributeError, RuntimeError):
        return False


def make_checkpoint(model: nn.Module, ema: ModelEMA, optimizer, cfg: TrainConfig, hyp: dict, epoch: int,
                    best_fitness: float, input_hw: tuple[int, int]) -> dict:
    net = unwrap(model)
    return {
        "model_yaml": net.yaml,
        "state_dict": {k: v.detach().cpu().contiguous().clone() for k, v in net.state_dict().items()},
        "names": list(net.names),
        "imgsz": cfg.imgsz,
        "input_hw": list(input_hw),
        "epoch": epoch,
        "best_fitness": float(best_fitness),
        "optimizer": optimizer.state_dict(),
        "ema": {"state_dict": {k: v.detach().cpu().contiguous().clone() for k, v in ema.ema.state_dict().items()},
                "updates": ema.updates},
        "train_args": {**asdict(cfg), "hyp_resolved": hyp},
    }


def train(cfg: TrainConfig, resume: str | Path | None = None) -> Path:
    """Train and return the run folder. With `resume`, continue the run of that last.pt in its folder."""
    rank, local_rank, world = ddp_env()
    main_proc = rank in (-1, 0)
    ckpt = None
    if resume:
        ckpt = read_checkpoint(resume)
        if ckpt.get("optimizer") is None:
            raise UserError(f"{resume}: a stripped checkpoint cannot be resumed (use weights/last.pt)")
        save_dir = Path(resume).resolve().parent.parent
    else:
        save_dir = increment_dir(Path(cfg.project) / cfg.name, cfg.exist_ok)
    device = select_device(cfg.device, local_rank)
    if cfg.threads > 0:
        torch.set_num_threads(cfg.threads)
    if world > 1:
        if device.type == "cuda":
            torch.cuda.set_device(device)
        dist.init_process_group("nccl" if device.type == "cuda" else "gloo")
    seed_everything(cfg.seed + max(rank, 0))
    # a resumed run keeps the hyperparameters it started with, even if the hyp file changed since
    resolved = (ckpt.get("train_args") or {}).get("hyp_resolved") if ckpt else None
    hyp = dict(resolved) if resolved else load_hyp(cfg.hyp, cfg.hyp_set)
    batch = int(cfg.batch or hyp.get("batch", 4))
    data = load_data_config(cfg.data)
    refuse_held_out(data.yaml_path)
    wdir = save_dir / "weights"
    if main_proc:
        wdir.mkdir(parents=True, exist_ok=True)
        for stale in wdir.glob(".*.tmp"):  # left by a kill in the middle of a save
            stale.unlink(missing_ok=True)
        (save_dir / "args.yaml").write_text(yaml.safe_dump({**asdict(cfg), "hyp_resolved": hyp}, sort_keys=False))
        print(f"training {data.yaml_path} -> {save_dir.resolve()} (results.csv, weights/last.pt, weights/best.pt)")

    model_yaml = ckpt["model_yaml"] if ckpt else scale_anchors(resolve_yaml(cfg.model_yaml), cfg.anchor_scale)
    model = Model(model_yaml, nc=data.nc, variant=None if ckpt else cfg.variant, names=data.names,
                  verbose=main_proc).to(device)
    if cfg.weights and not ckpt:
        src = load_checkpoint(cfg.weights)
        sd = {k: v for k, v in src.state_dict().items() if k in model.state_dict()
              and v.shape == model.state_dict()[k].shape}
        model.load_state_dict(sd, strict=False)
        if main_proc:
            print(f"initialised {len(sd)}/{len(model.state_dict())} tensors from {cfg.weights}")

    memory_format = torch.channels_last if device.type == "cpu" else torch.contiguous_format
    model = model.to(memory_format=memory_format)
    nl = model.detect.nl
    loss_fn = YoloLoss(model.anchors_grid, data.nc, hyp, cfg.imgsz)
    nbs = int(hyp.get("nbs", 64))
    accumulate = max(round(nbs / (batch * world)), 1)
    weight_decay = hyp["weight_decay"] * batch * world * accumulate / nbs
    optimizer = make_optimizer(model, hyp, weight_decay)
    lf = lr_lambda(cfg.cos_lr, cfg.epochs, hyp["lrf"])
    ema = ModelEMA(model, decay=float(hyp.get("ema_decay", 0.9999))) if main_proc else None
    start_epoch, best_fitness = 0, 0.0
    if ckpt:
        model.load_state_dict({k: v.float() for k, v in ckpt["state_dict"].items()})
        optimizer.load_state_dict(ckpt["optimizer"])
        if ema is not None and ckpt.get("ema"):
            ema.ema.load_state_dict({k: v.float() for k, v in ckpt["ema"]["state_dict"].items()})
            ema.updates = int(ckpt["ema"]["updates"])
        start_epoch, best_fitness = int(ckpt["epoch"]) + 1, float(ckpt["best_fitness"])
        if main_proc:
            print(f"resuming {resume} from epoch {start_epoch} of {cfg.epochs} (best fitness {best_fitness:.4f})")
            truncate_results(save_dir / "results.csv", ckpt["epoch"])

    # data: every epoch a fresh permutation seeded by (seed, epoch), so a resumed run sees the same order
    input_hw = input_shape(cfg.imgsz, cfg.rect, data.train[0])
    train_ds = YoloDataset(data.train, data.nc, cfg.imgsz, augment=True, hyp=hyp, cache=cfg.cache, seed=cfg.seed,
                           shape=input_hw, partial=data.partial)
    partly_labelled = not train_ds.labelled.all()
    sampler = DistributedSampler(train_ds, num_replicas=world, rank=max(rank, 0), shuffle=True, seed=cfg.seed)
    workers = min(cfg.workers, os.cpu_count() or 1)
    loader = DataLoader(train_ds, batch_size=batch, sampler=sampler, num_workers=workers, collate_fn=collate,
                        worker_init_fn=seed_worker, pin_memory=device.type == "cuda", drop_last=False,
                        persistent_workers=workers > 0)
    val_loader = make_loader(data.val, data.nc, cfg.imgsz, cfg.val_batch, workers, cache=cfg.cache,
                             shape=input_hw, partial=data.partial) \
        if main_proc else None
    if world > 1:
        model = DistributedDataParallel(model, device_ids=[device.index] if device.type == "cuda" else None)

    nb = len(loader)
    nw = max(round(hyp["warmup_epochs"] * nb), 100) if hyp["warmup_epochs"] > 0 else 0
    amp_dtype = autocast_dtype(cfg.amp, device)
    use_amp = amp_dtype is not None
    # bf16 has fp32's exponent range: only fp16 needs the gradient scaler
    scaler = torch.amp.GradScaler("cuda", enabled=amp_dtype == torch.float16)
    nms = NmsSettings()
    last_opt_step = start_epoch * nb - 1
    bad_batches = 0
    if main_proc:
        precision = f"{str(amp_dtype).replace('torch.', '')} autocast" if use_amp else "fp32"
        print(f"{len(train_ds)} train / {len(data.val)} val images, input {input_hw[0]}x{input_hw[1]} (HxW), "
              f"batch {batch} x {world} "
              f"(accumulate {accumulate} -> nominal {nbs}), {cfg.epochs} epochs, device {device}, "
              f"{precision}, {'cosine' if cfg.cos_lr else 'linear'} lr, {nl} levels")
        if start_epoch >= cfg.epochs:
            print(f"nothing to do: {cfg.epochs} epochs already done")

    for epoch in range(start_epoch, cfg.epochs):
        t0 = time.time()
        model.train()
        sampler.set_epoch(epoch)
        train_ds.set_epoch(epoch)
        for g in optimizer.param_groups:
            g["lr"] = g["initial_lr"] * lf(epoch)
        mloss = torch.zeros(3, device=device)
        bar = tqdm(loader, total=nb, disable=not main_proc, desc=f"{epoch + 1}/{cfg.epochs}",
                   mininterval=1.0 if sys.stderr.isatty() else 30.0, file=sys.stderr)
        optimizer.zero_grad()
        for i, (imgs, targets, paths) in enumerate(bar):
            ni = i + nb * epoch
            x = batch_to_float(imgs, device).contiguous(memory_format=memory_format)
            targets = targets.to(device)
            if ni <= nw:  # warm-up: lr from 0 (bias: warmup_bias_lr) and momentum ramp linearly
                xi = [0, nw]
                accumulate = max(1, round(np.interp(ni, xi, [1, nbs / (batch * world)])))
                for j, g in enumerate(optimizer.param_groups):
                    start = hyp["warmup_bias_lr"] if j == 0 else 0.0
                    g["lr"] = float(np.interp(ni, xi, [start, g["initial_lr"] * lf(epoch)]))
                    g["momentum"] = float(np.interp(ni, xi, [hyp["warmup_momentum"], hyp["momentum"]]))
            with torch.autocast(device_type=device.type, dtype=amp_dtype, enabled=use_amp):
                raw = model(x)
            labelled = train_ds.labelled_mask(paths).to(device) if partly_labelled else None
            loss, items = loss_fn([r.float() for r in raw], targets, labelled)
            if world > 1:
                loss = loss * world  # DDP averages gradients over processes; YOLOv5 sums them
            if not torch.isfinite(loss):  # e.g. an fp16 overflow in the forward pass: skip, do not die
                bad_batches += 1
                if bad_batches > 20:
                    raise RuntimeError(f"non-finite loss in {bad_batches} batches (last: epoch {epoch}, batch {i})")
                print(f"warning: non-finite loss {items.tolist()} at epoch {epoch} batch {i}; skipped",
                      file=sys.stderr)
                continue
            scaler.scale(loss).backward()
            if ni - last_opt_step >= accumulate:
                scaler.unscale_(optimizer)
                nn.utils.clip_grad_norm_(model.parameters(), max_norm=float(hyp.get("grad_clip", 10.0)))
                scaler.step(optimizer)
                scaler.update()
                optimizer.zero_grad()
                if ema is not None:
                    ema.update(model)
                last_opt_step = ni
            mloss = (mloss * i + items) / (i + 1)
            if main_proc:
                bar.set_postfix(box=f"{mloss[0]:.4f}", obj=f"{mloss[1]:.4f}", cls=f"{mloss[2]:.4f}",
                                n=int(targets.shape[0]), refresh=False)
        bar.close()
        lrs = [g["lr"] for g in optimizer.param_groups]

        if main_proc:
            metrics, val_loss = evaluate(ema.ema, val_loader, device, nms, loss_fn=loss_fn)
            fit = metrics.fitness
            # per-class AP@0.5 too: best.pt is chosen by the overall fitness, and a class can peak elsewhere
            row = [epoch, *mloss.tolist(), metrics.mp, metrics.mr, metrics.map50, metrics.map, *val_loss.tolist(),
                   *lrs, time.time() - t0, *metrics.ap[:, 0].tolist()]
            append_result(save_dir / "results.csv", row,
                          RESULT_COLUMNS + [f"AP_0.5/{name}" for name in data.names])
            improved = fit > best_fitness or epoch == 0
            best_fitness = max(best_fitness, fit)
            state = make_checkpoint(model, ema, optimizer, cfg, hyp, epoch, best_fitness, input_hw)
            if improved:
                save_checkpoint(state, wdir / "best.pt")
            save_checkpoint(state, wdir / "last.pt")
            print(f"epoch {epoch + 1}/{cfg.epochs}: loss box {mloss[0]:.4f} obj {mloss[1]:.4f} cls {mloss[2]:.4f}"
                  f" | P {metrics.mp:.3f} R {metrics.mr:.3f} mAP50 {metrics.map50:.4f} mAP50-95 {metrics.map:.4f}"
                  f"{' *best*' if improved else ''} | {time.time() - t0:.0f}s", flush=True)

    if main_proc and (wdir / "best.pt").exists() and start_epoch < cfg.epochs:
        finish(save_dir, data, cfg, device, nms)
    if world > 1:
        dist.destroy_process_group()
    return save_dir


def finish(save_dir: Path, data, cfg: TrainConfig, device: torch.device, nms: NmsSettings) -> None:
    """Plots, the final validation of best.pt, and best.pt stripped to its fp16 shipping form."""
    wdir = save_dir / "weights"
    plot_results(save_dir / "results.csv", save_dir / "results.png")
    best = load_checkpoint(wdir / "best.pt", device)
    loader = make_loader(data.val, data.nc, cfg.imgsz, cfg.val_batch, 0, shape=best.input_hw, partial=data.partial)
    metrics, _ = evaluate(best, loader, device, nms)
    table = format_metrics(metrics, nms)
    (save_dir / "val_best.txt").write_text(f"{wdir / 'best.pt'} on {data.yaml_path} (val split)\n{table}\n")
    plot_pr_curves(metrics, save_dir / "PR_curve.png", title=f"P-R curves, best.pt ({save_dir.name})")
    strip_checkpoint(wdir / "best.pt")
    print(table)
    print(f"results in {save_dir.resolve()}: weights/best.pt (fp16), weights/last.pt, results.csv, "
          "results.png, PR_curve.png, val_best.txt")


def append_result(path: Path, row: list[float], columns: list[str]) -> None:
    """Append one epoch; a run resumed from before the per-class columns keeps its own header's width."""
    new = not path.exists()
    if not new:
        with open(path, newline="") as f:
            header = next(csv.reader(f), columns)
        row = row[:len(header)]
    with open(path, "a", newline="") as f:
        w = csv.writer(f)
        if new:
            w.writerow(columns)
        w.writerow([row[0], *(f"{v:.6g}" for v in row[1:])])
        f.flush()
        os.fsync(f.fileno())


def truncate_results(path: Path, last_epoch: int) -> None:
    """Drop rows of epochs after the checkpoint (written before a kill, then redone on resume)."""
    if not path.exists():
        return
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        return
    keep = [rows[0]] + [r for r in rows[1:] if r and int(float(r[0])) <= last_epoch]
    tmp = path.with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as f:
        csv.writer(f).writerows(keep)
    os.replace(tmp, path)

"""The detector files the benchmarks time: one export per input size, ours and pnnx's, from one set of weights.

Weights: the shipped checkpoint models/yolov5s-apple.pt when it exists (its sidecar models/yolov5s-apple.yaml
is the device default), else a random-weight YOLOv5s with 4 classes (seed 0): per-image time does not depend
on the weights' values, but accuracy figures are then meaningless and every table says so.
Exports are cached under runs/bench-cache/models/<tag>/<H>x<W>/ (the layout bench/detect_speed.py reads) and
redone when the checkpoint changes (the tag holds its hash).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SHIPPED_SIDECAR = REPO / "models" / "yolov5s-apple.yaml"
SHIPPED_CHECKPOINT = REPO / "models" / "yolov5s-apple.pt"
NAMES = ["fruit", "graft", "trunk", "whole_tree"]
RANDOM_SEED = 0


@dataclass(frozen=True)
class BenchModel:
    input_hw: tuple[int, int]
    weights: str  # the checkpoint, or "random (seed 0)"
    random_weights: bool
    ours: str  # sidecar of our ONNX + NCNN export
    pnnx: str | None  # sidecar of pnnx's NCNN files
    onnx: str

    @property
    def size_label(self) -> str:
        return f"{self.input_hw[0]}x{self.input_hw[1]}"

    def as_dict(self) -> dict:
        return asdict(self)


def _fingerprint(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:16]


def _load_weights(checkpoint: Path | None):
    import torch

    from applepheno.train.model import Model, load_checkpoint

    if checkpoint is not None:
        return load_checkpoint(checkpoint)
    torch.manual_seed(RANDOM_SEED)
    return Model(nc=len(NAMES), names=NAMES, verbose=False).eval()


def resolve_checkpoint(checkpoint: str | Path | None) -> Path | None:
    """The given checkpoint, else the shipped one if present, else None (random weights)."""
    ckpt = Path(checkpoint) if checkpoint else (SHIPPED_CHECKPOINT if SHIPPED_CHECKPOINT.is_file() else None)
    if ckpt is not None and not ckpt.is_file():
        from applepheno.errors import UserError

        raise UserError(f"{ckpt}: checkpoint not found")
    return ckpt


def own_input_hw(checkpoint: str | Path | None) -> tuple[int, int] | None:
    """The (H, W) a checkpoint was trained and validated at: the size the device runs it at."""
    ckpt = resolve_checkpoint(checkpoint)
    if ckpt is None:
        return None
    from applepheno.train.model import checkpoint_input_hw, read_checkpoint

    return checkpoint_input_hw(read_checkpoint(ckpt))


def prepare_models(cache_dir: str | Path, sizes: list[tuple[int, int]], with_pnnx: bool = True,
                   checkpoint: str | Path | None = None, log=print) -> list[BenchModel]:
    """Export (or reuse) ONNX + our NCNN (+ pnnx NCNN) at each (H, W); runs torch only when exporting."""
    cache_dir = Path(cache_dir)
    ckpt = resolve_checkpoint(checkpoint)
    tag = f"{ckpt.stem}-{_fingerprint(ckpt)}" if ckpt else f"yolov5s-random-seed{RANDOM_SEED}"
    stem = ckpt.stem if ckpt else "yolov5s-random"
    out, model = [], None
    for h, w in sizes:
        folder = cache_dir / "models" / tag / f"{h}x{w}"
        stamp = folder / "bench-export.json"
        ours, pnnx_side = folder / f"{stem}.yaml", folder / "pnnx" / f"{stem}.yaml"
        fresh = stamp.is_file() and ours.is_file() and (pnnx_side.is_file() or not with_pnnx)
        if not fresh:
            from applepheno.export.build import export_ncnn

            log(f"bench: exporting {tag} at {h}x{w} -> {folder} (torch trace, onnxsim, ncnn"
                f"{', pnnx' if with_pnnx else ''})")
            if model is None:
                model = _load_weights(ckpt)
            export_ncnn(model, folder, imgsz=(h, w), fp16=True, with_pnnx=with_pnnx, stem=stem)
            stamp.write_text(json.dumps({"weights": str(ckpt) if ckpt else "random", "size": [h, w]}))
        out.append(BenchModel((h, w), str(ckpt) if ckpt else f"random (seed {RANDOM_SEED})", ckpt is None,
                              str(ours), str(pnnx_side) if pnnx_side.is_file() else None,
                              str(folder / f"{stem}.onnx")))
    return out

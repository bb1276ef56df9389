"""Checkpoint -> ONNX in the raw_conv layout of docs/INTERFACES.md, plus the sidecar YAML.

The graph is traced with the TorchScript exporter at a fixed input size (the phone runs one size, and a
static graph lets onnxsim fold every shape), simplified with onnxsim and checked with onnx.checker.
Everything the device runtime needs to decode the heads travels twice: in the ONNX metadata_props and
in `<stem>.yaml` beside the model.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from applepheno.device.detect.detector import SIDECAR_FORMAT  # one format, owned by its reader
from applepheno.errors import UserError

INPUT_BLOB = "images"
OUTPUT_BLOBS = ("head_p3", "head_p4", "head_p5")
DEFAULT_OPSET = 13
PREPROCESS = {"channel_order": "RGB", "scale": 1 / 255.0, "letterbox_color": [114, 114, 114]}


@dataclass
class ModelInfo:
    """What a detector file must say about itself so the runtime can decode it."""

    names: list[str]
    input_size: tuple[int, int]  # (height, width) px
    strides: list[int]
    anchors: list[list[float]]  # per level: [w0, h0, w1, h1, w2, h2] px at the network input
    input_blob: str = INPUT_BLOB
    output_blobs: list[str] = field(default_factory=lambda: list(OUTPUT_BLOBS))
    preprocess: dict = field(default_factory=lambda: dict(PREPROCESS))

    def sidecar(self, files: dict[str, str]) -> dict:
        return {
            "format": SIDECAR_FORMAT,
            "names": list(self.names),
            "input_size": [int(self.input_size[0]), int(self.input_size[1])],
            "strides": [int(s) for s in self.strides],
            "anchors": [[_num(a) for a in row] for row in self.anchors],
            "preprocess": dict(self.preprocess),
            "input_blob": self.input_blob,
            "output_blobs": list(self.output_blobs),
            "output_layout": "raw_conv",
            "files": dict(files),
        }


def _num(x: float) -> int | float:
    return int(x) if float(x).is_integer() else float(x)


def model_info(model, imgsz: tuple[int, int]) -> ModelInfo:
    """ModelInfo of a train.model.Model (names, stride and anchors_px attributes)."""
    strides = [int(round(float(s))) for s in model.stride]
    anchors = model.anchors_px.reshape(len(strides), -1).tolist()
    return ModelInfo(names=list(model.names), input_size=(int(imgsz[0]), int(imgsz[1])), strides=strides,
                     anchors=anchors)


def write_sidecar(path: str | Path, info: ModelInfo, files: dict[str, str]) -> Path:
    """Write `<stem>.yaml` (docs/INTERFACES.md); `files` maps role -> file name in the same folder."""
    path = Path(path)
    text = yaml.safe_dump(info.sidecar(files), sort_keys=False, default_flow_style=None, width=120)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    tmp.replace(path)
    return path


def load_model(checkpoint_or_model):
    if isinstance(checkpoint_or_model, (str, Path)):
        from applepheno.train.model import load_checkpoint

        return load_checkpoint(checkpoint_or_model)
    return checkpoint_or_model.eval()


def export_onnx(checkpoint_or_model, out_path: str | Path, imgsz: tuple[int, int] = (640, 640),
                opset: int = DEFAULT_OPSET, simplify: bool = True, sidecar_files: dict[str, str] | None = None,
                any_shape: bool = False, sidecar: bool = True) -> Path:
    """Export a checkpoint (path) or a Model to ONNX at input size imgsz = (height, width); returns the path.

    Writes `<stem>.yaml` beside it naming the ONNX file (plus any `sidecar_files` the caller adds), unless
    `sidecar` is False. `any_shape`: the input's height and width are symbolic, so onnxruntime takes any
    multiple of the stride (the network is convolutional up to its raw heads; two-pass detection feeds it
    two shapes). imgsz then only traces the graph.
    """
    import onnx
    import torch

    if not 12 <= opset <= 17:
        raise UserError(f"opset {opset}: choose 12..17")
    model = load_model(checkpoint_or_model)
    imgsz = (int(imgsz[0]), int(imgsz[1]))
    info = model_info(model, imgsz)
    if any(s % info.strides[-1] for s in imgsz):
        raise UserError(f"--imgsz {imgsz[0]} {imgsz[1]}: both sides must be multiples of {info.strides[-1]}")
    out_path = Path(out_path)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    dummy = torch.zeros(1, 3, *imgsz)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the legacy exporter's deprecation notice
        dynamic = {INPUT_BLOB: {2: "height", 3: "width"}} if any_shape else None
        torch.onnx.export(model, (dummy,), str(out_path), input_names=[INPUT_BLOB], output_names=list(OUTPUT_BLOBS),
                          opset_version=opset, dynamo=False, do_constant_folding=True, dynamic_axes=dynamic)
    proto = onnx.load(str(out_path))
    if simplify:
        import onnxsim

        proto, ok = onnxsim.simplify(proto)
        if not ok:
            raise RuntimeError(f"{out_path}: onnxsim could not validate the simplified model")
    _set_metadata(proto, info)
    proto.producer_name = "applepheno"
    onnx.checker.check_model(proto)
    onnx.save(proto, str(out_path))
    if sidecar:
        write_sidecar(out_path.with_suffix(".yaml"), info, {"onnx": out_path.name, **(sidecar_files or {})})
    return out_path


def _set_metadata(proto, info: ModelInfo) -> None:
    meta = {
        "format": SIDECAR_FORMAT,
        "names": json.dumps(info.names),
        "input_size": json.dumps(list(info.input_size)),
        "strides": json.dumps(info.strides),
        "anchors": json.dumps(info.anchors),
        "preprocess": json.dumps(info.preprocess),
        "output_layout": "raw_conv",
    }
    del proto.metadata_props[:]
    for k, v in meta.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = k, v


def info_from_onnx(path: str | Path) -> ModelInfo:
    """ModelInfo stored in an exported ONNX file's metadata_props."""
    import onnx

    proto = onnx.load(str(path), load_external_data=False)
    meta = {p.key: p.value for p in proto.metadata_props}
    if meta.get("format") != SIDECAR_FORMAT:
        raise UserError(f"{path}: no applepheno metadata in this ONNX file")
    return ModelInfo(names=json.loads(meta["names"]), input_size=tuple(json.loads(meta["input_size"])),
                     strides=json.loads(meta["strides"]), anchors=json.loads(meta["anchors"]),
                     preprocess=json.loads(meta["preprocess"]))

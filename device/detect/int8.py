"""The int8 detector as a device option, offered only when its accuracy was shown to hold.

`applepheno bench` quantizes the fp32 ONNX (bench/quantize.py) and writes into the int8 sidecar the mAP@0.5
of both models on a validation split; the int8 model is offered when it lost at most 1 point. This module
reads that verdict, so the runtime never silently swaps in a less accurate detector.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import yaml

from applepheno.device.detect.cpu import INT8_DOT_FLAGS, cpu_flags, has_int8_dot
from applepheno.device.detect.detector import Detector, find_sidecar, load_detector
from applepheno.errors import UserError


def int8_verdict(model_path: str | Path, flags: Sequence[str] | None = None) -> tuple[bool, str]:
    """(offered, why) for an int8 sidecar written by bench/quantize.py, on this CPU (or one with `flags`)."""
    sidecar = find_sidecar(model_path)
    meta = yaml.safe_load(sidecar.read_text()) or {}
    if meta.get("precision") != "int8":
        return False, f"{sidecar}: not an int8 model (no 'precision: int8')"
    flags = cpu_flags() if flags is None else list(flags)
    quant = meta.get("quantization") or {}
    # A sidecar without the field predates the choice: its weights are full range.
    if not quant.get("reduce_range", False) and not has_int8_dot(flags):
        return False, (f"{sidecar}: quantised with full-range int8 weights (on {quant.get('cpu', 'a CPU')} with "
                       f"VNNI/AMX); this CPU has none of {', '.join(INT8_DOT_FLAGS)}, so onnxruntime's u8s8 kernel "
                       "can saturate here: quantise again on this machine (`applepheno bench --only int8`)")
    acc = meta.get("accuracy")
    if not acc:
        return False, f"{sidecar}: no accuracy check recorded (run `applepheno bench --only int8`)"
    fp32, int8 = acc.get("map50_fp32"), acc.get("map50_int8")
    if fp32 is None or int8 is None:
        return False, f"{sidecar}: accuracy check incomplete"
    drop = (fp32 - int8) * 100.0
    limit = float(acc.get("max_drop_points", 1.0))
    if not acc.get("offered") or drop > limit:
        return False, f"{sidecar}: int8 loses {drop:.2f} mAP@0.5 points on {acc.get('split')} (limit {limit:g})"
    return True, f"{sidecar}: int8 within {drop:.2f} mAP@0.5 points of fp32 on {acc.get('split')}"


def load_int8_detector(model_path: str | Path, threads: int = 2, conf_thres: float = 0.25,
                       iou_thres: float = 0.45) -> Detector:
    """The onnxruntime int8 detector, or a UserError saying why it is not offered."""
    ok, why = int8_verdict(model_path)
    if not ok:
        raise UserError(why)
    return load_detector(model_path, backend="onnxruntime", threads=threads, conf_thres=conf_thres,
                         iou_thres=iou_thres)

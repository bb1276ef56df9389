"""int8 detector: onnxruntime static quantization of the fp32 ONNX, calibrated on simulator images.

QDQ format, uint8 activations (asymmetric, min/max calibration) and int8 weights (symmetric, per output
channel). Calibration images go through the detector's own letterbox and scaling (device.detect.preprocess),
so the ranges are those the network sees on the phone. The result is an ONNX file plus a sidecar that
`load_detector(<stem>.int8.yaml, backend="onnxruntime")` runs like the fp32 model.

The weights' range is chosen for the CPU that quantises (device/detect/cpu.py): full 8-bit where the CPU has an
int32-accumulating int8 dot (VNNI, AMX), 7-bit ("reduce_range") elsewhere, where onnxruntime's AVX2 kernel would
saturate. The choice, the CPU and its flags go into the sidecar, and the device refuses a full-range model on a
CPU without VNNI.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import yaml

from applepheno.errors import UserError

QUANT_SETTINGS = {"format": "QDQ", "activations": "uint8 asymmetric", "weights": "int8 symmetric per-channel",
                  "calibration": "MinMax", "tool": "onnxruntime.quantization.quantize_static"}


def _load_for_calibration(path: Path, input_hw: tuple[int, int]) -> np.ndarray | None:
    """Decode a photo no larger than needed: a large JPEG is DCT-reduced to about 2x the network input."""
    import cv2

    from applepheno.device.capture.images import read_image

    probe = cv2.imread(str(path), cv2.IMREAD_REDUCED_COLOR_8)
    if probe is None:
        return None
    need = 2 * max(input_hw)
    reduce = 1
    for r in (8, 4, 2):
        if max(probe.shape[:2]) * 8 / r >= need:
            reduce = r
            break
    img, _ = read_image(path, reduce=reduce, orientation="exif", check=False)
    return img


class LetterboxCalibrationReader:
    """onnxruntime CalibrationDataReader over image files, through the detector's pre-processing."""

    def __init__(self, spec, images: list[Path]):
        self.spec, self.images, self.i, self.used = spec, list(images), 0, 0

    def get_next(self) -> dict | None:
        from applepheno.device.detect.detector import preprocess

        while self.i < len(self.images):
            path = self.images[self.i]
            self.i += 1
            img = _load_for_calibration(path, self.spec.input_hw)
            if img is None:
                continue
            chw, _ = preprocess(img, self.spec)
            self.used += 1
            return {self.spec.input_blob: chw[None]}
        return None

    def rewind(self) -> None:
        self.i = 0


def quantize_detector(sidecar_yaml: str | Path, calib_images: list[str | Path], out_dir: str | Path,
                      nodes_to_exclude: list[str] | None = None, reduce_range: bool | None = None) -> Path:
    """Write <stem>.int8.onnx and <stem>.int8.yaml into out_dir; returns the new sidecar path.

    reduce_range: 7-bit weights; None chooses for this CPU (7-bit unless it has VNNI or AMX).
    """
    from onnxruntime.quantization import (
        CalibrationDataReader,
        CalibrationMethod,
        QuantFormat,
        QuantType,
        quantize_static,
    )

    from applepheno.device.detect.cpu import cpu_flags, cpu_model, int8_reduce_range
    from applepheno.device.detect.detector import find_sidecar, read_spec

    flags = cpu_flags()
    chosen = reduce_range is None
    if reduce_range is None:
        reduce_range = int8_reduce_range(flags)
    sidecar = find_sidecar(sidecar_yaml)
    spec = read_spec(sidecar)
    fp32 = spec.file("onnx")
    images = [Path(p) for p in calib_images]
    if not images:
        raise UserError(f"{sidecar}: no calibration images given")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    stem = fp32.stem
    out_onnx = out_dir / f"{stem}.int8.onnx"

    class _Reader(LetterboxCalibrationReader, CalibrationDataReader):
        pass

    reader = _Reader(spec, images)
    with tempfile.TemporaryDirectory(prefix="applepheno-quant-") as tmp:
        src = Path(tmp) / "prep.onnx"
        try:
            # symbolic shapes + graph optimisation first, as onnxruntime recommends for static quantization
            from onnxruntime.quantization.shape_inference import quant_pre_process

            quant_pre_process(str(fp32), str(src), skip_symbolic_shape=True)
        except Exception:  # noqa: BLE001 - the pre-pass is an optimisation; quantize the raw graph instead
            src = fp32
        quantize_static(str(src), str(out_onnx), reader, quant_format=QuantFormat.QDQ, per_channel=True,
                        activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                        calibrate_method=CalibrationMethod.MinMax, nodes_to_exclude=nodes_to_exclude or [],
                        reduce_range=bool(reduce_range),
                        extra_options={"ActivationSymmetric": False, "WeightSymmetric": True})
    if reader.used == 0:
        raise UserError(f"{images[0].parent}: none of the {len(images)} calibration images could be decoded")
    meta = yaml.safe_load(sidecar.read_text())
    meta["files"] = {"onnx": out_onnx.name}
    meta["precision"] = "int8"
    meta["quantization"] = {**QUANT_SETTINGS, "calibration_images": reader.used, "fp32_onnx": str(fp32),
                            "reduce_range": bool(reduce_range),
                            "weights_bits": 7 if reduce_range else 8,
                            "range_chosen": "for this CPU" if chosen else "by the caller",
                            "cpu": cpu_model(), "cpu_flags": flags}
    out_side = out_dir / f"{stem}.int8.yaml"
    out_side.write_text(yaml.safe_dump(meta, sort_keys=False, default_flow_style=None, width=120))
    return out_side


def record_accuracy(int8_sidecar: str | Path, map50_fp32: float | None, map50_int8: float | None,
                    split: str, max_drop_points: float = 1.0, random_weights: bool = False) -> bool:
    """Write the mAP comparison into the int8 sidecar; True when int8 may be offered (within max_drop_points).

    Never offered for random weights: both mAPs are ~0 and their difference proves nothing.
    """
    path = Path(int8_sidecar)
    meta = yaml.safe_load(path.read_text())
    ok = (map50_fp32 is not None and map50_int8 is not None and not random_weights
          and (map50_fp32 - map50_int8) * 100.0 <= max_drop_points)
    meta["accuracy"] = {"split": split, "map50_fp32": map50_fp32, "map50_int8": map50_int8,
                        "max_drop_points": max_drop_points, "random_weights": bool(random_weights),
                        "offered": bool(ok)}
    path.write_text(yaml.safe_dump(meta, sort_keys=False, default_flow_style=None, width=120))
    return bool(ok)


def _quantize_child(sidecar_yaml: str, calib_images: list[str], out_dir: str) -> str:
    """run_isolated entry: quantization holds every activation of the calibration set; keep it out of the parent."""
    return str(quantize_detector(sidecar_yaml, calib_images, out_dir))

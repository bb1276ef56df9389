"""Prove an export inside the real ncnn runtime: head parity with onnxruntime and the same boxes in fp16.

Checks (each a row of the printed table):
  fp32 heads, random inputs   max |ncnn - onnxruntime| over the three heads, fp32 storage and arithmetic
  fp32 heads, images          the same on letterboxed images (simulator renders if any, else real photos)
  fp16 boxes, images          fp16 weights + fp16 storage/arithmetic: every box after decode + NMS has a partner
                              of the same class with IoU > 0.9 in onnxruntime's fp32 result; a box whose score
                              or NMS overlap lies within `border` of its threshold may appear on one side only
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from applepheno.device.detect.detector import (
    NcnnDetector,
    OnnxRuntimeDetector,
    find_sidecar,
    postprocess,
    preprocess,
    read_spec,
)
from applepheno.device.detect.nms import box_iou_one
from applepheno.errors import UserError

REPO = Path(__file__).resolve().parents[1]
SHARED_APPLES = REPO.parent / "shared" / "data" / "apples" / "images"
FP32_MAX_ABS = 1e-4
IOU_MATCH = 0.9
PLAIN_FP32 = {"use_winograd_convolution": False, "use_sgemm_convolution": False, "use_packing_layout": False}


@dataclass
class Check:
    name: str
    value: str
    limit: str
    ok: bool


@dataclass
class VerifyReport:
    model: Path
    checks: list[Check] = field(default_factory=list)
    images: list[Path] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return bool(self.checks) and all(c.ok for c in self.checks)

    def table(self) -> str:
        w = max(len(c.name) for c in self.checks) if self.checks else 10
        lines = [f"ncnn export check: {self.model}", f"{'check':<{w}}  {'measured':<44} {'limit':<26} result"]
        for c in self.checks:
            lines.append(f"{c.name:<{w}}  {c.value:<44} {c.limit:<26} {'ok' if c.ok else 'FAIL'}")
        lines.append(f"images: {', '.join(p.name for p in self.images) or 'none'}")
        lines.append("PASS" if self.ok else "FAIL")
        return "\n".join(lines)


def find_images(limit: int = 4) -> list[Path]:
    """Simulator renders if the simulator has produced any in this checkout, else the shared orchard photos."""
    patterns = ["data/*/images/val/*.jpg", "data/*/images/*/*.jpg", "demo/pairs/*/main.jpg", "runs/**/main.jpg"]
    for pattern in patterns:
        found = sorted(REPO.glob(pattern))
        if found:
            return found[:limit]
    return sorted(SHARED_APPLES.glob("*.jpg"))[:limit]


def smooth_noise(rng: np.random.Generator, h: int, w: int, cell_px: int = 8) -> np.ndarray:
    """A random input with image-like statistics: uniform noise at 1/cell_px resolution, upsampled.

    Independent per-pixel noise is far outside what a detector sees; it drives a trained network to logits
    in the hundreds, where fp32 itself (torch fp32 against fp64) already differs by ~1e-3.
    """
    small = rng.random((-(-h // cell_px), -(-w // cell_px), 3), dtype=np.float32)
    big = cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR)
    return np.ascontiguousarray(big.transpose(2, 0, 1))


def _max_abs(a: list[np.ndarray], b: list[np.ndarray]) -> float:
    return max(float(np.abs(np.asarray(x).reshape(-1) - np.asarray(y).reshape(-1)).max()) for x, y in zip(a, b))


def _peak(heads: list[np.ndarray]) -> float:
    return max(float(np.abs(h).max()) for h in heads)


def _unmatched(dets, others, conf_thres: float, iou_thres: float, border: float) -> tuple[int, int]:
    """(unmatched boxes, of which at a decision border) of `dets` against `others`.

    A box may legitimately appear on one side only when a decision about it is a coin toss: its score is
    within `border` of the confidence threshold, or its overlap with a neighbour it kept is within
    `border` of the NMS IoU threshold (the other side suppressed it, or it suppressed the other's box).
    """
    bad = border_only = 0
    for d in dets:
        box = np.array(d.box)
        same = [o for o in others if o.cls == d.cls]
        iou = box_iou_one(box, np.array([o.box for o in same])) if same else np.zeros(0)
        if (iou > IOU_MATCH).any():
            continue
        mates = [o for o in dets if o is not d and o.cls == d.cls]
        nms_iou = box_iou_one(box, np.array([o.box for o in mates])) if mates else np.zeros(0)
        if abs(d.score - conf_thres) <= border or (np.abs(nms_iou - iou_thres) <= border).any():
            border_only += 1
        else:
            bad += 1
    return bad, border_only


def verify_sidecar(sidecar: Path, images: list[Path] | None = None, n_random: int = 2, threads: int = 2,
                   conf_thres: float = 0.25, iou_thres: float = 0.45, border: float = 0.02, seed: int = 0
                   ) -> VerifyReport:
    spec = read_spec(sidecar)
    report = VerifyReport(sidecar)
    bin32 = spec.file("ncnn_bin_fp32") if "ncnn_bin_fp32" in spec.files else spec.file("ncnn_bin")
    bin16 = spec.file("ncnn_bin_fp16") if "ncnn_bin_fp16" in spec.files else None
    ort = OnnxRuntimeDetector(spec, threads=threads)
    # plain fp32 kernels for the parity check: Winograd F(6,3) and the packed/sgemm paths reorder sums and
    # roughly double ncnn's own fp32 rounding; the fp16 check below runs the default (deployment) kernels
    nc32 = NcnnDetector(spec, threads=threads, bin_path=bin32, fp16=False, options=PLAIN_FP32)
    rng = np.random.default_rng(seed)
    h, w = spec.input_hw

    diffs, peak = [], 0.0
    for x in (smooth_noise(rng, h, w) for _ in range(n_random)):
        ref = ort.run(x)
        diffs.append(_max_abs(nc32.run(x), ref))
        peak = max(peak, _peak(ref))
    report.checks.append(Check(f"fp32 heads, {n_random} random inputs",
                               f"max abs diff {max(diffs):.2e} (|logit|<={peak:.0f})",
                               f"<= {FP32_MAX_ABS:.0e}", max(diffs) <= FP32_MAX_ABS))

    images = find_images() if images is None else images
    frames = []
    for p in images:
        img = cv2.imread(str(p))
        if img is None:
            raise UserError(f"{p}: not a readable image")
        frames.append(img)
    report.images = list(images)
    if not frames:
        return report
    inputs = [preprocess(img, spec) for img in frames]
    ort_heads = [ort.run(x) for x, _ in inputs]
    diffs = [_max_abs(nc32.run(x), ref) for (x, _), ref in zip(inputs, ort_heads)]
    peak = max(_peak(ref) for ref in ort_heads)
    report.checks.append(Check(f"fp32 heads, {len(frames)} images",
                               f"max abs diff {max(diffs):.2e} (|logit|<={peak:.0f})",
                               f"<= {FP32_MAX_ABS:.0e}", max(diffs) <= FP32_MAX_ABS))
    if bin16 is None:
        report.checks.append(Check("fp16 boxes, images", "no fp16 weights in sidecar", "ncnn_bin_fp16", False))
        return report
    nc16 = NcnnDetector(spec, threads=threads, bin_path=bin16, fp16=True)
    n_ref = n16 = bad = border_n = 0
    head16 = 0.0
    for (x, lb), ref in zip(inputs, ort_heads):
        heads16 = nc16.run(x)
        head16 = max(head16, _max_abs(heads16, ref))
        d_ref = postprocess(ref, spec, lb, conf_thres, iou_thres)
        d16 = postprocess(heads16, spec, lb, conf_thres, iou_thres)
        n_ref, n16 = n_ref + len(d_ref), n16 + len(d16)
        for a, b in ((d16, d_ref), (d_ref, d16)):
            u, ub = _unmatched(a, b, conf_thres, iou_thres, border)
            bad, border_n = bad + u, border_n + ub
    report.checks.append(Check(
        f"fp16 boxes, {len(frames)} images",
        f"{n16} vs {n_ref} boxes, {bad} unmatched" + (f" (+{border_n} at a threshold)" if border_n else "")
        + ("" if n_ref else " (no boxes: weak check)"),
        f"IoU>{IOU_MATCH}, same class", bad == 0))
    report.checks.append(Check("fp16 heads (info)", f"max abs diff {head16:.2e}", "-", True))
    return report


def verify_ncnn(model_dir: str | Path, **kwargs) -> VerifyReport:
    """Verify the export in `model_dir` (a folder, or the sidecar / a model file).

    A folder holding several exports (models/ may ship more than one) is verified on its newest sidecar
    with NCNN files: the one `applepheno export ncnn --out DIR` has just written.
    """
    path = Path(model_dir)
    if path.is_dir():
        sidecars = [q for q in path.glob("*.yaml") if "ncnn_param" in q.read_text(errors="ignore")
                    and "applepheno-detector/1" in q.read_text(errors="ignore")]
        if len(sidecars) > 1:
            return verify_sidecar(max(sidecars, key=lambda q: q.stat().st_mtime), **kwargs)
    return verify_sidecar(find_sidecar(path), **kwargs)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    report = verify_ncnn(args[0] if args else "models")
    print(report.table())
    return 0 if report.ok else 1


if __name__ == "__main__":
    sys.exit(main())

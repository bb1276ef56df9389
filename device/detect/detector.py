"""The detector on the device: one small class per runtime (ncnn, onnxruntime, OpenCV DNN), torch-free.

Each backend reads the model's sidecar YAML (docs/INTERFACES.md) for names, anchors, strides, input size,
blob names and pre-processing; `__call__` letterboxes, runs the network, decodes the three raw heads and
applies class-wise NMS, returning boxes in original-image px.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from applepheno.device.detect.letterbox import Letterbox, letterbox
from applepheno.device.detect.nms import batched_nms, merge_boxes
from applepheno.device.detect.trunk_stack import TrunkStackSettings, retile_trunks
from applepheno.errors import UserError

SIDECAR_FORMAT = "applepheno-detector/1"
BACKENDS = ("ncnn", "onnxruntime", "opencv")


@dataclass(frozen=True)
class Detection:
    cls: int
    name: str
    score: float
    box: tuple[float, float, float, float]  # x1, y1, x2, y2 in original-image px


@dataclass(frozen=True)
class ModelSpec:
    """What the sidecar says about an exported detector."""

    sidecar: Path
    names: list[str]
    input_hw: tuple[int, int]
    strides: list[int]
    anchors_px: np.ndarray  # (levels, anchors, 2) w, h at the network input
    input_blob: str
    output_blobs: list[str]
    channel_order: str
    scale: float
    pad_color: tuple[int, int, int]
    files: dict[str, str]
    two_pass: dict | None = None  # device/detect/two_pass.py's settings, where the model runs in two passes

    @property
    def nc(self) -> int:
        return len(self.names)

    def file(self, role: str) -> Path:
        if role not in self.files:
            raise UserError(f"{self.sidecar}: sidecar names no '{role}' file")
        path = self.sidecar.parent / self.files[role]
        if not path.is_file():
            raise UserError(f"{path}: model file not found (named by {self.sidecar.name})")
        return path


def read_spec(sidecar: str | Path) -> ModelSpec:
    """Parse a sidecar; any defect is a one-line UserError naming the file."""
    import yaml

    sidecar = Path(sidecar)
    if not sidecar.is_file():
        raise UserError(f"{sidecar}: model sidecar not found")
    try:
        meta = yaml.safe_load(sidecar.read_text())
    except (yaml.YAMLError, UnicodeDecodeError) as exc:
        raise UserError(f"{sidecar}: not a valid YAML sidecar ({exc.__class__.__name__})") from exc
    if not isinstance(meta, dict) or meta.get("format") != SIDECAR_FORMAT:
        raise UserError(f"{sidecar}: not an {SIDECAR_FORMAT} sidecar")
    try:
        names = [str(n) for n in meta["names"]]
        strides = [int(s) for s in meta["strides"]]
        anchors = np.asarray(meta["anchors"], dtype=np.float64).reshape(len(strides), -1, 2)
        hw = tuple(int(v) for v in meta["input_size"])
        pre = meta.get("preprocess") or {}
        spec = ModelSpec(sidecar, names, (hw[0], hw[1]), strides, anchors, str(meta["input_blob"]),
                         [str(b) for b in meta["output_blobs"]], str(pre.get("channel_order", "RGB")),
                         float(pre.get("scale", 1 / 255.0)),
                         tuple(int(c) for c in pre.get("letterbox_color", (114, 114, 114))),
                         {str(k): str(v) for k, v in (meta.get("files") or {}).items()},
                         dict(meta["two_pass"]) if meta.get("two_pass") else None)
    except (KeyError, TypeError, ValueError) as exc:
        raise UserError(f"{sidecar}: malformed sidecar ({exc.__class__.__name__}: {exc})") from exc
    if meta.get("output_layout", "raw_conv") != "raw_conv":
        raise UserError(f"{sidecar}: output_layout {meta['output_layout']!r}; only raw_conv is supported")
    if len(spec.output_blobs) != len(strides) or spec.channel_order not in ("RGB", "BGR"):
        raise UserError(f"{sidecar}: output_blobs/strides mismatch or unknown channel_order")
    return spec


def find_sidecar(model_path: str | Path) -> Path:
    """The sidecar of a model given as the YAML itself, a model file beside it, or a folder holding one."""
    p = Path(model_path)
    if p.is_dir():
        found = sorted(q for q in p.glob("*.yaml") if _is_sidecar(q))
        if len(found) != 1:
            raise UserError(f"{p}: expected one model sidecar (*.yaml) in this folder, found {len(found)}")
        return found[0]
    if not p.exists():
        raise UserError(f"{p}: model file not found")
    if p.suffix in (".yaml", ".yml"):
        return p
    side = p.with_suffix(".yaml")
    if side.is_file():
        return side
    for q in sorted(p.parent.glob("*.yaml")):  # e.g. model.fp16.bin: named in some sidecar's files
        if _is_sidecar(q) and p.name in q.read_text():
            return q
    raise UserError(f"{p}: no sidecar {side.name} beside the model")


def _is_sidecar(path: Path) -> bool:
    try:
        return SIDECAR_FORMAT in path.read_text(errors="ignore")[:4000]
    except OSError:
        return False


# ---------------------------------------------------------------------------------------------- maths
def preprocess(image_bgr: np.ndarray, spec: ModelSpec, input_hw: tuple[int, int] | None = None
               ) -> tuple[np.ndarray, Letterbox]:
    """uint8 BGR image -> float32 (3, H, W) network input and the letterbox that placed it.

    input_hw: the network input (default the sidecar's; a runtime with free input shapes may turn it).
    """
    if image_bgr is None or image_bgr.ndim != 3 or image_bgr.shape[2] != 3:
        raise UserError(f"image of shape {getattr(image_bgr, 'shape', None)}: expected H x W x 3 BGR")
    img, lb = letterbox(image_bgr, input_hw or spec.input_hw, spec.pad_color)
    if spec.channel_order == "RGB":
        img = img[:, :, ::-1]
    chw = np.ascontiguousarray(img.transpose(2, 0, 1), dtype=np.float32)
    chw *= np.float32(spec.scale)
    return chw, lb


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-x))


def decode(heads: list[np.ndarray], spec: ModelSpec) -> np.ndarray:
    """Raw heads (na*(5+nc), H, W) -> (N, 5+nc): x, y, w, h in input px, obj, class probabilities."""
    no = spec.nc + 5
    out = []
    for level, r in enumerate(heads):
        r = np.asarray(r, dtype=np.float32)
        if r.ndim == 4:
            r = r[0]
        na = spec.anchors_px.shape[1]
        if r.ndim != 3 or r.shape[0] != na * no:
            raise UserError(f"{spec.sidecar}: head {spec.output_blobs[level]} has shape {r.shape}, "
                            f"expected ({na * no}, H, W)")
        ny, nx = r.shape[1:]
        s = _sigmoid(r.reshape(na, no, ny, nx).transpose(0, 2, 3, 1))  # (na, ny, nx, no)
        stride = spec.strides[level]
        jj, ii = np.meshgrid(np.arange(nx, dtype=np.float32), np.arange(ny, dtype=np.float32))
        xy = (s[..., :2] * 2 - 0.5 + np.stack((jj, ii), -1)) * stride
        wh = (s[..., 2:4] * 2) ** 2 * spec.anchors_px[level].reshape(na, 1, 1, 2).astype(np.float32)
        out.append(np.concatenate((xy, wh, s[..., 4:]), -1).reshape(-1, no))
    return np.concatenate(out, 0)


def postprocess(heads: list[np.ndarray], spec: ModelSpec, lb: Letterbox, conf_thres: float | np.ndarray,
                iou_thres: float, max_det: int = 300, max_nms: int = 3000, merge: bool = False,
                trunk_stack: TrunkStackSettings | None = None) -> list[Detection]:
    """Decode, keep score = obj * best class > conf_thres (one value, or one per class), class-wise NMS,
    optionally re-tile the trunk stacks (device/detect/trunk_stack.py), map to original px."""
    thres = np.broadcast_to(np.asarray(conf_thres, dtype=np.float32), (spec.nc,))
    pred = decode(heads, spec)
    pred = pred[pred[:, 4] > thres.min()]
    if not len(pred):
        return []
    scores_all = pred[:, 5:] * pred[:, 4:5]
    cls = scores_all.argmax(1)
    score = scores_all[np.arange(len(pred)), cls]
    keep = score > thres[cls]
    pred, cls, score = pred[keep], cls[keep], score[keep]
    if len(pred) > max_nms:
        top = np.argsort(-score, kind="stable")[:max_nms]
        pred, cls, score = pred[top], cls[top], score[top]
    xyxy = np.concatenate((pred[:, :2] - pred[:, 2:4] / 2, pred[:, :2] + pred[:, 2:4] / 2), 1)
    idx = batched_nms(xyxy, score, cls, iou_thres)[:max_det]
    kept = merge_boxes(xyxy, score, cls, idx, iou_thres) if merge else xyxy[idx]
    kept_score, kept_cls = score[idx], cls[idx]
    if trunk_stack is not None and "trunk" in spec.names:
        trunk = spec.names.index("trunk")
        # Re-tiling averages a whole stack; it is set for the greedy boxes (merged ones come out shorter).
        kept[kept_cls == trunk] = xyxy[idx][kept_cls == trunk]
        graft = spec.names.index("graft") if "graft" in spec.names else None
        kept, kept_score, kept_cls = retile_trunks(kept, kept_score, kept_cls, trunk, trunk_stack, graft)
        above = kept_score > thres[kept_cls]  # a replaced box may now fall under the threshold
        kept, kept_score, kept_cls = kept[above], kept_score[above], kept_cls[above]
    boxes = lb.boxes_to_original(kept)
    return [Detection(int(c), spec.names[int(c)], float(s), tuple(float(v) for v in b))
            for c, s, b in zip(kept_cls, kept_score, boxes)]


# ---------------------------------------------------------------------------------------------- backends
# Classes found once per tree: below conf_thres their best box is kept if it reaches RESCUE_CONF. 0.01 was
# chosen on 30 fresh tuning trees (sim pairs --seed 9201): their best whole-tree boxes are all the right tree,
# three of them score about 0.016, 0.036 and 0.05, and the earlier floor (0.05) lost those three heights.
RESCUE_CLASSES = ("graft", "whole_tree")
RESCUE_CONF = 0.01
MERGE_NMS = True


class Detector:
    """Base: subclasses implement `run(chw) -> list of raw heads`."""

    backend = "?"
    # A fully convolutional net takes a turned input where the runtime allows any shape: a landscape photo
    # is then seen at the scale the model was trained at, not letterboxed to 3/4 of it.
    free_input_shape = False

    def __init__(self, spec: ModelSpec, threads: int = 2, conf_thres: float = 0.25, iou_thres: float = 0.45):
        self.spec, self.threads, self.conf_thres, self.iou_thres = spec, int(threads), conf_thres, iou_thres
        self.rescue_conf = RESCUE_CONF
        self.merge_nms = MERGE_NMS
        # Off here: measuring reads the trunk from the detector's own boxes (re-tiled ones read it worse: 14.5 %
        # against 9.2 % MAPE on the seed-9201 tuning trees). Validation turns it on, as the labels' sections.
        self.trunk_stack: TrunkStackSettings | None = None
        self.rescue_classes = tuple(n for n in RESCUE_CLASSES if n in spec.names)

    def run(self, chw: np.ndarray) -> list[np.ndarray]:
        raise NotImplementedError

    def input_hw_for(self, height_px: int, width_px: int) -> tuple[int, int]:
        """The sidecar's input, turned by 90 degrees for a photo held the other way (where the runtime can)."""
        h, w = self.spec.input_hw
        if self.free_input_shape and (height_px > width_px) != (h > w) and height_px != width_px and h != w:
            return w, h
        return h, w

    def __call__(self, image_bgr: np.ndarray) -> list[Detection]:
        return self.detect(image_bgr)

    def detect(self, image_bgr: np.ndarray, input_hw: tuple[int, int] | None = None) -> list[Detection]:
        """Detections at the sidecar's input (turned for a photo held the other way), or at `input_hw`, which
        only a runtime with free input shapes takes."""
        if input_hw is not None and not self.free_input_shape and tuple(input_hw) != tuple(self.spec.input_hw):
            raise UserError(f"{self.spec.sidecar}: the {self.backend} model takes {self.spec.input_hw} only, "
                            f"not {tuple(input_hw)}")
        chw, lb = preprocess(image_bgr, self.spec, input_hw or self.input_hw_for(*image_bgr.shape[:2]))
        rescue = bool(self.rescue_classes) and self.rescue_conf < self.conf_thres
        thres = np.full(self.spec.nc, self.conf_thres, dtype=np.float32)
        if rescue:  # only the rescued classes are decoded down to the floor: the others' NMS stays small
            thres[[self.spec.names.index(n) for n in self.rescue_classes]] = self.rescue_conf
        # Greedy NMS at the lower threshold keeps the same boxes above conf_thres: only a higher score suppresses.
        dets = postprocess(self.run(chw), self.spec, lb, thres, self.iou_thres, merge=self.merge_nms,
                           trunk_stack=self.trunk_stack)
        return rescue_single_objects(dets, self.conf_thres, self.rescue_classes) if rescue else dets


def rescue_single_objects(dets: list[Detection], conf_thres: float, classes: tuple[str, ...]) -> list[Detection]:
    """Detections at or above `conf_thres`, plus, for each class in `classes` with none there, its best one.

    Every photographed tree has exactly one graft union and one crown, so a graft or a whole tree the detector
    saw at a low score is still the best evidence there is; a missing one costs a phenotype (or a fallback).
    """
    keep = [d for d in dets if d.score >= conf_thres]
    for name in classes:
        if not any(d.name == name for d in keep):
            cands = [d for d in dets if d.name == name]
            if cands:
                keep.append(max(cands, key=lambda d: d.score))
    return keep


class NcnnDetector(Detector):
    backend = "ncnn"
    free_input_shape = True

    def __init__(self, spec: ModelSpec, threads: int = 2, conf_thres: float = 0.25, iou_thres: float = 0.45,
                 param: Path | None = None, bin_path: Path | None = None, fp16: bool | None = None,
                 options: dict[str, bool] | None = None):
        super().__init__(spec, threads, conf_thres, iou_thres)
        import ncnn

        param = param or spec.file("ncnn_param")
        bin_path = bin_path or spec.file("ncnn_bin")
        if fp16 is None:  # fp16 storage/arithmetic goes with fp16 weights; an fp32 export runs in fp32
            fp16 = spec.files.get("ncnn_bin_fp16", spec.files.get("ncnn_bin")) == bin_path.name
        self.net = ncnn.Net()
        opt = self.net.opt
        opt.num_threads = self.threads
        opt.use_vulkan_compute = False
        # fp16 storage/arithmetic where the CPU has it (the phone does)
        opt.use_fp16_storage = opt.use_fp16_packed = opt.use_fp16_arithmetic = bool(fp16)
        for key, value in (options or {}).items():  # must precede loading: pipelines are built then
            setattr(opt, key, value)
        if self.net.load_param(str(param)) != 0:
            raise UserError(f"{param}: ncnn cannot parse this .param file")
        if self.net.load_model(str(bin_path)) != 0:
            raise UserError(f"{bin_path}: ncnn cannot load these weights (truncated or not for {param.name})")
        if spec.input_blob not in self.net.input_names():
            raise UserError(f"{param}: has no input blob '{spec.input_blob}' named by {spec.sidecar.name}")
        self._mat = ncnn.Mat

    def run(self, chw: np.ndarray) -> list[np.ndarray]:
        ex = self.net.create_extractor()
        ex.input(self.spec.input_blob, self._mat(np.ascontiguousarray(chw)))
        heads = []
        for blob in self.spec.output_blobs:
            ret, out = ex.extract(blob)
            if ret != 0:
                raise UserError(f"{self.spec.sidecar}: ncnn could not compute blob '{blob}' (error {ret})")
            heads.append(np.array(out))
        return heads


class OnnxRuntimeDetector(Detector):
    backend = "onnxruntime"

    def __init__(self, spec: ModelSpec, threads: int = 2, conf_thres: float = 0.25, iou_thres: float = 0.45,
                 onnx_path: Path | None = None):
        super().__init__(spec, threads, conf_thres, iou_thres)
        import onnxruntime as ort

        # A two-pass model feeds the network two shapes: its export carries an ONNX with a free input shape.
        any_shape = bool(spec.two_pass) and "onnx_any_shape" in spec.files
        path = onnx_path or spec.file("onnx_any_shape" if any_shape else "onnx")
        so = ort.SessionOptions()
        so.intra_op_num_threads = self.threads
        so.inter_op_num_threads = 1
        so.log_severity_level = 3
        try:
            self.session = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
        except Exception as exc:  # noqa: BLE001 - ort raises its own untyped errors for bad files
            raise UserError(f"{path}: onnxruntime cannot load this model ({exc.__class__.__name__})") from exc
        # A model exported with fixed dimensions takes only its own shape; symbolic ones take any.
        shape = self.session.get_inputs()[0].shape
        self.free_input_shape = len(shape) == 4 and not all(isinstance(d, int) for d in shape[2:])

    def run(self, chw: np.ndarray) -> list[np.ndarray]:
        return self.session.run(self.spec.output_blobs, {self.spec.input_blob: chw[None]})


class OpenCVDetector(Detector):
    backend = "opencv"
    free_input_shape = True

    def __init__(self, spec: ModelSpec, threads: int = 2, conf_thres: float = 0.25, iou_thres: float = 0.45,
                 onnx_path: Path | None = None):
        super().__init__(spec, threads, conf_thres, iou_thres)
        import cv2

        path = onnx_path or spec.file("onnx")
        cv2.setNumThreads(self.threads)  # process-wide in OpenCV; there is no per-net setting
        try:
            self.net = cv2.dnn.readNetFromONNX(str(path))
        except cv2.error as exc:
            raise UserError(f"{path}: OpenCV DNN cannot load this model") from exc
        if self.net.empty():
            raise UserError(f"{path}: OpenCV DNN loaded an empty network")
        self.net.setPreferableBackend(cv2.dnn.DNN_BACKEND_OPENCV)

    def run(self, chw: np.ndarray) -> list[np.ndarray]:
        self.net.setInput(chw[None], self.spec.input_blob)
        return list(self.net.forward(self.spec.output_blobs))


def load_detector(model_path: str | Path, backend: str = "ncnn", threads: int = 2, conf_thres: float = 0.25,
                  iou_thres: float = 0.45, passes: str = "auto"):
    """A ready detector for the model at `model_path` (sidecar, model file, or a folder with one sidecar).

    passes: "auto" runs the two passes of device/detect/two_pass.py where the sidecar has `two_pass:`
    settings, "single" always one pass at the sidecar's input."""
    if backend not in BACKENDS:
        raise UserError(f"backend {backend!r}: choose one of {', '.join(BACKENDS)}")
    if passes not in ("auto", "single"):
        raise UserError(f"passes {passes!r}: choose auto or single")
    spec = read_spec(find_sidecar(model_path))
    cls = {"ncnn": NcnnDetector, "onnxruntime": OnnxRuntimeDetector, "opencv": OpenCVDetector}[backend]
    det = cls(spec, threads=threads, conf_thres=conf_thres, iou_thres=iou_thres)
    if passes == "single" or not spec.two_pass:
        return det
    from applepheno.device.detect.two_pass import TwoPassDetector, TwoPassSettings

    if not det.free_input_shape:
        raise UserError(f"{spec.sidecar}: a two-pass model needs a runtime that takes any input shape (ncnn, "
                        f"opencv, or onnxruntime with the export's onnx_any_shape file); this {backend} export is "
                        f"fixed at {spec.input_hw}")
    try:
        settings = TwoPassSettings.from_sidecar(spec.two_pass)
    except TypeError as exc:
        raise UserError(f"{spec.sidecar}: malformed two_pass settings ({exc})") from exc
    return TwoPassDetector(det, settings)

"""Our own ONNX -> NCNN writer: the .param text and the .bin weights, for the operators a YOLOv5 graph uses.

Formats (ncnn docs "param-and-model-file-structure" and "operation-param-weight-table"):
  .param  7767517 / "<layers> <blobs>" / one line per layer: Type name n_in n_out in... out... id=value ...
          array params are written under key -23300-id as "n,v1,...,vn"; floats always carry a '.' or exponent.
  .bin    per layer, in layer order, its weights; a convolution weight starts with a 4-byte storage flag
          (0 = fp32, 0x01306B47 = fp16), biases and BatchNorm/MemoryData tensors are raw fp32 without a flag;
          every buffer is padded to 4 bytes.
ncnn tensors carry no batch axis: an ONNX (1, C, H, W) tensor is ncnn's (c, h, w), so ONNX axis k is ncnn
axis k-1. ncnn also wants each blob consumed by exactly one layer, so a blob with several consumers gets an
explicit Split layer.

Fusions done here (onnxsim normally folds BatchNorm already; both cases are handled):
  Conv -> BatchNormalization    folded into the convolution's weight and bias
  x * Sigmoid(x)                one Swish layer (SiLU)
"""

from __future__ import annotations

import itertools
import re
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from applepheno.errors import UserError

MAGIC = 7767517
FLAG_FP32 = 0x00000000
FLAG_FP16 = 0x01306B47
ARRAY_KEY = -23300
BINARY_OPS = {"Add": 0, "Sub": 1, "Mul": 2, "Div": 3, "Max": 4, "Min": 5, "Pow": 6}
REVERSED_BINARY_OPS = {1: 7, 3: 8}  # const - x -> rsub, const / x -> rdiv
UNARY_LAYERS = {"Sigmoid": "Sigmoid", "Relu": "ReLU", "Tanh": "TanH", "Exp": None}


class UnsupportedOpError(UserError):
    """The graph holds an operator (or an attribute of one) the emitter cannot write faithfully."""


@dataclass
class Layer:
    type: str
    name: str
    inputs: list[str]
    outputs: list[str]
    params: dict[int, object] = field(default_factory=dict)
    # (array, tagged): tagged buffers get the storage flag and may be written as fp16
    weights: list[tuple[np.ndarray, bool]] = field(default_factory=list)

    def line(self) -> str:
        head = f"{self.type:<20} {self.name:<28} {len(self.inputs)} {len(self.outputs)}"
        blobs = " ".join(self.inputs + self.outputs)
        params = " ".join(_fmt_param(k, v) for k, v in self.params.items())
        return " ".join(x for x in (head, blobs, params) if x)


def _fmt_scalar(v) -> str:
    if isinstance(v, (bool, np.bool_)):
        return str(int(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    s = repr(float(v))
    return s if ("." in s or "e" in s or "inf" in s or "nan" in s) else s + ".0"


def _fmt_param(key: int, v) -> str:
    if isinstance(v, (list, tuple)):
        return f"{ARRAY_KEY - key}={len(v)}" + "".join("," + _fmt_scalar(x) for x in v)
    return f"{key}={_fmt_scalar(v)}"


# ---------------------------------------------------------------------------------------------- loading
def load_onnx(path: str | Path):
    """Read and check an ONNX file; anything wrong with it is a UserError naming the file."""
    import onnx
    from google.protobuf.message import DecodeError

    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: ONNX file not found")
    try:
        model = onnx.load(str(path))
    except (DecodeError, ValueError, RuntimeError, OSError) as exc:
        raise UserError(f"{path}: not a readable ONNX model ({exc.__class__.__name__}: {exc})") from exc
    if not model.graph.node:
        raise UserError(f"{path}: not an ONNX model (empty graph; truncated or another file type?)")
    try:
        onnx.checker.check_model(model)
    except onnx.checker.ValidationError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else "validation failed"
        raise UserError(f"{path}: fails onnx.checker ({first})") from exc
    try:
        model = onnx.shape_inference.infer_shapes(model, strict_mode=True)
    except Exception as exc:  # noqa: BLE001 - onnx raises several unrelated types here
        raise UserError(f"{path}: ONNX shape inference failed ({exc.__class__.__name__})") from exc
    return model


def _attrs(node) -> dict:
    import onnx

    return {a.name: onnx.helper.get_attribute_value(a) for a in node.attribute}


def _decode(v):
    return v.decode() if isinstance(v, bytes) else v


# ---------------------------------------------------------------------------------------------- converter
class _Converter:
    def __init__(self, model, path: Path, declare_input_shape: bool = False):
        import onnx.numpy_helper as nh

        self.path = path
        self.declare_input_shape = declare_input_shape
        g = model.graph
        self.graph = g
        self.consts: dict[str, np.ndarray] = {t.name: nh.to_array(t) for t in g.initializer}
        for node in g.node:
            if node.op_type == "Constant":
                self.consts[node.output[0]] = self._constant_value(node)
        self.shapes: dict[str, list[int] | None] = {}
        for vi in list(g.input) + list(g.value_info) + list(g.output):
            dims = vi.type.tensor_type.shape.dim
            self.shapes[vi.name] = [d.dim_value if d.HasField("dim_value") else -1 for d in dims]
        self.consumers: dict[str, list] = defaultdict(list)
        for node in g.node:
            for i in node.input:
                if i:
                    self.consumers[i].append(node)
        self.graph_outputs = [o.name for o in g.output]
        self.blob: dict[str, str] = {}  # ONNX tensor name -> ncnn blob name
        self.used_names: dict[str, set[str]] = {"blob": set(), "layer": set()}
        self.layers: list[Layer] = []
        self.done: set[int] = set()  # ids of nodes already consumed by a fusion

    # -- helpers
    def _constant_value(self, node) -> np.ndarray:
        import onnx.numpy_helper as nh

        a = node.attribute[0]
        if a.name == "value":
            return nh.to_array(a.t)
        if a.name in ("value_float", "value_int"):
            return np.array(a.f if a.name == "value_float" else a.i)
        if a.name in ("value_floats", "value_ints"):
            return np.array(list(a.floats) if a.name == "value_floats" else list(a.ints))
        raise self._unsupported(node, f"Constant with attribute {a.name}")

    def _unsupported(self, node, what: str | None = None) -> UnsupportedOpError:
        label = node.name or (node.output[0] if node.output else "?")
        detail = f" ({what})" if what else ""
        return UnsupportedOpError(f"{self.path}: cannot convert {node.op_type} node '{label}'{detail}")

    def _unique(self, name: str, space: str = "blob") -> str:
        """A legal, unused ncnn name; blobs and layers are separate namespaces in ncnn."""
        name = re.sub(r"[^A-Za-z0-9_.\-]", "_", name).strip("._") or space
        name = name[:200]
        base, k, used = name, 1, self.used_names[space]
        while name in used:
            name, k = f"{base}_{k}", k + 1
        used.add(name)
        return name

    def _lname(self, name: str) -> str:
        return self._unique(name, "layer")

    def _layer_name(self, node) -> str:
        """'/model.2/cv1/conv/Conv' -> 'model.2.cv1.conv': the module path says what the tensor is."""
        raw = node.name or f"{node.op_type.lower()}_{node.output[0]}"
        raw = re.sub(r"/[A-Za-z]+(_\d+)?$", "", raw) if "/" in raw else raw
        return raw.strip("/").replace("/", ".") or node.op_type.lower()

    def _out(self, onnx_name: str, layer_name: str) -> str:
        """ncnn blob name for an ONNX tensor: graph outputs keep their names, the rest is named by its layer."""
        name = self._unique(onnx_name if onnx_name in self.graph_outputs else layer_name)
        self.blob[onnx_name] = name
        return name

    def _in(self, node, onnx_name: str) -> str:
        if onnx_name in self.blob:
            return self.blob[onnx_name]
        if onnx_name in self.consts:
            return self._memory_data(onnx_name, self.consts[onnx_name], node)
        raise self._unsupported(node, f"input '{onnx_name}' comes from nowhere")

    def _rank(self, name: str) -> int:
        s = self.shapes.get(name)
        if s is None:
            raise UserError(f"{self.path}: no shape known for tensor '{name}' (run onnxsim first)")
        return len(s)

    def _ncnn_axis(self, node, axis: int, rank: int) -> int:
        axis = axis + rank if axis < 0 else axis
        if axis == 0:
            raise self._unsupported(node, "operates on the batch axis")
        return axis - 1

    def _add(self, layer: Layer) -> None:
        self.layers.append(layer)

    def _only_consumer(self, tensor: str, node) -> bool:
        cons = self.consumers.get(tensor, [])
        return len(cons) == 1 and cons[0] is node and tensor not in self.graph_outputs

    def _memory_data(self, onnx_name: str, value: np.ndarray, node, rank: int | None = None) -> str:
        """A constant tensor as a MemoryData blob, broadcast-ready against a tensor of ONNX rank `rank`."""
        rank = max(rank or value.ndim, value.ndim)
        shape = [1] * (rank - value.ndim) + list(value.shape)
        if len(shape) < 2 or shape[0] != 1 or len(shape) > 5:
            raise self._unsupported(node, f"constant operand of shape {list(value.shape)}")
        dims = shape[1:]
        keys = {1: (0,), 2: (1, 0), 3: (2, 1, 0), 4: (2, 11, 1, 0)}[len(dims)]
        name = self._unique(f"const.{onnx_name}")
        self.blob[onnx_name] = name
        self._add(Layer("MemoryData", self._lname(name), [], [name], {k: int(d) for k, d in zip(keys, dims)},
                        [(value.astype(np.float32).ravel(), False)]))
        return name

    # -- main loop
    def convert(self) -> list[Layer]:
        g = self.graph
        inputs = [i for i in g.input if i.name not in self.consts]
        if len(inputs) != 1:
            raise UserError(f"{self.path}: expected one graph input, found {len(inputs)}")
        shape = self.shapes[inputs[0].name]
        if len(shape) != 4 or shape[0] not in (1, -1) or min(shape[1:]) <= 0:
            raise UserError(f"{self.path}: input '{inputs[0].name}' must be (1, C, H, W) with a fixed size, "
                            f"got {shape}")
        name = self._unique("images" if inputs[0].name == "images" else inputs[0].name)
        self.blob[inputs[0].name] = name
        # the input's shape stays undeclared (as pnnx writes it): with the hint ncnn picked slower
        # convolution pipelines for YOLOv5s on x86 (bench/detect_speed.py, ~10 % CPU time)
        params = {0: shape[3], 1: shape[2], 2: shape[1]} if self.declare_input_shape else {}
        self._add(Layer("Input", self._lname(name), [], [name], params))
        for node in g.node:
            if id(node) in self.done or node.op_type == "Constant":
                continue
            handler = getattr(self, f"_op_{node.op_type}", None)
            if handler is None:
                raise self._unsupported(node)
            handler(node)
        for out in self.graph_outputs:
            if out not in self.blob:
                raise UserError(f"{self.path}: graph output '{out}' is not produced by any converted layer")
        return _insert_splits(self.layers, self._unique, self._lname)

    # -- operators
    def _op_Conv(self, node) -> None:
        a = _attrs(node)
        w = self.consts.get(node.input[1])
        if w is None:
            raise self._unsupported(node, "weights are not constant")
        if w.ndim != 4:
            raise self._unsupported(node, f"{w.ndim - 2}-D convolution")
        if _decode(a.get("auto_pad", "NOTSET")) not in ("NOTSET", "VALID"):
            raise self._unsupported(node, f"auto_pad={_decode(a['auto_pad'])}")
        b = self.consts.get(node.input[2]) if len(node.input) > 2 and node.input[2] else None
        w = w.astype(np.float64)
        b = np.zeros(w.shape[0]) if b is None else b.astype(np.float64)
        out_tensor = node.output[0]
        bn = self.consumers.get(out_tensor, [])
        if len(bn) == 1 and bn[0].op_type == "BatchNormalization" and self._only_consumer(out_tensor, bn[0]):
            bn = bn[0]
            gamma, beta, mean, var = (self.consts[n].astype(np.float64) for n in bn.input[1:5])
            scale = gamma / np.sqrt(var + _attrs(bn).get("epsilon", 1e-5))
            w = w * scale[:, None, None, None]
            b = (b - mean) * scale + beta
            self.done.add(id(bn))
            out_tensor = bn.output[0]
        kh, kw = w.shape[2:]
        pads = list(a.get("pads", [0, 0, 0, 0]))
        sh, sw = a.get("strides", [1, 1])
        dh, dw = a.get("dilations", [1, 1])
        group = int(a.get("group", 1))
        params = {0: w.shape[0], 1: kw, 11: kh, 2: dw, 12: dh, 3: sw, 13: sh,
                  4: pads[1], 14: pads[0], 15: pads[3], 16: pads[2], 5: 1, 6: int(w.size)}
        ltype = "Convolution"
        if group > 1:
            ltype = "ConvolutionDepthWise"
            params[7] = group
        inp = self._in(node, node.input[0])
        out = self._out(out_tensor, self._layer_name(node))
        self._add(Layer(ltype, self._lname(out), [inp], [out], params,
                        [(w.astype(np.float32).ravel(), True), (b.astype(np.float32), False)]))

    def _op_BatchNormalization(self, node) -> None:
        gamma, beta, mean, var = (self.consts[n].astype(np.float32) for n in node.input[1:5])
        name = self._layer_name(node)
        inp = self._in(node, node.input[0])
        out = self._out(node.output[0], name)
        eps = float(_attrs(node).get("epsilon", 1e-5))
        self._add(Layer("BatchNorm", self._lname(out), [inp], [out], {0: len(gamma), 1: eps},
                        [(gamma, False), (mean, False), (var, False), (beta, False)]))

    def _op_Sigmoid(self, node) -> None:
        x, s = node.input[0], node.output[0]
        cons = self.consumers.get(s, [])
        if len(cons) == 1 and cons[0].op_type == "Mul" and s not in self.graph_outputs \
                and sorted(cons[0].input) == sorted([x, s]):
            mul = cons[0]
            self.done.add(id(mul))
            name = self._layer_name(mul)
            inp = self._in(node, x)
            out = self._out(mul.output[0], name)
            self._add(Layer("Swish", self._lname(out), [inp], [out]))
            return
        self._unary(node, "Sigmoid")

    def _unary(self, node, ltype: str, params: dict | None = None) -> None:
        name = self._layer_name(node)
        inp = self._in(node, node.input[0])
        out = self._out(node.output[0], name)
        self._add(Layer(ltype, self._lname(out), [inp], [out], params or {}))

    def _op_Relu(self, node) -> None:
        self._unary(node, "ReLU")

    def _op_LeakyRelu(self, node) -> None:
        self._unary(node, "ReLU", {0: float(_attrs(node).get("alpha", 0.01))})

    def _op_Tanh(self, node) -> None:
        self._unary(node, "TanH")

    def _binary(self, node) -> None:
        op = BINARY_OPS[node.op_type]
        a, b = node.input[0], node.input[1]
        name = self._layer_name(node)
        ca, cb = self.consts.get(a), self.consts.get(b)
        if ca is not None and cb is not None:
            raise self._unsupported(node, "both operands constant (run onnxsim first)")
        scalar, tensor, reverse = None, a, False
        if cb is not None and cb.size == 1:
            scalar = float(cb.ravel()[0])
        elif ca is not None and ca.size == 1:
            scalar, tensor, reverse = float(ca.ravel()[0]), b, True
        if scalar is not None:
            if reverse and op in REVERSED_BINARY_OPS:
                op = REVERSED_BINARY_OPS[op]
            elif reverse and op == BINARY_OPS["Pow"]:
                raise self._unsupported(node, "scalar ** tensor")
            inp = self._in(node, tensor)
            out = self._out(node.output[0], name)
            self._add(Layer("BinaryOp", self._lname(out), [inp], [out], {0: op, 1: 1, 2: scalar}))
            return
        rank = self._rank(node.output[0])
        inputs = [self._memory_data(x, self.consts[x], node, rank) if x in self.consts and x not in self.blob
                  else self._in(node, x) for x in (a, b)]
        out = self._out(node.output[0], name)
        self._add(Layer("BinaryOp", self._lname(out), inputs, [out], {0: op}))

    _op_Add = _op_Sub = _op_Mul = _op_Div = _op_Max = _op_Min = _op_Pow = _binary

    def _op_Concat(self, node) -> None:
        axis = self._ncnn_axis(node, int(_attrs(node)["axis"]), self._rank(node.output[0]))
        name = self._layer_name(node)
        inputs = [self._in(node, i) for i in node.input]
        out = self._out(node.output[0], name)
        self._add(Layer("Concat", self._lname(out), inputs, [out], {0: axis}))

    def _pool(self, node, pool_type: int) -> None:
        a = _attrs(node)
        if self._rank(node.input[0]) != 4:
            raise self._unsupported(node, "only 2-D pooling")
        if int(a.get("ceil_mode", 0)):
            raise self._unsupported(node, "ceil_mode=1")
        if _decode(a.get("auto_pad", "NOTSET")) not in ("NOTSET", "VALID"):
            raise self._unsupported(node, f"auto_pad={_decode(a['auto_pad'])}")
        if any(d != 1 for d in a.get("dilations", [1, 1])):
            raise self._unsupported(node, "dilated pooling")
        kh, kw = a["kernel_shape"]
        sh, sw = a.get("strides", [1, 1])
        pads = list(a.get("pads", [0, 0, 0, 0]))
        # pad_mode 1 ("valid"): exactly the given pads, floor rounding, as ONNX with ceil_mode=0
        params = {0: pool_type, 1: kw, 11: kh, 2: sw, 12: sh, 3: pads[1], 13: pads[0], 14: pads[3], 15: pads[2],
                  5: 1}
        if pool_type == 1:
            params[6] = int(a.get("count_include_pad", 0))
        name = self._layer_name(node)
        inp = self._in(node, node.input[0])
        out = self._out(node.output[0], name)
        self._add(Layer("Pooling", self._lname(out), [inp], [out], params))

    def _op_MaxPool(self, node) -> None:
        if len(node.output) > 1 and node.output[1]:
            raise self._unsupported(node, "MaxPool indices output")
        self._pool(node, 0)

    def _op_AveragePool(self, node) -> None:
        self._pool(node, 1)

    def _global_pool(self, node, pool_type: int) -> None:
        name = self._layer_name(node)
        inp = self._in(node, node.input[0])
        out = self._out(node.output[0], name)
        # ncnn's global pooling yields a 1-D blob; reshape back to (c,1,1) as ONNX keeps the spatial axes
        pooled = self._unique(out + ".flat")
        self._add(Layer("Pooling", self._lname(pooled), [inp], [pooled], {0: pool_type, 4: 1}))
        self._add(Layer("Reshape", self._lname(out), [pooled], [out], {0: 1, 1: 1, 2: -1}))

    def _op_GlobalAveragePool(self, node) -> None:
        self._global_pool(node, 1)

    def _op_GlobalMaxPool(self, node) -> None:
        self._global_pool(node, 0)

    def _op_Resize(self, node) -> None:
        a = _attrs(node)
        mode = _decode(a.get("mode", "nearest"))
        if mode not in ("nearest", "linear"):
            raise self._unsupported(node, f"mode={mode}")
        ctm = _decode(a.get("coordinate_transformation_mode", "half_pixel"))
        in_shape, out_shape = self.shapes.get(node.input[0]), self.shapes.get(node.output[0])
        if not in_shape or not out_shape or len(in_shape) != 4 or min(out_shape) <= 0:
            raise self._unsupported(node, "needs static 4-D shapes")
        if out_shape[:2] != in_shape[:2]:
            raise self._unsupported(node, "resizes the batch or channel axis")
        params = {0: 1 if mode == "nearest" else 2}
        scales = self.consts.get(node.input[2]) if len(node.input) > 2 and node.input[2] else None
        if scales is not None and scales.size == 4:
            params[1], params[2] = float(scales[2]), float(scales[3])
        else:
            params[3], params[4] = out_shape[2], out_shape[3]
        if mode == "nearest":
            if ctm not in ("asymmetric",) or _decode(a.get("nearest_mode", "round_prefer_floor")) != "floor":
                # ncnn's nearest maps out->in with floor(x * in/out): equal only for these two modes
                if not all(o % i == 0 for o, i in zip(out_shape[2:], in_shape[2:])):
                    raise self._unsupported(node, f"nearest with {ctm} at a non-integer scale")
        else:
            if ctm == "align_corners":
                params[6] = 1
            elif ctm not in ("half_pixel", "pytorch_half_pixel"):
                raise self._unsupported(node, f"linear with {ctm}")
        self._unary(node, "Interp", params)

    def _op_Upsample(self, node) -> None:
        a = _attrs(node)
        mode = _decode(a.get("mode", "nearest"))
        if mode != "nearest":
            raise self._unsupported(node, f"mode={mode}")
        scales = self.consts.get(node.input[1]) if len(node.input) > 1 else np.array(a.get("scales"))
        self._unary(node, "Interp", {0: 1, 1: float(scales[2]), 2: float(scales[3])})

    def _shape_params(self, node, out_name: str) -> dict:
        shape = self.shapes.get(out_name)
        if not shape or min(shape) <= 0:
            raise self._unsupported(node, "output shape not static")
        if shape[0] != 1:
            raise self._unsupported(node, f"moves data into the batch axis (shape {shape})")
        dims = shape[1:]
        if not 1 <= len(dims) <= 4:
            raise self._unsupported(node, f"{len(dims)}-D tensors")
        keys = {1: (0,), 2: (1, 0), 3: (2, 1, 0), 4: (2, 11, 1, 0)}[len(dims)]
        return {k: int(d) for k, d in zip(keys, dims)}

    def _op_Reshape(self, node) -> None:
        self._unary(node, "Reshape", self._shape_params(node, node.output[0]))

    _op_Flatten = _op_Squeeze = _op_Unsqueeze = _op_Reshape

    def _op_Transpose(self, node) -> None:
        rank = self._rank(node.input[0])
        perm = list(_attrs(node).get("perm", range(rank - 1, -1, -1)))
        if perm[0] != 0:
            raise self._unsupported(node, f"perm {perm} moves the batch axis")
        p = tuple(x - 1 for x in perm[1:])
        if not 1 <= len(p) <= 4:
            raise self._unsupported(node, f"{len(p)}-D tensors")
        # ncnn numbers the permutations of its axes in lexicographic order (checked against the runtime)
        order_type = list(itertools.permutations(range(len(p)))).index(p)
        self._unary(node, "Permute", {0: order_type})

    def _op_Split(self, node) -> None:
        a = _attrs(node)
        rank = self._rank(node.input[0])
        axis = int(a.get("axis", 0))
        axis_n = self._ncnn_axis(node, axis, rank)
        sizes = [self.shapes[o][axis] for o in node.output]
        if min(sizes) <= 0:
            raise self._unsupported(node, "split sizes not static")
        name = self._layer_name(node)
        inp = self._in(node, node.input[0])
        outs = [self._out(o, f"{name}.{k}") for k, o in enumerate(node.output)]
        self._add(Layer("Slice", self._lname(name), [inp], outs, {0: [int(s) for s in sizes], 1: axis_n}))

    def _op_Slice(self, node) -> None:
        inputs = [self.consts.get(i) if i else None for i in node.input[1:]]
        if any(v is None for v in inputs[:2]) or any(v is None for k, v in enumerate(inputs) if node.input[k + 1]):
            raise self._unsupported(node, "starts/ends/axes/steps are not constant")
        starts, ends = inputs[0].tolist(), inputs[1].tolist()
        in_shape = self.shapes[node.input[0]]
        rank = len(in_shape)
        axes = inputs[2].tolist() if len(inputs) > 2 and inputs[2] is not None else list(range(len(starts)))
        steps = inputs[3].tolist() if len(inputs) > 3 and inputs[3] is not None else [1] * len(starts)
        if any(s != 1 for s in steps):
            raise self._unsupported(node, f"steps {steps}")
        n_starts, n_ends, n_axes = [], [], []
        for s, e, ax in zip(starts, ends, axes):
            ax = ax + rank if ax < 0 else ax
            dim = in_shape[ax]
            s = min(max(s + dim if s < 0 else s, 0), dim)
            e = min(max(e + dim if e < 0 else e, 0), dim)
            if ax == 0:
                if (s, e) != (0, dim):
                    raise self._unsupported(node, "slices the batch axis")
                continue
            n_starts.append(int(s))
            n_ends.append(int(e))
            n_axes.append(ax - 1)
        self._unary(node, "Crop", {9: n_starts, 10: n_ends, 11: n_axes})

    def _alias(self, node) -> None:
        src = node.input[0]
        if node.output[0] in self.graph_outputs:
            self._unary(node, "Noop")  # keep the graph output's name as a real blob
        else:
            if src in self.consts:
                self.consts[node.output[0]] = self.consts[src]
            else:
                self.blob[node.output[0]] = self._in(node, src)

    _op_Identity = _op_Dropout = _alias


def _insert_splits(layers: list[Layer], unique, lname) -> list[Layer]:
    """Give every blob read by several layers a Split layer, so each blob has exactly one consumer."""
    readers: dict[str, list[tuple[int, int]]] = defaultdict(list)
    for li, layer in enumerate(layers):
        for k, b in enumerate(layer.inputs):
            readers[b].append((li, k))
    out: list[Layer] = []
    for layer in layers:
        out.append(layer)
        for b in layer.outputs:
            uses = readers.get(b, [])
            if len(uses) > 1:
                names = [unique(f"{b}.{k}") for k in range(len(uses))]
                for (li, k), n in zip(uses, names):
                    layers[li].inputs[k] = n
                out.append(Layer("Split", lname(f"split.{b}"), [b], names))
    return out


# ---------------------------------------------------------------------------------------------- writing
def write_param(layers: list[Layer], path: str | Path) -> None:
    blobs = {b for layer in layers for b in layer.outputs}
    text = [str(MAGIC), f"{len(layers)} {len(blobs)}"] + [layer.line() for layer in layers]
    _atomic_write(Path(path), ("\n".join(text) + "\n").encode())


def bin_bytes(layers: list[Layer], fp16: bool = False) -> bytes:
    chunks: list[bytes] = []
    for layer in layers:
        for arr, tagged in layer.weights:
            arr = np.ascontiguousarray(arr, dtype=np.float32).ravel()
            if tagged and fp16:
                if np.abs(arr).max(initial=0) > 65504:
                    raise UserError(f"layer {layer.name}: weights exceed the fp16 range; export with --fp32")
                data = np.uint32(FLAG_FP16).tobytes() + arr.astype("<f2").tobytes()
            elif tagged:
                data = np.uint32(FLAG_FP32).tobytes() + arr.astype("<f4").tobytes()
            else:
                data = arr.astype("<f4").tobytes()
            chunks.append(data + b"\0" * (-len(data) % 4))
    return b"".join(chunks)


def _atomic_write(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_bytes(data)
    tmp.replace(path)


def convert(onnx_path: str | Path, declare_input_shape: bool = False) -> list[Layer]:
    """The ncnn layers of an ONNX file (no files written)."""
    onnx_path = Path(onnx_path)
    return _Converter(load_onnx(onnx_path), onnx_path, declare_input_shape).convert()


def onnx_to_ncnn(onnx_path: str | Path, param_path: str | Path, bin_path: str | Path, fp16: bool = False,
                 extra_bins: dict[str, bool] | None = None, declare_input_shape: bool = False) -> list[Layer]:
    """Write `param_path` and `bin_path` (fp16 convolution weights if fp16) for an ONNX file.

    `extra_bins` maps further .bin paths to their fp16 flag: the same param reads either, since the storage
    type travels in each weight's flag. Returns the layers written.
    """
    layers = convert(onnx_path, declare_input_shape)
    write_param(layers, param_path)
    _atomic_write(Path(bin_path), bin_bytes(layers, fp16))
    for path, half in (extra_bins or {}).items():
        _atomic_write(Path(path), bin_bytes(layers, half))
    return layers

"""The FLOP floor: the model's arithmetic over this CPU's best matrix-multiply rate on the same threads.

Model FLOPs are counted from the ONNX graph, convention: 2 FLOPs per multiply-accumulate of every Conv
(and MatMul/Gemm) node; bias adds, activations, pooling, resizes and concats are not counted (they are a
few percent of YOLOv5s and are memory-bound, not matrix work). YOLOv5s with 4 classes is ~7.9 GMACs =
15.8 GFLOPs at 640x640 by this convention, so the floor is a lower bound no backend can beat with fp32.

The rate is numpy's float32 matmul (OpenBLAS sgemm) of large square matrices, best of a few runs, in a
child process whose BLAS/OpenMP pools are pinned to `threads` before numpy loads.
"""

from __future__ import annotations

import time
from pathlib import Path

from applepheno.bench.harness import run_isolated
from applepheno.errors import UserError

FLOP_CONVENTION = "2 FLOPs per multiply-accumulate of Conv/MatMul/Gemm nodes; other ops not counted"


def _dims(value_info) -> list[int] | None:
    dims = [d.dim_value if d.HasField("dim_value") else None for d in value_info.type.tensor_type.shape.dim]
    return None if any(d is None or d <= 0 for d in dims) else dims


def onnx_macs(onnx_path: str | Path) -> dict:
    """Multiply-accumulates per op type of a static-shape ONNX graph, from its inferred tensor shapes."""
    import onnx

    path = Path(onnx_path)
    if not path.is_file():
        raise UserError(f"{path}: ONNX file not found")
    model = onnx.shape_inference.infer_shapes(onnx.load(str(path)))
    g = model.graph
    shapes = {}
    for vi in list(g.input) + list(g.value_info) + list(g.output):
        d = _dims(vi)
        if d is not None:
            shapes[vi.name] = d
    for init in g.initializer:
        shapes[init.name] = list(init.dims)

    def shape(name: str, node) -> list[int]:
        if name not in shapes:
            raise UserError(f"{path}: no static shape for tensor '{name}' of {node.op_type} node '{node.name}'")
        return shapes[name]

    per_op: dict[str, int] = {}
    for node in g.node:
        if node.op_type == "Conv":
            w = shape(node.input[1], node)  # (M, C/group, kh, kw)
            out = shape(node.output[0], node)  # (N, M, H, W)
            per_out = 1
            for k in w[1:]:
                per_out *= k
            n_out = 1
            for k in out:
                n_out *= k
            macs = n_out * per_out
        elif node.op_type in ("MatMul", "Gemm"):
            a, out = shape(node.input[0], node), shape(node.output[0], node)
            trans_a = any(at.name == "transA" and at.i for at in node.attribute)
            k = a[-2] if trans_a else a[-1]
            n_out = 1
            for v in out:
                n_out *= v
            macs = n_out * k
        else:
            continue
        per_op[node.op_type] = per_op.get(node.op_type, 0) + macs
    total = sum(per_op.values())
    inp = [i for i in g.input if i.name not in {t.name for t in g.initializer}]
    return {"file": str(path), "input_shape": _dims(inp[0]) if inp else None, "macs": total,
            "flops": 2 * total, "gflops": round(2 * total / 1e9, 4), "per_op_macs": per_op,
            "convention": FLOP_CONVENTION}


def _sgemm_child(sizes: list[int], repeats: int) -> dict:
    """Runs in a child with the thread env set: best GFLOP/s of float32 n x n @ n x n per size."""
    import numpy as np

    rng = np.random.default_rng(0)
    out = {}
    for n in sizes:
        a = rng.standard_normal((n, n), dtype=np.float32)
        b = rng.standard_normal((n, n), dtype=np.float32)
        c = np.empty((n, n), np.float32)
        np.matmul(a, b, out=c)  # warm-up: thread pool start, page faults
        best = float("inf")
        for _ in range(repeats):
            t0 = time.perf_counter()
            np.matmul(a, b, out=c)
            best = min(best, time.perf_counter() - t0)
        out[str(n)] = round(2.0 * n**3 / best / 1e9, 2)
    blas = None
    try:
        from threadpoolctl import threadpool_info

        blas = [{k: i.get(k) for k in ("internal_api", "num_threads", "version", "architecture")}
                for i in threadpool_info()]
    except ImportError:
        pass
    return {"gflops_per_size": out, "blas": blas}


def measure_sgemm(threads: int = 2, sizes: tuple[int, ...] = (2048, 3072, 4096), repeats: int = 3) -> dict:
    """This CPU's float32 matmul rate on `threads` threads (GFLOP/s, best size), in a fresh process."""
    iso = run_isolated("applepheno.bench.floor:_sgemm_child", {"sizes": list(sizes), "repeats": repeats},
                       threads=threads)
    per = iso.result["gflops_per_size"]
    best_n = max(per, key=per.get)
    return {"threads": threads, "gflops": per[best_n], "best_size": int(best_n), "gflops_per_size": per,
            "repeats": repeats, "blas": iso.result["blas"],
            "method": f"numpy float32 matmul n x n, best of {repeats} after a warm-up, "
                      f"OMP/OPENBLAS_NUM_THREADS={threads}"}


def floor_ms(model_flops: float, gflops_per_s: float) -> float:
    """The time the model's matrix arithmetic takes at the measured sgemm rate."""
    return model_flops / (gflops_per_s * 1e9) * 1000.0

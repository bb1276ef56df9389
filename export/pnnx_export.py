"""pnnx (Tencent's PyTorch -> NCNN converter, PyPI `pnnx`) as the peer of our emitter.

pnnx takes a TorchScript file: we trace the model, run the pnnx binary shipped in the wheel with
`inputshape=[1,3,H,W]` and keep only its ncnn .param/.bin. pnnx names the blobs in0 and out0..out2, so a
sidecar beside its files records those names; the device runtime can then load pnnx's model like ours.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path

import torch

from applepheno.errors import UserError
from applepheno.export.onnx_export import model_info, write_sidecar


class _TupleOut(torch.nn.Module):
    """The model with a tuple output: the tracer and pnnx handle tuples, not lists."""

    def __init__(self, model: torch.nn.Module):
        super().__init__()
        self.m = model

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return tuple(self.m(x))


def export_pnnx(model, out_dir: str | Path, imgsz: tuple[int, int] = (640, 640), stem: str = "model",
                fp16: bool = True) -> Path:
    """Write out_dir/<stem>.param, .bin and .yaml produced by pnnx for `model`; returns the sidecar path."""
    import pnnx

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    h, w = int(imgsz[0]), int(imgsz[1])
    with tempfile.TemporaryDirectory(prefix="pnnx-") as tmp:
        tmp = Path(tmp)
        with torch.no_grad():
            traced = torch.jit.trace(_TupleOut(model.eval()).eval(), torch.zeros(1, 3, h, w), strict=False)
        traced.save(str(tmp / "model.pt"))
        cmd = [pnnx.EXEC_PATH, str(tmp / "model.pt"), f"inputshape=[1,3,{h},{w}]",
               f"ncnnparam={tmp / 'model.ncnn.param'}", f"ncnnbin={tmp / 'model.ncnn.bin'}",
               f"pnnxparam={tmp / 'model.pnnx.param'}", f"pnnxbin={tmp / 'model.pnnx.bin'}",
               f"pnnxpy={tmp / 'model_pnnx.py'}", f"pnnxonnx={tmp / 'model.pnnx.onnx'}",
               f"ncnnpy={tmp / 'model_ncnn.py'}", f"fp16={int(fp16)}"]
        run = subprocess.run(cmd, cwd=tmp, capture_output=True, text=True)
        if run.returncode != 0 or not (tmp / "model.ncnn.param").is_file():
            tail = (run.stderr or run.stdout).strip().splitlines()[-3:]
            raise UserError(f"pnnx failed (exit {run.returncode}): {' | '.join(tail)}")
        shutil.move(tmp / "model.ncnn.param", out_dir / f"{stem}.param")
        shutil.move(tmp / "model.ncnn.bin", out_dir / f"{stem}.bin")
    info = model_info(model, (h, w))
    info.input_blob = "in0"
    info.output_blobs = [f"out{k}" for k in range(len(info.strides))]
    return write_sidecar(out_dir / f"{stem}.yaml", info,
                         {"ncnn_param": f"{stem}.param", "ncnn_bin": f"{stem}.bin", "producer": "pnnx"})

"""One export: checkpoint -> ONNX -> our NCNN files (fp32 and fp16 weights) -> sidecar, optionally pnnx's too.

Files in the output folder, for a checkpoint `<stem>.pt`:
    <stem>.onnx  <stem>.param  <stem>.bin  and the other-precision weights  <stem>.fp16.bin | <stem>.fp32.bin
    <stem>.yaml  the sidecar (files: onnx, ncnn_param, ncnn_bin, ncnn_bin_fp32, ncnn_bin_fp16)
    <stem>.any.onnx  with `any_shape_onnx` (two-pass models): the same network with a symbolic input height
                 and width, for onnxruntime (files: onnx_any_shape)
    pnnx/<stem>.param  pnnx/<stem>.bin  pnnx/<stem>.yaml  (with --pnnx)
The one .param reads either .bin: the storage type travels in each weight's flag.
"""

from __future__ import annotations

from pathlib import Path

from applepheno.export.ncnn_emitter import onnx_to_ncnn
from applepheno.export.onnx_export import export_onnx, load_model, model_info, write_sidecar


def export_ncnn(checkpoint_or_model, out_dir: str | Path, imgsz: tuple[int, int] = (640, 640), fp16: bool = True,
                with_pnnx: bool = False, stem: str | None = None, any_shape_onnx: bool = False) -> Path:
    """Export everything into out_dir; returns the sidecar path."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if stem is None:
        stem = Path(checkpoint_or_model).stem if isinstance(checkpoint_or_model, (str, Path)) else "model"
    model = load_model(checkpoint_or_model)
    onnx_path = export_onnx(model, out_dir / f"{stem}.onnx", imgsz)
    other = out_dir / f"{stem}.{'fp32' if fp16 else 'fp16'}.bin"
    main_bin = out_dir / f"{stem}.bin"
    onnx_to_ncnn(onnx_path, out_dir / f"{stem}.param", main_bin, fp16=fp16, extra_bins={other: not fp16})
    files = {"onnx": onnx_path.name, "ncnn_param": f"{stem}.param", "ncnn_bin": main_bin.name,
             "ncnn_bin_fp32": (other if fp16 else main_bin).name, "ncnn_bin_fp16": (main_bin if fp16 else other).name}
    if any_shape_onnx:
        files["onnx_any_shape"] = export_onnx(model, out_dir / f"{stem}.any.onnx", imgsz, any_shape=True,
                                              sidecar=False).name
    sidecar = write_sidecar(out_dir / f"{stem}.yaml", model_info(model, imgsz), files)
    if with_pnnx:
        from applepheno.export.pnnx_export import export_pnnx

        export_pnnx(model, out_dir / "pnnx", imgsz, stem=stem, fp16=fp16)
    return sidecar

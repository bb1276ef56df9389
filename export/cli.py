"""`applepheno export onnx|ncnn|verify`: export a checkpoint and prove the NCNN files in the ncnn runtime."""

from __future__ import annotations

import argparse
from pathlib import Path

from applepheno.errors import UserError


def _imgsz(values: list[int] | None, weights: Path) -> tuple[int, int]:
    if not values:  # the input the checkpoint was trained and validated at
        from applepheno.train.model import checkpoint_input_hw, read_checkpoint

        return checkpoint_input_hw(read_checkpoint(weights))
    if len(values) == 1:
        return values[0], values[0]
    if len(values) == 2:
        return values[0], values[1]
    raise UserError(f"--imgsz {' '.join(map(str, values))}: give one size or HEIGHT WIDTH")


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--weights", required=True, type=Path, help="checkpoint (.pt) written by applepheno train")
    p.add_argument("--out", required=True, type=Path, help="output folder")
    p.add_argument("--imgsz", nargs="+", type=int, default=None, metavar="N",
                   help="network input: one size or HEIGHT WIDTH (default: the checkpoint's training input)")


def register(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="export_command", metavar="{onnx,ncnn,verify}", required=True)
    p = sub.add_parser("onnx", help="checkpoint -> simplified ONNX + sidecar")
    _add_common(p)
    p.add_argument("--opset", type=int, default=13, help="ONNX opset, 12..17 (default 13)")
    p.set_defaults(func=run_onnx)

    p = sub.add_parser("ncnn", help="checkpoint -> ONNX -> our NCNN .param/.bin (+ pnnx's with --pnnx)")
    _add_common(p)
    prec = p.add_mutually_exclusive_group()
    prec.add_argument("--fp16", dest="fp16", action="store_true", default=True,
                      help="main .bin holds fp16 convolution weights (default; an fp32 .bin is written too)")
    prec.add_argument("--fp32", dest="fp16", action="store_false", help="main .bin holds fp32 weights")
    p.add_argument("--pnnx", action="store_true", help="also convert with pnnx into OUT/pnnx/ (for bench)")
    p.add_argument("--two-pass", nargs="?", const="tree", choices=["tree", "frame"], default=None,
                   help="mark the model for two-pass detection on the device (a 640x480 whole view for the tree, "
                        "1280-scale windows for the rest, over its canopy (tree, the default) or the whole frame: "
                        "device/detect/two_pass.py); for a model trained on 640 px views and 1280-scale windows "
                        "(python -m applepheno.train.mix)")
    p.set_defaults(func=run_ncnn)

    p = sub.add_parser("verify", help="ncnn vs onnxruntime parity of an exported model; exit 1 on failure")
    p.add_argument("model", type=Path, help="export folder (or its sidecar .yaml)")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--conf", type=float, default=0.25, help="confidence threshold of the fp16 box check")
    p.add_argument("--images", nargs="*", type=Path, default=None,
                   help="images for the image checks (default: simulator renders, else shared photos)")
    p.set_defaults(func=run_verify)


def run_onnx(args: argparse.Namespace) -> int:
    from applepheno.export.onnx_export import export_onnx

    hw = _imgsz(args.imgsz, args.weights)
    path = export_onnx(args.weights, args.out / f"{args.weights.stem}.onnx", hw, opset=args.opset)
    print(f"wrote {path} and {path.with_suffix('.yaml').name}")
    return 0


def run_ncnn(args: argparse.Namespace) -> int:
    from applepheno.export.build import export_ncnn

    hw = _imgsz(args.imgsz, args.weights)
    sidecar = export_ncnn(args.weights, args.out, hw, fp16=args.fp16, with_pnnx=args.pnnx,
                          any_shape_onnx=bool(args.two_pass))
    if args.two_pass:
        from applepheno.device.detect.two_pass import TwoPassSettings, mark_sidecar

        frame = args.two_pass == "frame"  # the whole frame in one fine window, as one 1280 pass sees it
        mark_sidecar(sidecar, TwoPassSettings(region=args.two_pass, window_px=1280 if frame else 640))
    stem = sidecar.stem
    names = [f"{stem}.onnx", f"{stem}.param", f"{stem}.bin", f"{stem}.{'fp32' if args.fp16 else 'fp16'}.bin",
             sidecar.name] + ([f"{stem}.any.onnx"] if args.two_pass else []) + (
             [f"pnnx/{stem}.param", f"pnnx/{stem}.bin"] if args.pnnx else [])
    print(f"wrote into {args.out}: {', '.join(names)}")
    return 0


def run_verify(args: argparse.Namespace) -> int:
    from applepheno.export.verify import verify_ncnn

    report = verify_ncnn(args.model, images=args.images, threads=args.threads, conf_thres=args.conf)
    print(report.table())
    return 0 if report.ok else 1

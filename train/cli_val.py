"""`applepheno val`: precision, recall, AP@0.5 per class, mAP@0.5 and mAP@0.5:0.95 of a checkpoint."""

from __future__ import annotations

import argparse


def register(parser: argparse.ArgumentParser) -> None:
    a = parser.add_argument
    a("--weights", required=True, help="checkpoint (best.pt / last.pt / a stripped fp16 file)")
    a("--data", required=True, help="dataset folder holding data.yaml (or the data.yaml itself)")
    a("--imgsz", type=int, help="input size (default: the checkpoint's training size)")
    a("--conf", type=float, default=0.001, help="NMS confidence threshold (default 0.001, for mAP)")
    a("--iou", type=float, default=0.6, help="NMS IoU threshold (default 0.6)")
    a("--rect", action=argparse.BooleanOptionalAction, default=None,
      help="with --imgsz: letterbox to the photos' aspect (--rect) or a square (--no-rect); default: as the "
           "checkpoint was trained (score a 640 px square fine-tune on 1280x960 photos with --imgsz 1280 --rect)")
    a("--max-det", type=int, default=300)
    a("--batch", type=int, default=8)
    a("--split", default="val", choices=["train", "val"], help="which split of data.yaml to score")
    a("--device", default="cpu")
    a("--trunk-stack", default="retile", choices=["retile", "raw"],
      help="trunk boxes: re-tile each stack into evenly spaced sections (default) or score the raw boxes")
    a("--pr-plot", help="also write the per-class P-R curves to this PNG")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from applepheno.device.detect.trunk_stack import TrunkStackSettings
    from applepheno.train.train import select_device
    from applepheno.train.val import NmsSettings, format_metrics, run_val

    nms = NmsSettings(conf_thres=args.conf, iou_thres=args.iou, max_det=args.max_det,
                      trunk_stack=TrunkStackSettings() if args.trunk_stack == "retile" else None)
    device = select_device(args.device)
    m = run_val(args.weights, args.data, args.imgsz, args.batch, nms, str(device), args.split, rect=args.rect)
    print(format_metrics(m, nms))
    if args.pr_plot:
        from applepheno.train.plots import plot_pr_curves

        plot_pr_curves(m, args.pr_plot, title=f"P-R curves, {args.weights}")
        print(f"P-R curves: {args.pr_plot}")
    return 0

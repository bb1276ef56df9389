"""`applepheno train`: train the YOLOv5 detector on an Ultralytics YOLO dataset.

    applepheno train --data DATASET [--epochs 100] [--imgsz 640] [--batch 4] [--variant s] [--name NAME]
    applepheno train --data ORIGINALS --paper-augment     # build the paper's 1200-image split first
    applepheno train --resume runs/train/NAME/weights/last.pt [--epochs MORE]
    torchrun --nproc_per_node 2 -m applepheno train --data DATASET ...   # DDP
"""

from __future__ import annotations

import argparse
from pathlib import Path

from applepheno.errors import UserError


def register(parser: argparse.ArgumentParser) -> None:
    a = parser.add_argument
    a("--data", help="dataset folder holding data.yaml (or the data.yaml itself)")
    a("--epochs", type=int, help="number of epochs (default 100; with --resume: the saved value)")
    a("--imgsz", type=int, help="input size in px: the square's side, or the long side with --rect (default 640)")
    a("--rect", action="store_true", default=None,
      help="non-square input: the images' aspect with long side imgsz (960x736 for 3:4 photos at 960); no mosaic")
    a("--batch", type=int, help="batch size per process (default: the hyp file's, 4 as in Table 1)")
    a("--variant", choices=["n", "s", "m", "l", "x"], help="model scale (default s)")
    a("--cfg", dest="model_yaml", help="model YAML (default train/yolov5s.yaml)")
    a("--anchor-scale", type=float,
      help="multiply the YAML's anchors (default 1; 4/3 fine-tunes a 960 px model at 1280: same anchor ratios)")
    a("--hyp", help="hyperparameter YAML (default train/hyp.paper.yaml)")
    a("--hyp-set", nargs="+", metavar="KEY=VALUE", default=None,
      help="override hyperparameters, e.g. --hyp-set mosaic=1.0 fliplr=0.5 hsv_v=0.4")
    a("--cos-lr", action="store_true", default=None, help="cosine lr decay instead of linear")
    a("--device", help="'' (CUDA if present, else CPU), cpu, 0, cuda:1")
    a("--workers", type=int, help="data loader processes (default 2)")
    a("--amp", choices=["auto", "fp16", "bf16", "off"],
      help="mixed precision (default auto: fp16 on CUDA, bf16 on a CPU with native bf16, else fp32)")
    a("--threads", type=int, help="torch CPU threads (default: torch's choice; 1 is faster on a busy shared CPU)")
    a("--no-cache", dest="cache", action="store_false", default=None, help="do not keep images in RAM")
    a("--project", help="parent folder of runs (default runs/train)")
    a("--name", help="run name: outputs go to PROJECT/NAME (default exp; numbered when taken)")
    a("--exist-ok", action="store_true", default=None, help="reuse PROJECT/NAME instead of numbering")
    a("--seed", type=int, help="random seed (default 0)")
    a("--weights", help="initialise from this checkpoint's weights (fine-tuning)")
    a("--resume", metavar="LAST_PT", help="continue the run of this weights/last.pt in its own folder")
    a("--paper-augment", action="store_true",
      help="treat --data as originals: materialise the paper's augmented split (train/augment.py) and train on it")
    a("--augment-out", help="folder for --paper-augment (default: DATA_paper beside DATA)")
    parser.set_defaults(func=run)


def parse_hyp_set(items: list[str] | None) -> dict:
    out = {}
    for item in items or []:
        if "=" not in item:
            raise UserError(f"--hyp-set {item}: expected KEY=VALUE")
        k, v = item.split("=", 1)
        out[k.strip()] = v.strip()
    return out


def run(args: argparse.Namespace) -> int:
    from applepheno.train import train as T
    from applepheno.train.data import find_data_yaml

    keys = ("epochs", "imgsz", "rect", "batch", "variant", "model_yaml", "anchor_scale", "hyp", "cos_lr", "device",
            "workers", "threads", "cache", "project", "name", "exist_ok", "seed", "weights", "amp")
    given = {k: getattr(args, k) for k in keys}
    hyp_set = parse_hyp_set(args.hyp_set)
    if args.resume:
        overrides = {k: given[k] for k in ("epochs", "device", "workers", "threads", "amp")}
        cfg = T.config_for_resume(args.resume, overrides)
        T.train(cfg, resume=args.resume)
        return 0
    if not args.data:
        raise UserError("--data is required (a dataset folder with data.yaml), or --resume LAST_PT")
    data = Path(args.data)
    if args.paper_augment:
        from applepheno.train.augment import materialise_paper_dataset

        find_data_yaml(data)
        out = Path(args.augment_out) if args.augment_out else data.resolve().with_name(data.resolve().name + "_paper")
        if (out / "data.yaml").exists():
            print(f"using the existing augmented dataset {out}")
        else:
            materialise_paper_dataset(data, out, seed=given["seed"] or 0)
        data = out
    data_yaml = find_data_yaml(data).resolve()
    fields = {k: v for k, v in given.items() if v is not None}
    for k in ("model_yaml", "hyp", "weights"):
        if k in fields:
            fields[k] = str(Path(fields[k]).resolve())
    cfg = T.TrainConfig(data=str(data_yaml), hyp_set=hyp_set, **fields)
    cfg.project = str(Path(cfg.project).resolve())
    T.train(cfg)
    return 0

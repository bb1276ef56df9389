"""`applepheno measure`: the five phenotypes of one recorded pair or a folder of them."""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from applepheno.errors import UserError

DEFAULT_MODEL = Path(__file__).resolve().parents[2] / "models" / "yolov5s-apple.yaml"


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("paths", nargs="+", metavar="PATH",
                        help="a pair folder (main.jpg + ultrawide.jpg [+ capture.json]), a folder of pair folders, "
                             "or two photo files")
    parser.add_argument("--out", type=Path, required=True, help="results CSV (per tree); *_fruits.csv and "
                        "*_trees/<tree>.json are written beside it")
    parser.add_argument("--phone", help="phone profile name or YAML path (default: from EXIF Make/Model)")
    parser.add_argument("--baseline-mm", type=float, help="baseline for a phone without a profile (EXIF-only mode)")
    parser.add_argument("--model", type=Path, default=DEFAULT_MODEL,
                        help="detector sidecar YAML (default: %(default)s)")
    parser.add_argument("--backend", choices=["ncnn", "onnxruntime", "opencv"], default="ncnn")
    parser.add_argument("--int8", type=Path, metavar="SIDECAR",
                        help="int8 detector written by `applepheno bench` (used only if its mAP check passed)")
    parser.add_argument("--threads", type=int, help="detector threads per worker (default: the cores shared "
                        "out among --workers, at least 1; 2 in one process)")
    parser.add_argument("--conf", type=float, default=0.25, help="detection confidence threshold")
    parser.add_argument("--nms", choices=["merge", "greedy"], default=None,
                        help="merge: each kept box is the score-weighted mean of the boxes it suppressed "
                             "(YOLOv5's merge-NMS, the default); greedy: the top box as it is")
    parser.add_argument("--trunk-stack", choices=["raw", "retile"], default="raw",
                        help="trunk boxes: the detector's own (default) or each stack re-tiled into evenly spaced "
                             "sections, as validation lays its first lattice (reads the trunk worse)")
    parser.add_argument("--mode", choices=["fast", "paper"], default="fast",
                        help="virtual focal: fast (working focal, reduced decode) or paper (VFSF at full resolution)")
    parser.add_argument("--trunk-method", choices=["box-solve", "paper-cos"], default="box-solve",
                        help="diameter of a leaning trunk: solve the box for d (default) or the paper's width*cos(a)")
    parser.add_argument("--tree-depth", choices=["trunk", "whole-tree"], default="trunk",
                        help="depth for tree height: the trunk/graft matches (default) or the whole-tree box's match")
    parser.add_argument("--tree-top", choices=["stereo", "stereo-edge", "box"], default="stereo",
                        help="tree height's top: the first row of the whole-tree box at the stem's disparity "
                             "(default; held in landscape, refined to the first textured row of its patches), that "
                             "row refined however the phone was held, or the box's own top")
    parser.add_argument("--tree-base", choices=["stereo", "stereo-pixels", "box"], default="stereo",
                        help="tree height's bottom: where the stem meets the ground plane of the pair (default; the "
                             "box's bottom where the disparities are too coarse; held in landscape, the plane "
                             "refined on the photos' pixels), that plane refined however the phone was held, or the "
                             "whole-tree box's bottom")
    parser.add_argument("--no-depth-check", action="store_true",
                        help="keep parts of the target box that are not at the target tree's depth (by default they "
                             "are dropped, see the per-tree JSON's 'target')")
    parser.add_argument("--no-centre-stem", action="store_true",
                        help="keep the detector's whole-tree box even when it misses the stem nearest the centre of "
                             "the view, and the trunk and graft boxes of other columns in it (by default the box is "
                             "moved onto that stem and the others' are dropped; the per-tree JSON's 'centre_stem' "
                             "and 'other_stems' say when)")
    parser.add_argument("--graft-width", choices=["narrower", "box", "edges"], default="narrower",
                        help="ground diameter from the graft box's width, the silhouette edges, or the narrower "
                             "of the two (default: both err wide with a detector)")
    parser.add_argument("--fruit-size", choices=["outline", "box"], default="outline",
                        help="fruit diameters from the ellipse fitted to each fruit's rim in the main photo, the box "
                             "standing in (flagged fallback:box) where no rim is found; or from the box (the paper)")
    parser.add_argument("--no-ground-posture", action="store_true",
                        help="without capture.json's gravity, measure height in the plane facing the camera (the "
                             "paper's way) instead of along the 'down' of the ground plane seen by the pair")
    parser.add_argument("--calib", type=Path, help="per-unit calibration YAML from `applepheno calibrate`")
    parser.add_argument("--self-calibrate", action="store_true", help="refine the ultra-wide rotation per pair")
    parser.add_argument("--no-capture", action="store_true", help="ignore capture.json (use the profile only)")
    parser.add_argument("--overlay", type=Path, help="write the main photo with boxes and sizes to this folder")
    parser.add_argument("--table", action="store_true", help="print the phenotypes table when done")
    parser.add_argument("--workers", type=int, default=1,
                        help="local worker processes, one pair at a time each (default 1: this process)")
    parser.add_argument("--dask", "--scheduler", dest="dask", metavar="ADDRESS",
                        help="send the pairs to this Dask distributed scheduler (tcp://host:8786); the workers "
                             "must see the pair paths, the driver writes every output file")
    parser.add_argument("--force", action="store_true",
                        help="measure every tree again, even those an earlier run measured with the same "
                             "model, calibration and options")
    parser.add_argument("--report", type=Path, metavar="DIR", help="write the HTML report to this folder")
    parser.set_defaults(func=run)


def _pairs(paths: list[str]) -> list[Path | tuple[str, str]]:
    from applepheno.device.capture.pair import find_pairs

    if len(paths) == 2 and all(Path(p).is_file() for p in paths):
        return [(paths[0], paths[1])]
    out: list[Path | tuple[str, str]] = []
    for p in paths:
        path = Path(p)
        if not path.exists():
            raise UserError(f"{path}: no such file or folder")
        if path.is_file():
            raise UserError(f"{path}: give a pair folder, a folder of pairs, or exactly two photo files")
        found = find_pairs(path)
        if not found:
            raise UserError(f"{path}: no recorded pair here (a pair folder holds main.jpg and ultrawide.jpg)")
        out.extend(found)
    return out


def _name(item: Path | tuple[str, str]) -> str:
    return Path(item[0]).stem if isinstance(item, tuple) else Path(item).name


def _settings(args: argparse.Namespace):
    from applepheno.device.batch import BatchSettings

    threads = args.threads
    if threads is None:
        threads = 2 if args.workers <= 1 and not args.dask else max(1, (os.cpu_count() or 2) // max(args.workers, 1))
    return BatchSettings(
        model=str(args.model), backend=args.backend, int8=str(args.int8) if args.int8 else None, threads=threads,
        conf=args.conf, nms=args.nms, trunk_stack=args.trunk_stack, mode=args.mode, trunk_method=args.trunk_method,
        tree_depth=args.tree_depth, tree_top=args.tree_top, tree_base=args.tree_base,
        depth_check=not args.no_depth_check, graft_width=args.graft_width, ground_posture=not args.no_ground_posture,
        centre_stem=not args.no_centre_stem, fruit_size=args.fruit_size,
        calib=str(args.calib) if args.calib else None, self_calibrate=args.self_calibrate,
        use_capture=not args.no_capture, phone=args.phone, baseline_mm=args.baseline_mm,
        overlay=args.overlay is not None)


def run(args: argparse.Namespace) -> int:
    from applepheno.device import batch

    if args.out.suffix.lower() != ".csv":
        raise UserError(f"{args.out}: --out must name a .csv file")
    if args.workers < 1:
        raise UserError(f"--workers {args.workers}: give 1 or more")
    items = batch.unique_names(_pairs(args.paths), _name)
    settings = _settings(args)
    # A missing model or calibration is one clear error before any tree, not one failure per tree;
    # in one process the detector built here is the one that measures.
    batch.worker_tools(settings)
    summary = batch.run_batch(items, settings, args.out, workers=args.workers, dask=args.dask, force=args.force,
                              overlay_dir=args.overlay)
    where = f" (overlays in {args.overlay})" if args.overlay else ""
    print(f"{summary.line()} -> {args.out}{where}")
    if args.table:
        print(format_table(summary.rows))
    if args.report:
        from applepheno.device.report import build_report

        page = build_report(args.out, args.report, overlay_dir=args.overlay)
        print(f"report -> {page}")
    return 0 if summary.ok else 1


def format_table(rows: list[dict]) -> str:
    head = f"{'tree':<14}{'trunk mm':>10}{'ground mm':>11}{'height mm':>11}{'fruit':>7}{'fruit h/v mm':>16}  flags"
    lines = [head, "-" * len(head)]
    for r in rows:
        if r["status"] == "failed":
            lines.append(f"{r['tree']:<14}  failed: {r['error']}")
            continue
        hv = f"{r['fruit_horizontal_mean_mm'] or '-'}/{r['fruit_vertical_mean_mm'] or '-'}"
        lines.append(f"{r['tree']:<14}{r['trunk_diameter_mm'] or '-':>10}{r['ground_diameter_mm'] or '-':>11}"
                     f"{r['tree_height_mm'] or '-':>11}{r['n_fruit']:>7}{hv:>16}  {r['flags']}")
    return "\n".join(lines)

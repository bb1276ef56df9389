"""`applepheno measure`: the five phenotypes of one recorded pair or a folder of them."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from applepheno.errors import UserError

DEFAULT_MODEL = Path(__file__).resolve().parents[1] / "models" / "yolov5s-apple.yaml"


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
    parser.add_argument("--threads", type=int, default=2)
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
    parser.add_argument("--tree-top", choices=["stereo", "box"], default="stereo",
                        help="tree height's top: the first row of the whole-tree box at the stem's disparity "
                             "(default) or the box's own top")
    parser.add_argument("--graft-width", choices=["narrower", "box", "edges"], default="narrower",
                        help="ground diameter from the graft box's width, the silhouette edges, or the narrower "
                             "of the two (default: both err wide with a detector)")
    parser.add_argument("--calib", type=Path, help="per-unit calibration YAML from `applepheno calibrate`")
    parser.add_argument("--self-calibrate", action="store_true", help="refine the ultra-wide rotation per pair")
    parser.add_argument("--no-capture", action="store_true", help="ignore capture.json (use the profile only)")
    parser.add_argument("--overlay", type=Path, help="write the main photo with boxes and sizes to this folder")
    parser.add_argument("--table", action="store_true", help="print the phenotypes table when done")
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


def run(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from applepheno.device.detect.detector import load_detector
    from applepheno.device.measure import results as res
    from applepheno.device.measure.phenotypes import MeasureOptions
    from applepheno.device.pipeline import PipelineOptions, run_pair

    if args.out.suffix.lower() != ".csv":
        raise UserError(f"{args.out}: --out must name a .csv file")
    pairs = _pairs(args.paths)
    calibration = None
    if args.calib:
        from applepheno.device.stereo.calibration import load_calibration

        calibration = load_calibration(args.calib)
    if args.int8:
        from applepheno.device.detect.int8 import load_int8_detector

        detector = load_int8_detector(args.int8, threads=args.threads, conf_thres=args.conf)
    else:
        detector = load_detector(args.model, backend=args.backend, threads=args.threads, conf_thres=args.conf)
    if args.nms is not None:
        detector.merge_nms = args.nms == "merge"
    if args.trunk_stack == "retile":
        from applepheno.device.detect.trunk_stack import TrunkStackSettings

        # One box per section: the alternative lattices only help validation's ranking.
        detector.trunk_stack = TrunkStackSettings(alternate=0.0)
    opts = PipelineOptions(mode=args.mode, use_capture=not args.no_capture, calibration=calibration,
                           self_calibrate=args.self_calibrate,
                           measure=MeasureOptions(trunk_method=args.trunk_method, tree_depth=args.tree_depth,
                                                  graft_width=args.graft_width, tree_top=args.tree_top))
    rows, fruits, failed = [], [], 0
    for item in tqdm(pairs, desc="measuring", unit="tree", disable=len(pairs) < 2 or not sys.stderr.isatty()):
        name = _name(item)
        try:
            result = run_pair(item, detector, opts, phone=args.phone, baseline_mm=args.baseline_mm)
        except UserError as exc:
            failed += 1
            print(f"applepheno measure: {name}: {exc}", file=sys.stderr)
            rows.append(res.tree_row(name, None, str(exc)))
            continue
        except Exception as exc:  # noqa: BLE001 - a batch goes on past a bad item and reports it
            failed += 1
            print(f"applepheno measure: {name}: unexpected {type(exc).__name__}: {exc}", file=sys.stderr)
            rows.append(res.tree_row(name, None, f"{type(exc).__name__}: {exc}"))
            continue
        d = result.as_dict()
        res.write_tree_json(args.out, name, d)
        rows.append(res.tree_row(name, d))
        fruits.extend(res.fruit_rows(name, d))
        for flag in d["flags"]:
            print(f"applepheno measure: {name}: {flag}", file=sys.stderr)
        if args.overlay:
            from applepheno.device.capture.pair import load_images
            from applepheno.device.measure.overlay import draw_overlay, write_overlay

            main_img, _, main_dec, _ = load_images(result.pair, main_reduce=4, uw_reduce=8)
            scale = main_dec.focal_px / result.pair.main.intrinsics.focal_px
            write_overlay(args.overlay / f"{name}.jpg", draw_overlay(main_img, d, scale))
    res.write_tables(args.out, rows, fruits)
    ok = len(rows) - failed
    where = f" (overlays in {args.overlay})" if args.overlay else ""
    print(f"{ok} of {len(rows)} trees measured -> {args.out}{where}")
    if args.table:
        print(format_table(rows))
    return 1 if failed else 0


def format_table(rows: list[dict]) -> str:
    head = f"{'tree':<14}{'trunk mm':>10}{'ground mm':>11}{'height mm':>11}{'fruit':>7}{'fruit h/v mm':>16}  flags"
    lines = [head, "-" * len(head)]
    for r in rows:
        if r["status"] != "ok":
            lines.append(f"{r['tree']:<14}  failed: {r['error']}")
            continue
        hv = f"{r['fruit_horizontal_mean_mm'] or '-'}/{r['fruit_vertical_mean_mm'] or '-'}"
        lines.append(f"{r['tree']:<14}{r['trunk_diameter_mm'] or '-':>10}{r['ground_diameter_mm'] or '-':>11}"
                     f"{r['tree_height_mm'] or '-':>11}{r['n_fruit']:>7}{hv:>16}  {r['flags']}")
    return "\n".join(lines)

"""`applepheno evaluate`: measured phenotypes against ground truth, as the paper's Table 3."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("results", type=Path, help="results CSV written by `applepheno measure`")
    parser.add_argument("--truth", type=Path, required=True,
                        help="folder of pair folders holding truth.json (as written by `applepheno sim pairs`)")
    parser.add_argument("--iou", type=float, default=0.5, help="IoU for matching measured to true fruit")
    parser.add_argument("--min-visible", type=float, default=0.4,
                        help="true fruit less visible than this are not expected to be found")
    parser.add_argument("--plots", type=Path, help="scatter plot PNG (default: beside the results CSV)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from applepheno.device.measure.evaluate import evaluate, format_table3, report_json, scatter_plots
    from applepheno.device.measure.results import write_atomic

    report = evaluate(args.results, args.truth, args.iou, args.min_visible)
    print(format_table3(report))
    png = scatter_plots(report, args.plots or args.results.with_name(args.results.stem + "_scatter.png"))
    out_json = args.results.with_name(args.results.stem + "_evaluation.json")
    write_atomic(out_json, json.dumps(report_json(report), indent=1))
    print(f"scatter plots -> {png}; figures -> {out_json}")
    return 0

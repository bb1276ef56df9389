"""`applepheno report`: a static HTML report of a results CSV, one folder that opens from disk."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("results", type=Path, help="results CSV written by `applepheno measure`")
    parser.add_argument("--out", type=Path, required=True, help="report folder (gets index.html)")
    parser.add_argument("--overlay", type=Path,
                        help="the overlays' folder (default: the one `measure` recorded in the manifest)")
    parser.add_argument("--truth", type=Path,
                        help="folder of pair folders with truth.json: adds the scatter plots and Table 3")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from applepheno.device.report import build_report

    page = build_report(args.results, args.out, overlay_dir=args.overlay, truth=args.truth)
    print(f"report -> {page}")
    return 0

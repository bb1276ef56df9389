"""`applepheno report`: a static HTML report of a results CSV, one folder that opens from disk."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("results", type=Path, help="results CSV written by `applepheno measure`")
    parser.add_argument("--out", type=Path, required=True, help="report folder (gets index.html)")
    parser.add_argument("--overlay", type=Path,
                        help="the overlays' folder (default: the one `measure` recorded in the manifest)")
    parser.add_argument("--truth", type=Path,
                        help="folder of pair folders with truth.json: adds the scatter plots and Table 3")
    parser.add_argument("--screenshot", type=Path, metavar="PNG",
                        help="also save a full-page screenshot taken in headless Chromium (needs playwright and "
                             "a chromium at --chromium)")
    parser.add_argument("--chromium", default="/usr/bin/chromium", help="browser for --screenshot (%(default)s)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from applepheno.device.report import build_report

    page = build_report(args.results, args.out, overlay_dir=args.overlay, truth=args.truth)
    print(f"report -> {page}")
    if args.screenshot:
        from applepheno.device.report import screenshot

        errors = screenshot(page, args.screenshot, args.chromium)
        for e in errors:
            print(f"applepheno report: console error in {page}: {e}", file=sys.stderr)
        print(f"screenshot -> {args.screenshot}")
        return 1 if errors else 0
    return 0

"""The `applepheno` command: one entry point, subcommands loaded lazily.

Each subcommand lives next to the code it drives and exposes `register(subparsers)`.
Loading is lazy so that device commands never import torch.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from applepheno.errors import UserError

# name -> (module, one-line help). Keep the help here so `applepheno --help` imports nothing heavy.
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "profile": ("applepheno.device.cli.profile", "list or show phone profiles"),
    "pair": ("applepheno.device.cli.pair", "inspect a recorded camera pair"),
    "measure": ("applepheno.device.cli.measure", "measure the five phenotypes of recorded pairs"),
    "evaluate": ("applepheno.device.cli.evaluate", "compare measured phenotypes with ground truth"),
    "report": ("applepheno.device.cli.report", "write a static HTML report of measured trees"),
    "calibrate": ("applepheno.device.cli.calibrate", "estimate a phone's camera-pair calibration"),
    "sim": ("applepheno.sim.cli", "render synthetic orchard pairs and datasets"),
    "train": ("applepheno.train.cli", "train the YOLOv5s detector"),
    "val": ("applepheno.train.cli_val", "validate a detector checkpoint (mAP)"),
    "export": ("applepheno.export.cli", "export a checkpoint to ONNX / NCNN and verify it"),
    "bench": ("applepheno.bench.cli", "run the benchmarks"),
}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(prog="applepheno", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    wanted = argv[0] if argv and argv[0] in SUBCOMMANDS else None
    for name, (module, help_text) in SUBCOMMANDS.items():
        if name == wanted:
            try:
                mod = importlib.import_module(module)
            except ModuleNotFoundError as exc:
                print(f"applepheno {name}: not available ({exc})", file=sys.stderr)
                return 2
            mod.register(sub.add_parser(name, help=help_text, description=help_text))
        else:
            sub.add_parser(name, help=help_text)
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0 if not argv else 2
    try:
        return int(args.func(args) or 0)
    except UserError as exc:
        print(f"applepheno {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

"""Measure one set of pairs under several pipeline variants, detecting each pair once, and compare MAPE.

A variant is a name and `key=value` settings of PipelineOptions or MeasureOptions, e.g.
`depth:target_agree_range=0.7,1.7` or `base:tree_base=stereo`. The detector runs once per pair: the
variants share its detections (the virtual main image is the same in every variant), so the comparison
is of the measuring rules alone. Each variant's results go to OUT/<name>/results.csv and the table to
OUT/ab.md.

    python -m applepheno.bench.ab_options runs/tune9001 --out runs/ab --variant today: \\
        --variant depth:target_agree_range=0.7,1.7 --variant base:tree_base=stereo
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import sys
from pathlib import Path

import numpy as np

from applepheno.device.capture.pair import find_pairs
from applepheno.device.detect.detector import load_detector
from applepheno.device.detect.oracle import OracleDetector
from applepheno.device.measure import results as res
from applepheno.device.measure.evaluate import PAPER_TABLE3, PHENOTYPES, evaluate
from applepheno.device.measure.phenotypes import MeasureOptions
from applepheno.device.pipeline import PipelineOptions, run_pair
from applepheno.errors import UserError

REPO = Path(__file__).resolve().parents[1]


class CachedDetector:
    """The same detections for the same image, whatever the variant asks."""

    def __init__(self, detector, drop: tuple[str, ...] = ()):
        self.detector, self.cache, self.drop = detector, {}, drop

    def __call__(self, image: np.ndarray):
        key = hashlib.blake2b(image.tobytes(), digest_size=16).hexdigest()
        if key not in self.cache:
            dets = [d for d in self.detector(image) if d.name not in self.drop]
            self.cache = {key: dets}  # one pair at a time: keep only the latest
        return self.cache[key]


def _value(field: dataclasses.Field, text: str):
    if "," in text:
        return tuple(float(v) for v in text.split(","))
    if text in ("none", "None"):
        return None
    kind = str(field.type)
    if "float" in kind and "tuple" not in kind:
        return float(text)
    if "bool" in kind:
        return text.lower() in ("1", "true", "yes")
    if kind == "int":
        return int(text)
    return text


def parse_variant(spec: str) -> tuple[str, PipelineOptions]:
    name, _, settings = spec.partition(":")
    popts, mopts = {}, {}
    pfields = {f.name: f for f in dataclasses.fields(PipelineOptions)}
    mfields = {f.name: f for f in dataclasses.fields(MeasureOptions)}
    for item in filter(None, settings.split(";")):
        key, _, text = item.partition("=")
        if key in pfields:
            popts[key] = _value(pfields[key], text)
        elif key in mfields:
            mopts[key] = _value(mfields[key], text)
        else:
            raise UserError(f"variant {name!r}: no option {key!r} in PipelineOptions or MeasureOptions")
    return name, PipelineOptions(measure=MeasureOptions(**mopts), **popts)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("pairs", type=Path)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--variant", action="append", required=True, metavar="NAME:KEY=V[;KEY=V]")
    p.add_argument("--model", type=Path, default=REPO / "models" / "yolov5s-apple.yaml")
    p.add_argument("--backend", default="onnxruntime")
    p.add_argument("--drop", action="append", default=[], metavar="CLASS",
                   help="remove this class's detections before measuring (a detector that misses them)")
    p.add_argument("--true-boxes", action="store_true",
                   help="the simulator's true boxes (truth.json) in place of the detector: the geometry alone")
    args = p.parse_args(argv)
    variants = [parse_variant(v) for v in args.variant]
    det = None if args.true_boxes else CachedDetector(load_detector(args.model, backend=args.backend),
                                                      tuple(args.drop))
    rows = {n: [] for n, _ in variants}
    fruits = {n: [] for n, _ in variants}
    pairs = find_pairs(args.pairs)
    for k, pair in enumerate(pairs):
        boxes = det or CachedDetector(OracleDetector(pair / "truth.json", all_trees=True), tuple(args.drop))
        for name, opts in variants:
            d = run_pair(pair, boxes, opts).as_dict()
            out = args.out / name / "results.csv"
            res.write_tree_json(out, pair.name, d)
            rows[name].append(res.tree_row(pair.name, d))
            fruits[name].extend(res.fruit_rows(pair.name, d))
        print(f"ab_options: {k + 1}/{len(pairs)} {pair.name}", file=sys.stderr)
    head = "| MAPE % | " + " | ".join(label for _, label in PHENOTYPES) + " | trees |"
    lines = [f"# python -m applepheno.bench.ab_options {' '.join(argv or sys.argv[1:])}", "", head,
             "|---" * (len(PHENOTYPES) + 2) + "|",
             "| paper Table 3 | " + " | ".join(f"{PAPER_TABLE3[k][0]:.2f}" for k, _ in PHENOTYPES) + " | |"]
    for name, _ in variants:
        out = args.out / name / "results.csv"
        res.write_tables(out, rows[name], fruits[name])
        rep = evaluate(out, args.pairs)
        lines.append(f"| {name} | " + " | ".join(f"{rep['table'][k].mape_pct:.2f} (n={rep['table'][k].n})"
                                                  for k, _ in PHENOTYPES) + f" | {rep['trees']} |")
    text = "\n".join(lines) + "\n"
    (args.out / "ab.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

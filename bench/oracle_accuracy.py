"""Measuring accuracy with the simulator's true boxes in place of the detector.

This separates the geometry (virtual focal, matching, measuring) from the detector: the Table 3 it
prints is what the rest of the pipeline reaches with perfect boxes, the bound a better detector can
approach. The results CSV has the layout of `applepheno measure`, so `applepheno evaluate` reads it.

    python -m applepheno.bench.oracle_accuracy runs/accuracy/pairs --out runs/accuracy/oracle/results.csv
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tqdm import tqdm

from applepheno.device.capture.pair import find_pairs
from applepheno.device.detect.oracle import OracleDetector
from applepheno.device.measure import results as res
from applepheno.device.measure.evaluate import evaluate, format_table3, scatter_plots
from applepheno.device.measure.phenotypes import MeasureOptions
from applepheno.device.pipeline import PipelineOptions, run_pair


def run(pairs_root: Path, out_csv: Path, jitter_px: float = 0.0, graft_width: str = "box") -> dict:
    rows, fruits = [], []
    for pair in tqdm(find_pairs(pairs_root), desc="oracle", unit="tree", disable=not sys.stderr.isatty()):
        result = run_pair(pair, OracleDetector(pair / "truth.json", all_trees=True, jitter_px=jitter_px),
                          PipelineOptions(measure=MeasureOptions(graft_width=graft_width))).as_dict()
        res.write_tree_json(out_csv, pair.name, result)
        rows.append(res.tree_row(pair.name, result))
        fruits.extend(res.fruit_rows(pair.name, result))
    res.write_tables(out_csv, rows, fruits)
    report = evaluate(out_csv, pairs_root)
    scatter_plots(report, out_csv.with_name(out_csv.stem + "_scatter.png"))
    return report


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("pairs", type=Path, help="folder of simulator pair folders (with truth.json)")
    p.add_argument("--out", type=Path, required=True, help="results CSV")
    p.add_argument("--jitter-px", type=float, default=0.0,
                   help="Gaussian noise on every box corner (working-image px), to mimic a detector")
    p.add_argument("--graft-width", choices=["box", "edges", "narrower"], default="box",
                   help="graft width reading (default box: a true box has no slack; the runtime's default is narrower)")
    a = p.parse_args(argv)
    print(format_table3(run(a.pairs, a.out, a.jitter_px, a.graft_width)))
    return 0


if __name__ == "__main__":
    sys.exit(main())

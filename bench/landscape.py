"""Portrait against landscape: the same trees photographed from the same place, the phone held three ways.

Every scene is rendered in landscape with the phone's top to the left, to the right, and in portrait from
the place a landscape photo needs (`sim pairs --fit-landscape`), so the three differ only in how the
phone was held. Each set is measured with the shipped detector and with the simulator's true boxes, and
scored against the truth; the table gives each phenotype's MAPE per orientation and the stem depth error, and a
second table how far each landscape value is from its portrait twin's, tree by tree.

    python -m applepheno.bench.landscape --trees 10 --seed 9601 --out runs/landscape_study
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from applepheno.bench.harness import machine_info
from applepheno.device.capture.pair import find_pairs
from applepheno.device.capture.profiles import load_profile
from applepheno.device.detect.detector import load_detector
from applepheno.device.detect.oracle import OracleDetector
from applepheno.device.measure import results as res
from applepheno.device.measure.evaluate import PHENOTYPES, evaluate
from applepheno.device.pipeline import run_pair
from applepheno.sim.pairs import make_pair
from applepheno.sim.scene import Knobs

REPO = Path(__file__).resolve().parents[1]
HOLDS = {"portrait": Knobs(fit_landscape=True), "landscape-left": Knobs(landscape="left"),
         "landscape-right": Knobs(landscape="right")}


def render(out: Path, trees: int, seed: int, scale: float) -> dict[str, Path]:
    prof = load_profile("realme-gt-neo2")
    folders = {}
    for hold, knobs in HOLDS.items():
        folders[hold] = out / "pairs" / hold
        for i in range(1, trees + 1):
            if not (folders[hold] / f"tree_{i:04d}" / "truth.json").is_file():
                make_pair(prof, seed, i, folders[hold], scale, knobs, True, False)
    return folders


def measure(folder: Path, out_csv: Path, detector_for) -> dict:
    rows, fruits, depth_err = [], [], []
    for pair in find_pairs(folder):
        d = run_pair(pair, detector_for(pair)).as_dict()
        res.write_tree_json(out_csv, pair.name, d)
        rows.append(res.tree_row(pair.name, d))
        fruits.extend(res.fruit_rows(pair.name, d))
        z = json.loads((pair / "truth.json").read_text())["tree"]["graft_center_mm"][2]
        got = d["phenotypes"].get("tree_depth_mm")
        depth_err.append(None if got is None else 100.0 * abs(got / z - 1.0))
    res.write_tables(out_csv, rows, fruits)
    report = evaluate(out_csv, folder)
    ok = sorted(e for e in depth_err if e is not None)
    report["stem_depth_abs_err_pct_median"] = ok[len(ok) // 2] if ok else None
    report["stem_depth_missing"] = sum(e is None for e in depth_err)
    return report


AGREE_COLUMNS = (("trunk_diameter_mm", "trunk"), ("tree_height_mm", "height"), ("ground_diameter_mm", "ground"),
                 ("fruit_horizontal_mean_mm", "fruit H mean"), ("fruit_vertical_mean_mm", "fruit V mean"),
                 ("tree_depth_mm", "tree depth"))


def agreement(portrait_csv: Path, other_csv: Path) -> dict[str, tuple[float, float, int, int]]:
    """Per tree, a landscape value against its portrait twin's: (median |L/P - 1| %, mean L/P - 1 %, trees within
    1 %, trees with both) per column of the results CSV."""
    portrait = {r["tree"]: r for r in res.read_csv(portrait_csv)}
    other = {r["tree"]: r for r in res.read_csv(other_csv)}
    out = {}
    for col, _ in AGREE_COLUMNS:
        diffs = sorted((float(other[t][col]) / float(portrait[t][col]) - 1.0) * 100.0 for t in portrait
                       if t in other and portrait[t].get(col) and other[t].get(col))
        absd = sorted(abs(d) for d in diffs)
        out[col] = (absd[len(absd) // 2] if absd else float("nan"), sum(diffs) / len(diffs) if diffs else float("nan"),
                    sum(d <= 1.0 for d in absd), len(absd))
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trees", type=int, default=10)
    p.add_argument("--seed", type=int, default=9601)
    p.add_argument("--scale", type=float, default=0.5, help="linear resolution (0.5: a 16 MP binned main photo)")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--model", type=Path, default=REPO / "models" / "yolov5s-apple.yaml")
    p.add_argument("--backend", default="ncnn")
    args = p.parse_args(argv)
    folders = render(args.out, args.trees, args.seed, args.scale)
    det = load_detector(args.model, backend=args.backend)
    lines = [f"# {' '.join(['python -m applepheno.bench.landscape', *(argv or sys.argv[1:])])}",
             f"# {machine_info()['cpu']}; Realme GT Neo2 at scale {args.scale}, {args.trees} trees, seed {args.seed}",
             "", "| MAPE % | held | " + " | ".join(label for _, label in PHENOTYPES)
             + " | stem depth error, median | trees without a depth |", "|---" * (len(PHENOTYPES) + 4) + "|"]
    for label, detector_for in (("shipped detector", lambda pair: det),
                                ("true boxes", lambda pair: OracleDetector(pair / "truth.json"))):
        for hold, folder in folders.items():
            tag = "detector" if label == "shipped detector" else "oracle"
            rep = measure(folder, args.out / tag / f"{hold}.csv", detector_for)
            mape = [f"{rep['table'][k].mape_pct:.2f}" for k, _ in PHENOTYPES]
            lines.append(f"| {label} | {hold} | " + " | ".join(mape) +
                         f" | {rep['stem_depth_abs_err_pct_median']:.2f} % | {rep['stem_depth_missing']} |")
            print(lines[-1], file=sys.stderr)
    lines += ["", "Per tree, each landscape photo against its portrait twin: median |L/P - 1| %, mean L/P - 1 %, "
              "and the trees within 1 %", "",
              "| boxes | held | " + " | ".join(label for _, label in AGREE_COLUMNS) + " |",
              "|---" * (len(AGREE_COLUMNS) + 2) + "|"]
    for tag, label in (("detector", "shipped detector"), ("oracle", "true boxes")):
        for hold in ("landscape-left", "landscape-right"):
            agree = agreement(args.out / tag / "portrait.csv", args.out / tag / f"{hold}.csv")
            lines.append(f"| {label} | {hold} | " + " | ".join(
                f"{m:.1f} / {b:+.1f} / {k} of {n}" for m, b, k, n in (agree[c] for c, _ in AGREE_COLUMNS)) + " |")
    text = "\n".join(lines) + "\n"
    print(text)
    (args.out / "landscape.md").write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

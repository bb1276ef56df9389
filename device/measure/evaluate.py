"""Accuracy of measured phenotypes against ground truth, in the layout of the paper's Table 3 (Eqs. 5-7)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from applepheno.device.measure import results as res
from applepheno.errors import UserError

PHENOTYPES = [
    ("trunk_diameter", "Trunk diameter"),
    ("tree_height", "Tree height"),
    ("ground_diameter", "Ground diameter"),
    ("fruit_horizontal", "Fruit horizontal diameter"),
    ("fruit_vertical", "Fruit vertical diameter"),
]
# Paper Table 3: MAPE %, MAE mm, RMSE mm.
PAPER_TABLE3 = {
    "trunk_diameter": (11.20, 6.78, 8.33),
    "tree_height": (6.00, 184.15, 238.58),
    "ground_diameter": (11.45, 15.50, 20.59),
    "fruit_horizontal": (12.96, 8.80, 10.84),
    "fruit_vertical": (13.73, 8.50, 10.31),
}


@dataclass
class Errors:
    n: int
    mae_mm: float
    mape_pct: float
    rmse_mm: float

    @staticmethod
    def of(pred: list[float], true: list[float]) -> Errors:
        if not pred:
            return Errors(0, math.nan, math.nan, math.nan)
        p, t = np.asarray(pred, float), np.asarray(true, float)
        e = p - t
        return Errors(len(p), float(np.mean(np.abs(e))), float(np.mean(np.abs(e) / np.abs(t)) * 100),
                      float(np.sqrt(np.mean(e * e))))


def box_iou(a: tuple[float, ...], b: tuple[float, ...]) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0 else 0.0


def match_fruit(pred_boxes: list[tuple], true_boxes: list[tuple], iou_min: float = 0.5) -> list[tuple[int, int]]:
    """Greedy one-to-one matching of predicted to true fruit boxes by IoU."""
    pairs = sorted(((box_iou(p, t), i, j) for i, p in enumerate(pred_boxes) for j, t in enumerate(true_boxes)),
                   reverse=True)
    used_p, used_t, out = set(), set(), []
    for iou, i, j in pairs:
        if iou < iou_min:
            break
        if i in used_p or j in used_t:
            continue
        used_p.add(i)
        used_t.add(j)
        out.append((i, j))
    return out


def load_truth(truth_root: Path, tree: str) -> dict | None:
    path = truth_root / tree / "truth.json"
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise UserError(f"{path}: not valid JSON ({exc.msg})") from None


def _truth_fruit(truth: dict, min_visible: float) -> list[dict]:
    return [f for f in truth.get("fruits", []) if f.get("visible_fraction", 1.0) >= min_visible and f.get("box")]


def evaluate(results_csv: Path, truth_root: Path, iou_min: float = 0.5, min_visible: float = 0.4) -> dict:
    if not results_csv.exists():
        raise UserError(f"{results_csv}: no such results file")
    rows = res.read_csv(results_csv)
    fruits_path = res.fruits_csv_path(results_csv)
    fruit_rows = res.read_csv(fruits_path) if fruits_path.exists() else []
    pairs: dict[str, tuple[list[float], list[float]]] = {k: ([], []) for k, _ in PHENOTYPES}
    n_true_fruit = n_matched = n_pred_fruit = 0
    n_trees = n_missing_truth = 0
    for row in rows:
        if row["status"] != "ok":
            continue
        truth = load_truth(truth_root, row["tree"])
        if truth is None:
            n_missing_truth += 1
            continue
        n_trees += 1
        for key in ("trunk_diameter", "tree_height", "ground_diameter"):
            if row[f"{key}_mm"]:
                pairs[key][0].append(float(row[f"{key}_mm"]))
                pairs[key][1].append(float(truth[f"{key}_mm"]))
        preds = [f for f in fruit_rows if f["tree"] == row["tree"] and f["horizontal_mm"]]
        n_pred_fruit += len(preds)
        trues = _truth_fruit(truth, min_visible)
        n_true_fruit += len(trues)
        matches = match_fruit([tuple(float(p[k]) for k in ("x1", "y1", "x2", "y2")) for p in preds],
                              [tuple(t["box"]) for t in trues], iou_min)
        n_matched += len(matches)
        for i, j in matches:
            pairs["fruit_horizontal"][0].append(float(preds[i]["horizontal_mm"]))
            pairs["fruit_horizontal"][1].append(float(trues[j]["horizontal_diameter_mm"]))
            pairs["fruit_vertical"][0].append(float(preds[i]["vertical_mm"]))
            pairs["fruit_vertical"][1].append(float(trues[j]["vertical_diameter_mm"]))
    if n_trees == 0:
        raise UserError(f"{truth_root}: no truth.json for any measured tree in {results_csv}")
    table = {k: Errors.of(*pairs[k]) for k, _ in PHENOTYPES}
    return {
        "trees": n_trees,
        "trees_without_truth": n_missing_truth,
        "fruit_recall": n_matched / n_true_fruit if n_true_fruit else math.nan,
        "fruit_precision": n_matched / n_pred_fruit if n_pred_fruit else math.nan,
        "fruit_true": n_true_fruit,
        "fruit_matched": n_matched,
        "table": table,
        "pairs": pairs,
        "iou_min": iou_min,
        "min_visible": min_visible,
    }


def format_table3(report: dict) -> str:
    short = {"trunk_diameter": "Trunk diam.", "tree_height": "Tree height", "ground_diameter": "Ground diam.",
             "fruit_horizontal": "Fruit horiz.", "fruit_vertical": "Fruit vert."}
    w = 14
    head = f"{'':<22}" + "".join(f"{short[k]:>{w}}" for k, _ in PHENOTYPES)
    lines = [head]
    for label, idx, fmt in (("MAPE (%)", 0, "{:.2f}"), ("MAE (mm)", 1, "{:.2f}"), ("RMSE (mm)", 2, "{:.2f}")):
        ours = []
        for k, _ in PHENOTYPES:
            e = report["table"][k]
            v = (e.mape_pct, e.mae_mm, e.rmse_mm)[idx]
            ours.append(fmt.format(v) if not math.isnan(v) else "-")
        paper = [fmt.format(PAPER_TABLE3[k][idx]) for k, _ in PHENOTYPES]
        lines.append(f"{label + ' ours':<22}" + "".join(f"{v:>{w}}" for v in ours))
        lines.append(f"{label + ' paper':<22}" + "".join(f"{v:>{w}}" for v in paper))
    lines.append(f"{'n':<22}" + "".join(f"{report['table'][k].n:>{w}}" for k, _ in PHENOTYPES))
    lines.append(f"trees: {report['trees']}; fruit recall {report['fruit_recall']:.3f} "
                 f"({report['fruit_matched']}/{report['fruit_true']} true fruit visible >= {report['min_visible']:.0%},"
                 f" IoU >= {report['iou_min']}), fruit precision {report['fruit_precision']:.3f}")
    return "\n".join(lines)


def scatter_plots(report: dict, out_png: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 5, figsize=(20, 4.2))
    for ax, (key, title) in zip(axes, PHENOTYPES):
        pred, true = report["pairs"][key]
        e = report["table"][key]
        ax.scatter(true, pred, s=10, alpha=0.7)
        if true:
            lo, hi = min(true + pred), max(true + pred)
            ax.plot([lo, hi], [lo, hi], "k--", lw=1)
        ax.set_title(f"{title}\nMAPE {e.mape_pct:.2f} % (paper {PAPER_TABLE3[key][0]:.2f} %)", fontsize=9)
        ax.set_xlabel("true (mm)")
        ax.set_ylabel("measured (mm)")
    fig.tight_layout()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_png.with_name(f".{out_png.stem}.tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(out_png)
    return out_png


def report_json(report: dict) -> dict:
    out = {k: v for k, v in report.items() if k not in ("table", "pairs")}
    out["table"] = {k: vars(e) for k, e in report["table"].items()}
    out["paper_table3"] = {k: dict(zip(("mape_pct", "mae_mm", "rmse_mm"), v)) for k, v in PAPER_TABLE3.items()}
    return out

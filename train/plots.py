"""The paper's training figures: loss and mAP curves (Fig. 11) and per-class P-R curves (Fig. 12)."""

from __future__ import annotations

import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from applepheno.train.metrics import DetectionMetrics  # noqa: E402


def read_results(csv_path: str | Path) -> dict[str, list[float]]:
    with open(csv_path, newline="") as f:
        rows = list(csv.DictReader(f))
    return {k: [float(r[k]) for r in rows] for k in (rows[0] if rows else {})}


def plot_results(csv_path: str | Path, out_png: str | Path) -> Path:
    """Loss curves (train and val: box, obj, cls, total) and the mAP/P/R (and per-class AP@0.5) curves per epoch."""
    r = read_results(csv_path)
    fig, (ax_loss, ax_map) = plt.subplots(1, 2, figsize=(12, 4.5))
    ep = r.get("epoch", [])
    for split, style in (("train", "-"), ("val", "--")):
        parts = [f"{split}/{k}_loss" for k in ("box", "obj", "cls")]
        if all(p in r for p in parts):
            for colour, p in zip(("C0", "C1", "C2"), parts):
                ax_loss.plot(ep, r[p], style, color=colour, label=p)
            total = [sum(v) for v in zip(*(r[p] for p in parts))]
            ax_loss.plot(ep, total, style, color="C3", lw=2, label=f"{split}/total")
    ax_loss.set(xlabel="epoch", ylabel="loss", title="(a) loss")
    ax_loss.legend(fontsize=8)
    for key, label in (("metrics/mAP_0.5", "mAP@0.5"), ("metrics/mAP_0.5:0.95", "mAP@0.5:0.95"),
                       ("metrics/precision", "P"), ("metrics/recall", "R")):
        if key in r:
            ax_map.plot(ep, r[key], lw=2 if "mAP" in key else 1, label=label)
    for key in (k for k in r if k.startswith("AP_0.5/")):  # per class, dotted: where each one peaks
        ax_map.plot(ep, r[key], ":", lw=1, label=f"AP@0.5 {key.split('/', 1)[1]}")
    ax_map.set(xlabel="epoch", ylabel="value", ylim=(0, 1), title="(b) mAP")
    ax_map.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out_png, dpi=120)
    plt.close(fig)
    return Path(out_png)


def plot_pr_curves(m: DetectionMetrics, out_png: str | Path, title: str = "") -> Path:
    """Precision-recall at IoU 0.5 for each class with labels, AP@0.5 in the legend."""
    fig, ax = plt.subplots(figsize=(6, 5))
    for c, (rec, prec) in sorted(m.pr_curves.items()):
        if len(rec):
            ax.plot(rec, prec, lw=1.5, label=f"{m.names[c]} {m.ap[c, 0]:.3f}")
    ax.plot([], [], " ", label=f"all classes mAP@0.5 {m.map50:.3f}")
    ax.set(xlabel="recall", ylabel="precision", xlim=(0, 1), ylim=(0, 1.01), title=title or "P-R curves")
    ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    fig.savefig(out_png, dpi=120)
    plt.close(fig)
    return Path(out_png)

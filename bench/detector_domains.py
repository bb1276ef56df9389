"""One table of a detector's AP@0.5 in and out of the look it was trained on.

Rows: each checkpoint on each set, per class and overall. The sets a detector release is judged on:
  default   the simulator's default look, val split, at the phone's 1280x960 input (`--sim-imgsz`);
  heldout   the held-out look (sim/styles.py: never trained or tuned on), every image, same input;
  real      the real fruit photos' val split (AppleBBCH81, split by photograph), at their own 640 px.

    python -m applepheno.bench.detector_domains --weights models/yolov5s-apple.pt runs/train/X/weights/best.pt \
        --default data/sim300-1280-paper --heldout data/heldout100-1280/all.yaml \
        --real ../shared/data/apples-bbch81 --out bench/results/detector_domains.md

Scored with `applepheno val`'s code (train/val.py: conf 0.001, IoU 0.6, trunk stacks re-tiled). A set's
`partial_labels` (data.yaml) are honoured: a class its labels do not cover counts neither way.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

NAMES = ("fruit", "graft", "trunk", "whole_tree")


def score(weights: str, data: str, imgsz: int | None, rect: bool | None = None) -> dict[str, float]:
    from applepheno.train.val import run_val

    m = run_val(weights, data, imgsz=imgsz, batch=4, rect=rect)
    out = {"all": float(m.map50)}
    for c, name in enumerate(m.names):
        if m.present[c]:
            out[name] = float(m.ap[c, 0])
    return out


def table(rows: list[tuple[str, str, dict[str, float]]]) -> str:
    head = "| weights | set | mAP@0.5 | " + " | ".join(NAMES) + " |"
    lines = [head, "|" + "---|" * (3 + len(NAMES))]
    for weights, name, r in rows:
        cells = [f"{100 * r[n]:.1f}" if n in r else "-" for n in NAMES]
        lines.append(f"| {weights} | {name} | {100 * r['all']:.1f} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m applepheno.bench.detector_domains",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--weights", nargs="+", required=True, help="checkpoints (.pt) to score")
    ap.add_argument("--default", help="default-look dataset (its val split)")
    ap.add_argument("--heldout", help="held-out-look dataset or YAML (its val entry)")
    ap.add_argument("--real", help="real photos (val split), scored at --real-imgsz")
    ap.add_argument("--real-imgsz", type=int, default=640)
    ap.add_argument("--sim-imgsz", type=int, default=1280,
                    help="long side for the simulator sets, non-square as the photos (default 1280: the phone's "
                         "1280x960, whatever size a checkpoint was fine-tuned at)")
    ap.add_argument("--out", type=Path, help="also write the table (markdown) here")
    a = ap.parse_args(argv)
    sets = [(n, d, s) for n, d, s in (("default", a.default, a.sim_imgsz), ("heldout", a.heldout, a.sim_imgsz),
                                        ("real", a.real, a.real_imgsz)) if d]
    if not sets:
        ap.error("name at least one of --default, --heldout, --real")
    rows = []
    for w in a.weights:
        for name, data, imgsz in sets:
            t0 = time.time()
            rows.append((w, name, score(w, data, imgsz, rect=name != "real")))
            print(f"{w} on {name}: mAP@0.5 {rows[-1][2]['all']:.3f} ({time.time() - t0:.0f} s)", file=sys.stderr)
    text = table(rows)
    print(text)
    if a.out:
        cmd = "python -m applepheno.bench.detector_domains " + " ".join(argv if argv is not None else sys.argv[1:])
        tmp = a.out.with_suffix(".tmp")
        tmp.write_text(f"# {cmd}\n\n" + "\n".join(f"- {n}: {d}, long side {s} px" for n, d, s in sets)
                       + "\n\n" + text + "\n")
        os.replace(tmp, a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())

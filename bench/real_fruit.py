"""Fruit AP@0.5 of a trained detector on the real orchard photos, as they are and shrunk to the simulator's scale.

The 30 photos in ../shared/data/apples are 640 px crops of close-ups: an apple spans 30-80 px. In a whole-tree
view at the detector's 640 px input (what the phone sees, and what the simulator renders) it spans 5-25 px.
Tiling the photos n x n into one 640 px image shrinks every apple n times; if AP rises as the apples come down to
the simulator's size, the gap is scale, and what is left at the matched scale is appearance.

    python -m applepheno.bench.real_fruit --weights models/yolov5s-apple.pt --tiles 1 2 3 4
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np

APPLES = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "apples"
NAMES = ["fruit", "graft", "trunk", "whole_tree"]


def tiled_dataset(n: int, out: Path, size_px: int = 640) -> Path:
    """The photos tiled n x n per image (labels moved with them), as an Ultralytics dataset; returns data.yaml."""
    files = sorted((APPLES / "images").glob("*.jpg"))
    (out / "images").mkdir(parents=True, exist_ok=True)
    (out / "labels").mkdir(parents=True, exist_ok=True)
    tile = size_px // n
    for k in range(0, len(files) - n * n + 1, n * n):
        canvas = np.zeros((tile * n, tile * n, 3), np.uint8)
        lines = []
        for j in range(n * n):
            f = files[k + j]
            img = cv2.imread(str(f))
            r, c = divmod(j, n)
            canvas[r * tile:(r + 1) * tile, c * tile:(c + 1) * tile] = cv2.resize(img, (tile, tile),
                                                                                  interpolation=cv2.INTER_AREA)
            label = APPLES / "labels" / (f.stem + ".txt")
            for row in label.read_text().splitlines() if label.exists() else []:
                if row.strip():
                    _, x, y, w, h = (float(v) for v in row.split()[:5])
                    lines.append(f"0 {(c + x) / n:.6f} {(r + y) / n:.6f} {w / n:.6f} {h / n:.6f}")
        cv2.imwrite(str(out / "images" / f"tile{k:03d}.jpg"), canvas)
        (out / "labels" / f"tile{k:03d}.txt").write_text("\n".join(lines) + "\n")
    yaml_path = out / "data.yaml"
    yaml_path.write_text(f"path: {out}\ntrain: images\nval: images\nnames: {NAMES}\n")
    return yaml_path


def fruit_ap50(weights: str, data_yaml: Path, imgsz: int | None = None) -> tuple[float, int]:
    """Fruit AP@0.5 at imgsz square (default: the model's training size; the tiles are square)."""
    import torch

    from applepheno.train.data import load_data_config
    from applepheno.train.model import load_checkpoint
    from applepheno.train.val import NmsSettings, evaluate, make_loader

    model = load_checkpoint(weights, device="cpu")
    data = load_data_config(data_yaml)
    loader = make_loader(data.val, data.nc, imgsz or model.imgsz, 8, 0, cache=False)
    with torch.no_grad():
        metrics, _ = evaluate(model, loader, torch.device("cpu"), NmsSettings())
    return float(metrics.ap[0, 0]), len(data.val)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--weights", required=True, help="checkpoint from applepheno train")
    p.add_argument("--tiles", type=int, nargs="+", default=[1, 2, 3, 4], help="n of the n x n tilings")
    a = p.parse_args(argv)
    print("| photos per network input | apple size | images | fruit AP@0.5 |\n|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for n in a.tiles:
            ap, count = fruit_ap50(a.weights, tiled_dataset(n, Path(tmp) / f"tiles{n}"))
            print(f"| {n} x {n} | 1/{n} | {count} | {ap:.3f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

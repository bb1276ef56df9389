"""Build one training set from simulator images and real fruit photos, at the scales the phone's detector sees.

    python -m applepheno.train.mix --sim data/sim300-1280-paper --real ../shared/data/apples-bbch81 \
        --out data/mix-bbch81 --seed 0

Three sources, all square inputs of `--tile` px (the network input of the fine-tune):
  real/      the real crops as they are (AppleBBCH81: 640 px, labelled for apples only). Their class names are
             mapped onto the simulator's (`apple` -> `fruit`), and data.yaml's `partial_labels` says that their
             labels cover fruit only, so training does not call an unlabelled trunk in them background.
  sim_tile/  a `--tile` px window of a simulator image at its own resolution (the 1280 px photo the phone's
             detector runs on), centred at random inside the whole-tree box: fruit, graft and trunk at exactly
             the deployed scale. The tree box never fits a window, so the whole-tree class is left out of the
             window's labels and marked as not covered.
  sim_view/  the whole simulator image, which the loader shrinks to `--tile` px: every class labelled, the tree
             at half its deployed scale.
The simulator's train images (of every `--sim` given, e.g. the default look and the random one) are split
between sim_tile and sim_view at random (`--seed`), half each; val takes the real val photos and the
simulator's val images as views. A simulator dataset whose data.yaml says
`for_training: false` (the held-out look, sim/styles.py) is refused, as `applepheno train` refuses it.
manifest.csv lists every image's source.
"""

from __future__ import annotations

import argparse
import csv
import os
import shutil
import sys
from pathlib import Path

import cv2
import numpy as np
import yaml

from applepheno.errors import UserError
from applepheno.train.data import label_path, load_data_config, read_image, read_labels, refuse_held_out

NAME_MAP = {"apple": "fruit", "apples": "fruit"}
MIN_VISIBLE = 0.4  # a window keeps a cut box when this much of its area is inside


def _names_to_ids(src_names: list[str], dst_names: list[str], src: Path) -> dict[int, int]:
    out = {}
    for k, name in enumerate(src_names):
        mapped = NAME_MAP.get(name, name)
        if mapped not in dst_names:
            raise UserError(f"{src}: class {name!r} has no counterpart in {dst_names}")
        out[k] = dst_names.index(mapped)
    return out


def _write_labels(path: Path, rows: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    tmp.write_text("".join(f"{int(r[0])} {r[1]:.6f} {r[2]:.6f} {r[3]:.6f} {r[4]:.6f}\n" for r in rows))
    os.replace(tmp, path)


def _link(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    if dst.is_symlink() or dst.exists():
        dst.unlink()
    dst.symlink_to(src.resolve())


def window(labels: np.ndarray, img_wh: tuple[int, int], tile_px: int, tree_cls: int | None,
           rng: np.random.Generator) -> tuple[tuple[int, int], np.ndarray]:
    """A tile_px window's top-left corner (x, y) and its labels (cls xc yc w h normalised to the window).

    The window's centre is drawn inside the whole-tree box (the whole image without one); cut boxes are
    clipped and kept when MIN_VISIBLE of them is inside; the tree class is dropped."""
    w, h = img_wh
    trees = labels[labels[:, 0] == tree_cls] if tree_cls is not None else labels[:0]
    if len(trees):
        _, xc, yc, bw, bh = trees[rng.integers(len(trees))]
        lo = np.array([xc - bw / 2, yc - bh / 2]) * (w, h)
        hi = np.array([xc + bw / 2, yc + bh / 2]) * (w, h)
    else:
        lo, hi = np.zeros(2), np.array([w, h], float)
    centre = rng.uniform(lo, hi)
    x0 = int(np.clip(centre[0] - tile_px / 2, 0, max(w - tile_px, 0)))
    y0 = int(np.clip(centre[1] - tile_px / 2, 0, max(h - tile_px, 0)))
    keep = labels[labels[:, 0] != tree_cls] if tree_cls is not None else labels
    xyxy = np.stack([(keep[:, 1] - keep[:, 3] / 2) * w, (keep[:, 2] - keep[:, 4] / 2) * h,
                     (keep[:, 1] + keep[:, 3] / 2) * w, (keep[:, 2] + keep[:, 4] / 2) * h], 1) - [x0, y0, x0, y0]
    area = (xyxy[:, 2] - xyxy[:, 0]) * (xyxy[:, 3] - xyxy[:, 1])
    clipped = xyxy.clip(0, tile_px)
    inside = (clipped[:, 2] - clipped[:, 0]) * (clipped[:, 3] - clipped[:, 1])
    ok = (inside >= MIN_VISIBLE * area) & (clipped[:, 2] - clipped[:, 0] > 2) & (clipped[:, 3] - clipped[:, 1] > 2)
    c = clipped[ok] / tile_px
    rows = np.stack([keep[ok, 0], (c[:, 0] + c[:, 2]) / 2, (c[:, 1] + c[:, 3]) / 2,
                     c[:, 2] - c[:, 0], c[:, 3] - c[:, 1]], 1)
    return (x0, y0), rows


def build_mix(sim: Path | list[Path], real: Path, out: Path, tile_px: int = 640, seed: int = 0,
              tile_share: float = 0.5, progress: bool = True) -> Path:
    sims = [sim] if isinstance(sim, Path) else list(sim)
    sim_cfgs, real_cfg = [load_data_config(s) for s in sims], load_data_config(real)
    for cfg in sim_cfgs:
        refuse_held_out(cfg.yaml_path)
        if cfg.names != sim_cfgs[0].names:
            raise UserError(f"{cfg.yaml_path}: classes {cfg.names} differ from {sim_cfgs[0].yaml_path}'s")
    names = sim_cfgs[0].names
    real_ids = _names_to_ids(real_cfg.names, names, real_cfg.yaml_path)
    tree_cls = names.index("whole_tree") if "whole_tree" in names else None
    real_cover = sorted(set(real_ids.values()))
    tile_cover = [k for k in range(len(names)) if k != tree_cls]
    if out.exists():
        shutil.rmtree(out)
    rng = np.random.default_rng(seed)
    manifest = []

    def add_real(split: str, files: list[Path]) -> None:
        for f in files:
            lab = read_labels(label_path(f), real_cfg.nc)
            lab[:, 0] = [real_ids[int(c)] for c in lab[:, 0]]
            dst = out / "images" / split / "real" / f.name
            _link(f, dst)
            _write_labels(label_path(dst), lab)
            manifest.append((f"{split}/real/{f.name}", "real", str(f), ""))

    # with several simulator sets, each image's name carries its set's folder: their file names may repeat
    prefix = {f: (f"{cfg.root.name}_" if len(sim_cfgs) > 1 else "") for cfg in sim_cfgs for f in cfg.train + cfg.val}

    def add_view(split: str, f: Path) -> None:
        name = prefix[f] + f.name
        dst = out / "images" / split / "sim_view" / name
        _link(f, dst)
        _write_labels(label_path(dst), read_labels(label_path(f), len(names)))
        manifest.append((f"{split}/sim_view/{name}", "sim_view", str(f), ""))

    add_real("train", real_cfg.train)
    add_real("val", real_cfg.val)
    sim_train = [f for cfg in sim_cfgs for f in cfg.train]
    order = rng.permutation(len(sim_train))
    n_tiles = int(round(tile_share * len(order)))
    for j, k in enumerate(order):
        f = sim_train[k]
        if j >= n_tiles:
            add_view("train", f)
            continue
        img = read_image(f)
        h, w = img.shape[:2]
        (x0, y0), rows = window(read_labels(label_path(f), len(names)), (w, h), tile_px, tree_cls, rng)
        tile = np.full((tile_px, tile_px, 3), 114, np.uint8)
        crop = img[y0:y0 + tile_px, x0:x0 + tile_px]
        tile[:crop.shape[0], :crop.shape[1]] = crop
        dst = out / "images" / "train" / "sim_tile" / (prefix[f] + f.stem + ".jpg")
        dst.parent.mkdir(parents=True, exist_ok=True)
        tmp = dst.with_name(dst.stem + ".tmp.jpg")
        cv2.imwrite(str(tmp), tile, [cv2.IMWRITE_JPEG_QUALITY, 95])
        os.replace(tmp, dst)
        _write_labels(label_path(dst), rows)
        manifest.append((f"train/sim_tile/{dst.name}", "sim_tile", str(f), f"{x0},{y0}"))
        if progress and (j + 1) % 100 == 0:
            print(f"  {j + 1}/{n_tiles} windows", file=sys.stderr)
    for f in (f for cfg in sim_cfgs for f in cfg.val):
        add_view("val", f)

    real_names, tile_names = [names[k] for k in real_cover], [names[k] for k in tile_cover]
    data = {
        "path": str(out.resolve()), "train": "images/train", "val": "images/val",
        "names": names, "nc": len(names),
        "partial_labels": {"images/train/real": real_names, "images/val/real": real_names,
                           "images/train/sim_tile": tile_names},
    }
    sources = ", ".join(str(c.yaml_path) for c in sim_cfgs)
    header = (f"# mix of {sources} and {real_cfg.yaml_path} (tile {tile_px} px, tile share {tile_share}, "
              f"seed {seed}); python -m applepheno.train.mix\n")
    (out / "data.yaml").write_text(header + yaml.safe_dump(data, sort_keys=False))
    with open(out / "manifest.csv", "w", newline="") as fh:
        wr = csv.writer(fh)
        wr.writerow(["image", "source", "from", "window_x0_y0"])
        wr.writerows(manifest)
    counts = {s: sum(1 for m in manifest if m[0].startswith("train/") and m[1] == s)
              for s in ("real", "sim_tile", "sim_view")}
    print(f"{out}: train {counts}, val {sum(1 for m in manifest if m[0].startswith('val/'))} images")
    return out / "data.yaml"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m applepheno.train.mix", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sim", required=True, type=Path, action="append",
                    help="simulator dataset (folder with data.yaml); repeat to mix several looks")
    ap.add_argument("--real", required=True, type=Path, help="real photos, YOLO layout (e.g. AppleBBCH81)")
    ap.add_argument("--out", required=True, type=Path, help="new dataset folder (replaced if present)")
    ap.add_argument("--tile", type=int, default=640, help="window and input size in px (default 640)")
    ap.add_argument("--tile-share", type=float, default=0.5,
                    help="share of the simulator's train images used as windows, the rest as whole views")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    try:
        build_mix(a.sim, a.real, a.out, a.tile, a.seed, a.tile_share)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())

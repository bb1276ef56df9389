"""Contact sheet: a few scenes with their labels drawn and the truth written beside them."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from applepheno.device.capture.profiles import list_profiles, load_profile
from applepheno.sim.pairs import atomic_write, pair_scene, render_pair
from applepheno.sim.scene import style_knobs
from applepheno.sim.styles import DEFAULT, HELDOUT_SEEDS, Style

COLORS = {0: (255, 60, 60), 1: (60, 140, 255), 2: (40, 230, 40), 3: (255, 220, 0)}  # RGB per class


def draw_labels(rgb: np.ndarray, labels: list[dict], thickness: int = 1) -> np.ndarray:
    out = rgb.copy()
    for lb in labels:
        x1, y1, x2, y2 = (int(round(v)) for v in lb["box_px"])
        cv2.rectangle(out, (x1, y1), (x2 - 1, y2 - 1), COLORS[lb["cls"]], thickness)
    return out


def truth_lines(truth: dict) -> list[str]:
    t = truth["tree"]
    fr = truth["fruits"]
    vis = [f for f in fr if f["visible_fraction"] >= truth["label_rules"]["min_fruit_visible_fraction"]]
    hd = [f["horizontal_diameter_mm"] for f in fr]
    cam = truth["camera"]
    return [
        f"{truth['phone']}  seed {truth['seed']}",
        f"distance {cam['distance_mm'] / 1000:.2f} m  pitch {cam['pitch_deg']:+.1f}  roll {cam['roll_deg']:+.1f}",
        f"trunk {t['trunk_diameter_mm']:.1f} mm  ground {t['ground_diameter_mm']:.1f} mm",
        f"height {t['tree_height_mm'] / 1000:.2f} m  lean {t['lean_deg']:.1f} deg",
        f"fruit {len(fr)} ({len(vis)} labelled)  {min(hd):.0f}-{max(hd):.0f} mm" if hd else "no fruit",
        f"{'sun' if truth['knobs']['drawn']['sunny'] else 'overcast'}  camera {cam['height_mm'] / 1000:.2f} m up  "
        f"{truth['knobs']['drawn']['cultivar']}",
    ]


def contact_sheet(n: int = 4, seed: int = 7, width_px: int = 360, style: Style = DEFAULT) -> np.ndarray:
    """n scenes (main camera, labels drawn) with the ultra-wide photo and the truth under each."""
    tiles = []
    phones = list_profiles()
    for i in range(n):
        prof = load_profile(phones[i % len(phones)])
        scene = pair_scene(prof, [seed, i + 1], style_knobs(style), style=style)
        # Rendered so that the ultra-wide photo fills the tile; the main photo is reduced for display.
        scale = width_px / prof.ultrawide.width_px
        pair = render_pair(prof, scene, scale)
        f = width_px / pair.main_rgb.shape[1]
        main = cv2.resize(pair.main_rgb, (width_px, round(pair.main_rgb.shape[0] * f)), interpolation=cv2.INTER_AREA)
        labels = [{**lb, "box_px": [v * f for v in lb["box_px"]]} for lb in pair.truth["labels"]]
        main = draw_labels(main, labels)
        uw = pair.uw_rgb
        text = np.full((118, width_px, 3), 255, np.uint8)
        for k, line in enumerate(truth_lines(pair.truth)):
            cv2.putText(text, line, (5, 16 + 18 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
        tiles.append(np.concatenate([main, np.full((4, width_px, 3), 255, np.uint8), uw, text], axis=0))
    return _row(tiles, width_px)


def random_lines(img) -> list[str]:
    """A few words on one random-look image's draw (sim/randomise.py)."""
    st, k = img.style, img.knobs
    net = f"net {st.hail_net_opacity:.2f}" if st.hail_net_opacity else "no net"
    return [
        f"{img.phone}  seed {img.seed[0]},{img.seed[1]}",
        f"{'sun' if img.sunny else 'overcast'}  {net}  fruit {img.cultivar}",
        f"trunk {st.trunk_diameter_range_mm[0]:.0f}-{st.trunk_diameter_range_mm[1]:.0f} mm  "
        f"graft {st.graft_height_range_mm[0]:.0f}-{st.graft_height_range_mm[1]:.0f} mm",
        f"camera {st.camera_height_range_mm[0] / 1000:.1f}-{st.camera_height_range_mm[1] / 1000:.1f} m up, "
        f"focal x{st.focal_scale:.2f}",
        f"blur {k.lens_blur_px:.1f} px  noise {k.noise_sigma:.1f}  jpeg {k.jpeg_quality}",
    ]


def random_sheet(n: int = 4, seed: int = 7, width_px: int = 360) -> np.ndarray:
    """n training images of the random look (each its own draw), labels drawn, its draw written under it."""
    from applepheno.sim.dataset import render_training_image
    from applepheno.sim.randomise import RANDOM

    if seed in HELDOUT_SEEDS:
        from applepheno.errors import UserError

        raise UserError(f"--seed {seed}: seeds {HELDOUT_SEEDS.start}-{HELDOUT_SEEDS.stop - 1} are reserved for "
                        "held-out test pairs (docs/sim_styles.md)")
    tiles = []
    for i in range(n):
        # Portrait 3:4: a long side of 4/3 the tile's width fills it.
        img = render_training_image([seed, i + 1], round(width_px * 4 / 3), style=RANDOM)
        f = width_px / img.rgb.shape[1]
        rgb = cv2.resize(img.rgb, (width_px, round(img.rgb.shape[0] * f)), interpolation=cv2.INTER_AREA)
        rgb = draw_labels(rgb, [{"cls": lb.cls, "box_px": [v * f for v in lb.box]} for lb in img.labels])
        text = np.full((100, width_px, 3), 255, np.uint8)
        for k, line in enumerate(random_lines(img)):
            cv2.putText(text, line, (5, 16 + 18 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (0, 0, 0), 1, cv2.LINE_AA)
        tiles.append(np.concatenate([rgb, text], axis=0))
    return _row(tiles, width_px)


def _row(tiles: list[np.ndarray], width_px: int) -> np.ndarray:
    h = max(t.shape[0] for t in tiles)
    tiles = [np.concatenate([t, np.full((h - t.shape[0], width_px, 3), 255, np.uint8)]) for t in tiles]
    gap = np.full((h, 6, 3), 255, np.uint8)
    row = [tiles[0]]
    for t in tiles[1:]:
        row += [gap, t]
    return np.concatenate(row, axis=1)


def _sheet(n: int, seed: int, width_px: int, style: Style | str) -> np.ndarray:
    return random_sheet(n, seed, width_px) if isinstance(style, str) else contact_sheet(n, seed, width_px, style)


def style_sheets(n: int, seed: int, width_px: int, styles: list[Style | str]) -> np.ndarray:
    """One contact-sheet row per style, each under a band naming it (the same seeds in every row)."""
    rows = []
    for st in styles:
        sheet = _sheet(n, seed, width_px, st)
        band = np.full((26, sheet.shape[1], 3), 255, np.uint8)
        name = st if isinstance(st, str) else st.name
        cv2.putText(band, f"style {name}", (5, 19), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
        rows.append(np.concatenate([band, sheet], axis=0))
    return np.concatenate(rows, axis=0)


def write_preview(out: Path, n: int = 4, seed: int = 7, width_px: int = 360,
                  styles: list[Style | str] | None = None) -> Path:
    """The contact sheet as a PNG, written to a temporary name and moved into place. A style "random" is a row
    of random-look training images (random_sheet)."""
    styles = styles or [DEFAULT]
    sheet = _sheet(n, seed, width_px, styles[0]) if len(styles) == 1 else style_sheets(n, seed, width_px, styles)
    out.parent.mkdir(parents=True, exist_ok=True)
    ok, png = cv2.imencode(".png", cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 9])
    if not ok:
        raise RuntimeError(f"{out}: PNG encoding failed")
    atomic_write(out, png.tobytes())
    return out

"""The main photo with boxes, depths and sizes drawn on it, for a person to check a result."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

COLOURS = {"fruit": (40, 40, 230), "graft": (230, 160, 30), "trunk": (40, 200, 40), "whole_tree": (0, 210, 250)}
FONT = cv2.FONT_HERSHEY_SIMPLEX


def draw_label(img: np.ndarray, text: str, x_px: int, y_px: int, scale: float, colour: tuple[int, int, int],
               backing: tuple[int, int, int] = (0, 0, 0), alpha: float = 0.6) -> int:
    """Text drawn once, its baseline at y_px, on a translucent box that keeps it readable on any background.

    Returns the box's height, so lines can be stacked.
    """
    thick = max(1, round(scale * 2))
    (w, h), base = cv2.getTextSize(text, FONT, scale, thick)
    pad = max(2, round(h * 0.3))
    x0, y0 = max(0, x_px - pad), max(0, y_px - h - pad)
    x1, y1 = min(img.shape[1], x_px + w + pad), min(img.shape[0], y_px + base + pad)
    if x1 > x0 and y1 > y0:
        roi = img[y0:y1, x0:x1]
        roi[:] = (roi * (1.0 - alpha) + np.asarray(backing, float) * alpha).astype(np.uint8)
    cv2.putText(img, text, (x_px, y_px), FONT, scale, colour, thick, cv2.LINE_AA)
    return y1 - y0


def draw_overlay(main_bgr: np.ndarray, result: dict, main_scale: float, max_side_px: int = 1600) -> np.ndarray:
    """Draw `result` (TreeResult.as_dict()) on a copy of the main photo decoded at `main_scale`."""
    s = min(1.0, max_side_px / max(main_bgr.shape[:2]))
    img = cv2.resize(main_bgr, None, fx=s, fy=s, interpolation=cv2.INTER_AREA) if s < 1 else main_bgr.copy()
    k = s * main_scale
    thick = max(1, round(img.shape[1] / 600))
    # Text follows the image's size: about 1/60 of its width for the header, 1/90 for the boxes' labels.
    header_scale = img.shape[1] / 60 / 22.0
    font = img.shape[1] / 90 / 22.0
    ph = result["phenotypes"]
    fruit_by_index = {f["index"]: f for f in ph["fruits"]}
    for i, det in enumerate(result["detections"]):
        x1, y1, x2, y2 = (int(round(v * k)) for v in det["box_main_px"])
        colour = COLOURS.get(det["class"], (255, 255, 255))
        ok = det["match"] is not None and det["match"]["ok"]
        cv2.rectangle(img, (x1, y1), (x2, y2), colour, thick if ok else max(1, thick // 2), cv2.LINE_AA)
        label = det["class"]
        if det["depth_mm"] is not None:
            label += f" {det['depth_mm'] / 1000:.2f}m"
        if i in fruit_by_index and fruit_by_index[i]["horizontal"]["value_mm"] is not None:
            f = fruit_by_index[i]
            label = f"{f['horizontal']['value_mm']:.0f}x{f['vertical']['value_mm']:.0f}mm"
            rim = f["horizontal"].get("outline_px")
            if rim:  # the fitted rim the diameters came from (device/measure/fruit_outline.py)
                cx, cy, w, h = (v * k for v in rim)
                axes = (max(1, int(round(w / 2))), max(1, int(round(h / 2))))
                cv2.ellipse(img, (int(round(cx)), int(round(cy))), axes, 0, 0, 360, (255, 255, 255),
                            max(1, thick // 2), cv2.LINE_AA)
        draw_label(img, label, x1, max(int(24 * font), y1 - 3), font, colour, alpha=0.45)
    top = ph["tree_height"].get("top") or {}
    if "trimmed_px" in top:  # the height's top, where the stereo scan found the tree (device/measure/tree_top.py)
        boxes = [d["box_main_px"] for d in result["detections"] if d["class"] == "whole_tree"]
        box = min(boxes, key=lambda b: abs(b[1] - top["box_top_px"]), default=None)
        if box is not None:
            y = int(round((top["box_top_px"] + top["trimmed_px"]) * k))
            cv2.line(img, (int(box[0] * k), y), (int(box[2] * k), y), COLOURS["whole_tree"], thick * 2, cv2.LINE_AA)
            draw_label(img, "tree top (stereo)", int(box[0] * k) + 4, y - 4, font, COLOURS["whole_tree"], alpha=0.45)
    # what the pair decided beside the detector: the target's box moved onto the centre stem, the stem it found
    moved = (result.get("centre_stem") or {}).get("box_px")
    found = (result.get("stem_from_depth") or {}).get("trunk_box_main_px")
    for box, label, colour in ((moved, "target: the tree on the centre stem", COLOURS["whole_tree"]),
                               (found, "stem (dense map)", COLOURS["trunk"])):
        if box is not None:
            x1, y1, x2, y2 = (int(round(v * k)) for v in box)
            cv2.rectangle(img, (x1, y1), (x2, y2), colour, thick * 2, cv2.LINE_AA)
            draw_label(img, label, x1 + 4, y2 - 4, font, colour, alpha=0.45)
    lines = []
    for key, title in (("trunk_diameter", "trunk"), ("ground_diameter", "ground"), ("tree_height", "height")):
        v = ph[key]
        shown = "-" if v["value_mm"] is None else f"{v['value_mm']:.0f} mm"
        lines.append(f"{title}: {shown} ({v['flag']})")
    depth = ph["tree_depth_mm"]
    lines.append("tree depth: " + ("-" if depth is None else f"{depth / 1000:.2f} m"))
    margin = max(4, img.shape[1] // 100)
    y = margin + int(22 * header_scale)
    for line in lines:
        y += draw_label(img, line, margin, y, header_scale, (255, 255, 255))
    return img


def write_overlay(path: Path, img: np.ndarray) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp{path.suffix}")
    if not cv2.imwrite(str(tmp), img, [cv2.IMWRITE_JPEG_QUALITY, 90]):
        raise OSError(f"{path}: could not write the overlay")
    tmp.replace(path)

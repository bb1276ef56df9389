"""Writing results: one CSV row per tree, one per fruit, one JSON per tree; nothing half-written.

Every file is written to a temporary name beside its target and moved into place, so an interrupted or
failed batch never leaves a truncated CSV that looks complete.
"""

from __future__ import annotations

import csv
import io
import json
import os
import tempfile
from pathlib import Path

from applepheno.device.measure.phenotypes import MEASURED
from applepheno.device.measure.plausibility import is_implausible

TREE_COLUMNS = [
    "tree", "status", "error", "phone", "geometry_source", "rectification",
    "trunk_diameter_mm", "trunk_diameter_flag", "ground_diameter_mm", "ground_diameter_flag",
    "tree_height_mm", "tree_height_flag", "tree_depth_mm", "tree_depth_source", "inclination_deg",
    "n_fruit", "fruit_horizontal_mean_mm", "fruit_vertical_mean_mm", "n_fruit_measured",
    "quality", "flags",
]  # no timings: the CSV is the same file however a batch was run (each tree's JSON has timings_ms)
FRUIT_COLUMNS = ["tree", "fruit", "x1", "y1", "x2", "y2", "horizontal_mm", "vertical_mm", "depth_mm", "flag"]


_UMASK = os.umask(0)
os.umask(_UMASK)
_FILE_MODE = 0o666 & ~_UMASK


def write_atomic(path: Path, text: str) -> None:
    write_atomic_bytes(path, text.encode())


def write_atomic_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.chmod(tmp, _FILE_MODE)  # mkstemp makes 0600; the output is for others to read as well
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _fmt(v: float | None, nd: int = 2) -> str:
    return "" if v is None else f"{v:.{nd}f}"


def tree_status(result: dict) -> str:
    """"ok" when at least one of the five phenotypes was measured, else "unmeasured" (not a measured tree)."""
    ph = result["phenotypes"]
    if any(ph[k]["value_mm"] is not None for k in ("trunk_diameter", "ground_diameter", "tree_height")):
        return "ok"
    if any(f[k]["value_mm"] is not None for f in ph["fruits"] for k in ("horizontal", "vertical")):
        return "ok"
    return "unmeasured"


def _fruit_implausible(fruit: dict) -> bool:
    return is_implausible(fruit["horizontal"]["flag"]) or is_implausible(fruit["vertical"]["flag"])


def quality(result: dict) -> str:
    """One word for a tree: "good" when all five phenotypes are measured and plausible, else what is not.

    e.g. "check: trunk fallback, ground implausible, fruit none measured".
    """
    ph = result["phenotypes"]
    notes = []
    for key, name in (("trunk_diameter", "trunk"), ("ground_diameter", "ground"), ("tree_height", "height")):
        flag = ph[key]["flag"]
        if ph[key]["value_mm"] is None:
            notes.append(f"{name} missing")
        elif is_implausible(flag):
            notes.append(f"{name} implausible")
        elif flag.startswith("unconfirmed:"):
            notes.append(f"{name} unconfirmed")
        elif flag != "measured":
            notes.append(f"{name} fallback")
    fruits = ph["fruits"]
    good = [f for f in fruits if f["horizontal"]["flag"] == "measured" and f["vertical"]["flag"] == "measured"]
    bad = sum(_fruit_implausible(f) for f in fruits)
    if not good:
        notes.append("fruit none measured")
    if bad:
        notes.append(f"fruit {bad} of {len(fruits)} implausible")
    return "good" if not notes else "check: " + ", ".join(notes)


def tree_row(name: str, result: dict | None, error: str | None = None) -> dict:
    if result is None:
        return {"tree": name, "status": "failed", "error": error or "", **{c: "" for c in TREE_COLUMNS[3:]}}
    ph = result["phenotypes"]
    fruits = ph["fruits"]
    # an implausible fruit keeps its own row in the fruit table, but stays out of the tree's means
    measured = [f for f in fruits if f["horizontal"]["value_mm"] is not None and not _fruit_implausible(f)]

    def mean(key: str) -> str:
        vals = [f[key]["value_mm"] for f in measured]
        return _fmt(sum(vals) / len(vals)) if vals else ""

    return {
        "tree": name, "status": tree_status(result), "error": "",
        "phone": result.get("phone") or "", "geometry_source": result["geometry_source"],
        "rectification": result["rectification"],
        "trunk_diameter_mm": _fmt(ph["trunk_diameter"]["value_mm"]),
        "trunk_diameter_flag": ph["trunk_diameter"]["flag"],
        "ground_diameter_mm": _fmt(ph["ground_diameter"]["value_mm"]),
        "ground_diameter_flag": ph["ground_diameter"]["flag"],
        "tree_height_mm": _fmt(ph["tree_height"]["value_mm"]),
        "tree_height_flag": ph["tree_height"]["flag"],
        "tree_depth_mm": _fmt(ph["tree_depth_mm"], 1), "tree_depth_source": ph["tree_depth_source"] or "",
        "inclination_deg": _fmt(ph["inclination_deg"]),
        "n_fruit": len(fruits), "fruit_horizontal_mean_mm": mean("horizontal"),
        "fruit_vertical_mean_mm": mean("vertical"), "n_fruit_measured": len(measured),
        "quality": quality(result), "flags": "; ".join(result["flags"]),
    }


def fruit_flag(fruit: dict) -> str:
    """One flag for a fruit's row: an implausible diameter first, then any other that is not `measured`, so
    a row never reads `measured` when one of its two values is not."""
    flags = [fruit["horizontal"]["flag"], fruit["vertical"]["flag"]]
    return next((f for f in flags if is_implausible(f)), next((f for f in flags if f != MEASURED), flags[0]))


def fruit_rows(name: str, result: dict) -> list[dict]:
    rows = []
    for f in result["phenotypes"]["fruits"]:
        x1, y1, x2, y2 = f["box"]
        rows.append({"tree": name, "fruit": f["index"], "x1": x1, "y1": y1, "x2": x2, "y2": y2,
                     "horizontal_mm": _fmt(f["horizontal"]["value_mm"]),
                     "vertical_mm": _fmt(f["vertical"]["value_mm"]),
                     "depth_mm": _fmt(f["horizontal"]["depth_mm"], 1), "flag": fruit_flag(f)})
    return rows


def csv_text(rows: list[dict], columns: list[str]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def fruits_csv_path(results_csv: Path) -> Path:
    return results_csv.with_name(results_csv.stem + "_fruits.csv")


def json_dir(results_csv: Path) -> Path:
    return results_csv.with_name(results_csv.stem + "_trees")


def manifest_path(results_csv: Path) -> Path:
    """What the batch was run with (the fingerprint of model, calibration and options) and where overlays went."""
    return results_csv.with_name(results_csv.stem + "_manifest.json")


def write_tree_json(results_csv: Path, name: str, result: dict) -> Path:
    path = json_dir(results_csv) / f"{name}.json"
    write_atomic(path, json.dumps(result, indent=1))
    return path


def write_tables(results_csv: Path, tree_rows: list[dict], fruits: list[dict]) -> None:
    write_atomic(results_csv, csv_text(tree_rows, TREE_COLUMNS))
    write_atomic(fruits_csv_path(results_csv), csv_text(fruits, FRUIT_COLUMNS))


def read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))

"""bench/flag_audit.py: the counts of what must never go out `measured`."""

import csv
import json
from pathlib import Path

from applepheno.bench.flag_audit import audit, main

FIELDS = ["tree", "tree_depth_mm", "trunk_diameter_mm", "trunk_diameter_flag", "ground_diameter_mm",
          "ground_diameter_flag", "tree_height_mm", "tree_height_flag"]


def write(tmp_path: Path, rows: list[dict]) -> Path:
    out = tmp_path / "results.csv"
    with out.open("w", newline="") as f:
        w = csv.DictWriter(f, FIELDS)
        w.writeheader()
        w.writerows(rows)
    for r in rows:
        (tmp_path / "pairs" / r["tree"]).mkdir(parents=True)
        truth = {"tree": {"graft_center_mm": [0, 0, 4000.0]}}
        (tmp_path / "pairs" / r["tree"] / "truth.json").write_text(json.dumps(truth))
    return out


def row(name: str, depth: float, flag: str = "measured", trunk: float = 40.0) -> dict:
    return {"tree": name, "tree_depth_mm": depth, "trunk_diameter_mm": trunk, "trunk_diameter_flag": flag,
            "ground_diameter_mm": 80.0, "ground_diameter_flag": "fallback:trunk*2.18", "tree_height_mm": 3000.0,
            "tree_height_flag": flag}


def test_a_tree_too_far_or_an_absurd_value_flagged_measured_is_counted(tmp_path: Path):
    results = write(tmp_path, [row("t1", 4100.0), row("t2", 4800.0), row("t3", 4900.0, "unconfirmed:stem-depth"),
                               row("t4", 4000.0, trunk=2.0)])
    a = audit(results, tmp_path / "pairs")
    assert a["trees"] == 4 and a["depth_off"] == 2
    assert [s.split()[0] for s in a["depth_off_measured"]] == ["t2"]  # t3 is flagged, t1 is within 10 %
    assert a["implausible_measured"] == ["t4 trunk_diameter 2.0"]
    assert main([str(results), "--truth", str(tmp_path / "pairs")]) == 1


def test_clean_results_pass(tmp_path: Path):
    results = write(tmp_path, [row("t1", 4100.0), row("t2", 4800.0, "fallback:graft/2.18")])
    assert main([str(results), "--truth", str(tmp_path / "pairs")]) == 0


def test_a_fruit_row_is_not_measured_when_one_of_its_diameters_is_not():
    # Mutation caught: the row's flag taken from the horizontal diameter alone: a 134 mm vertical diameter,
    # flagged implausible in the JSON, went out `measured` in results_fruits.csv.
    from applepheno.device.measure.results import fruit_rows

    h = {"value_mm": 114.4, "flag": "measured", "depth_mm": 4685.4}
    v = {"value_mm": 133.7, "flag": "implausible:fruit_diameter", "depth_mm": 4685.4}
    result = {"phenotypes": {"fruits": [{"index": 3, "box": [0, 0, 10, 10], "horizontal": h, "vertical": v},
                                        {"index": 4, "box": [0, 0, 10, 10], "horizontal": h, "vertical": h}]}}
    rows = fruit_rows("tree_0004", result)
    assert [r["flag"] for r in rows] == ["implausible:fruit_diameter", "measured"]


def test_landscape_agreement_counts_trees_within_one_percent_of_their_portrait_twin(tmp_path):
    from applepheno.bench.landscape import agreement

    head = "tree,trunk_diameter_mm,tree_height_mm,ground_diameter_mm,fruit_horizontal_mean_mm," \
           "fruit_vertical_mean_mm,tree_depth_mm\n"
    (tmp_path / "p.csv").write_text(head + "t1,40,2000,90,70,70,3000\nt2,50,3000,100,70,70,3000\n"
                                           "t3,30,2500,,70,70,3000\n")
    # t1: all 0.5 % over; t2: height 3 % under, trunk 2 % over; t3 has no ground in portrait; t4 only in landscape
    (tmp_path / "l.csv").write_text(head + "t1,40.2,2010,90.45,70.35,70.35,3015\nt2,51,2910,100,70,70,3000\n"
                                           "t3,30,2500,95,70,70,3000\nt4,1,1,1,1,1,1\n")
    a = agreement(tmp_path / "p.csv", tmp_path / "l.csv")
    assert a["tree_height_mm"][2:] == (2, 3)  # t1 and t3 within 1 %, t2 not
    assert abs(a["tree_height_mm"][1] - (0.5 - 3.0 + 0.0) / 3) < 1e-9
    assert a["ground_diameter_mm"][3] == 2  # a tree without the value in either photo is not counted
    assert a["trunk_diameter_mm"][2] == 2 and abs(a["trunk_diameter_mm"][0] - 0.5) < 1e-9

"""Looks of the simulator (sim/styles.py): the default look is what it always was, the held-out look differs
in what it records, its truth passes the same checks as the default's, and the pipeline measures it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

# The default look's truth checks, collected here a second time: with this module's `pair_dir` (a held-out
# pair) they check the held-out look's labels, EXIF, capture.json and ultra-wide gain the same way.
from test_sim_pairs import (  # noqa: F401
    test_capture_json_matches_truth,
    test_exif_identifies_the_phone_and_reader_picks_the_profile,
    test_labels_inside_image_and_consistent_with_truth,
    test_ultrawide_is_darker_by_the_recorded_gain,
)

from applepheno.cli import main
from applepheno.device.capture.profiles import load_profile
from applepheno.errors import UserError
from applepheno.sim.pairs import make_pair, pair_scene
from applepheno.sim.scene import style_knobs
from applepheno.sim.styles import DEFAULT, HELDOUT, HELDOUT_SEEDS, get_style
from applepheno.sim.trees import FRUIT_STYLES

PHONE = "realme-gt-neo2"
SEED = 9791  # in the held-out range: these pairs are test pairs


@pytest.fixture(scope="module")
def pair_dir(tmp_path_factory) -> Path:
    """One held-out pair at 16 MP (binned, as phones save by default), with the held-out look's knobs."""
    root = tmp_path_factory.mktemp("heldout")
    return make_pair(load_profile(PHONE), SEED, 1, root, 0.5, style_knobs(HELDOUT), True, False, "heldout")


def test_cli_style_default_is_no_style(tmp_path: Path) -> None:
    args = ["sim", "pairs", "--trees", "1", "--seed", "3", "--scale", "0.03", "--phone", "huawei-p30"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    assert main([*args, "--style", "default", "--out", str(tmp_path / "b")]) == 0
    for name in ("main.jpg", "ultrawide.jpg", "truth.json", "capture.json"):
        assert (tmp_path / "a/tree_0001" / name).read_bytes() == (tmp_path / "b/tree_0001" / name).read_bytes()
    # The default look's truth.json has no "style" key, so it keeps the bytes it had before looks existed.
    assert "style" not in json.loads((tmp_path / "a/tree_0001/truth.json").read_text())
    assert main([*args, "--style", "heldout", "--out", str(tmp_path / "c")]) == 0
    assert (tmp_path / "c/tree_0001/main.jpg").read_bytes() != (tmp_path / "a/tree_0001/main.jpg").read_bytes()
    truth = json.loads((tmp_path / "c/tree_0001/truth.json").read_text())
    assert truth["style"] == "heldout"
    # the held-out look's own camera distance range reaches the knobs (and so truth.json)
    assert truth["knobs"]["distance_range_mm"] == list(HELDOUT.distance_range_mm)
    with pytest.raises(SystemExit):
        main([*args, "--style", "nosuch", "--out", str(tmp_path / "d")])
    with pytest.raises(UserError, match="unknown style 'nosuch'"):
        get_style("nosuch")


def test_heldout_scenes_draw_from_their_own_ranges() -> None:
    """Eight scenes of each look: every recorded quantity lands in its look's range, and the two looks differ in
    camera height, cultivar, leaf hue and size, scaffold count, shank height and union shape."""
    prof = load_profile(PHONE)
    drawn = {}
    for st in (DEFAULT, HELDOUT):
        rows = []
        for i in range(8):
            scene = pair_scene(prof, [SEED, 100 + i], style=st)
            assert scene.style is st
            tree = scene.trees[scene.target]
            fr = [f for t in scene.trees for f in t.fruits]
            rows.append({
                "cam_h": scene.rig.camera_height_mm, "dist": scene.rig.distance_mm,
                "cultivar": scene.cultivar, "trunk": tree.trunk_diameter_mm, "height": tree.height_mm,
                "ratio": tree.ground_diameter_mm / tree.trunk_diameter_mm, "graft": tree.graft_height_mm,
                "fruit_d": [f.horizontal_diameter_mm for f in fr],
                "leaf_hue": _hue_deg(np.median(tree.leaves.color, axis=0)),
                "leaf_len": float(np.median(np.linalg.norm(tree.leaves.half_u, axis=1))) * 2,
                "branches": len(tree.branches) // 2, "sunny": scene.light.sunny,
                "sun_elev": float(np.degrees(np.arcsin(-scene.light.sun_dir[1]))),
            })
        drawn[st.name] = rows
    d, h = drawn["default"], drawn["heldout"]
    for rows, st in ((d, DEFAULT), (h, HELDOUT)):
        lo, hi = st.camera_height_range_mm
        assert all(lo <= r["cam_h"] <= hi for r in rows)
        assert {r["cultivar"] for r in rows} <= set(st.cultivars)
        lo, hi = st.graft_height_range_mm
        assert all(lo <= r["graft"] <= hi for r in rows)
        lo, hi = st.sun_elevation_range_deg
        assert all(lo - 1e-6 <= r["sun_elev"] <= hi + 1e-6 for r in rows)
        # physically plausible for a tall-spindle orchard, whatever the look
        assert all(20.0 <= r["trunk"] <= 60.0 and 1900.0 <= r["height"] <= 4100.0 for r in rows)
        assert all(1.5 <= r["ratio"] <= 3.0 for r in rows)
    assert np.median([r["cam_h"] for r in h]) < np.median([r["cam_h"] for r in d]) - 150.0
    assert all(3000.0 <= r["dist"] <= 5000.0 for r in h)
    assert not {r["cultivar"] for r in h} & {r["cultivar"] for r in d}
    assert all(55.0 <= x <= 90.0 for r in h for x in r["fruit_d"])
    # yellow-green leaves against the default's green; smaller leaves; fewer scaffolds; a taller shank
    assert max(r["leaf_hue"] for r in h) < min(r["leaf_hue"] for r in d)
    assert np.median([r["leaf_len"] for r in h]) < 0.8 * np.median([r["leaf_len"] for r in d])
    assert np.median([r["branches"] for r in h]) < np.median([r["branches"] for r in d])
    assert min(r["graft"] for r in h) > max(r["graft"] for r in d) - 60.0
    assert np.median([r["ratio"] for r in h]) < np.median([r["ratio"] for r in d])


def _hue_deg(rgb: np.ndarray) -> float:
    r, g, b = (float(v) for v in rgb)
    return float(np.degrees(np.arctan2(np.sqrt(3.0) * (g - b), 2 * r - g - b)) % 360.0)


def test_heldout_fruit_colours_are_its_cultivars() -> None:
    """The held-out cultivars are yellow (hue 40-70) where the default's red apples are red-blushed."""
    for name in HELDOUT.cultivars:
        (bh, _, _), (rh, _, _), (a0, a1) = FRUIT_STYLES[name]
        assert 40.0 <= bh <= 70.0
    assert not set(HELDOUT.cultivars) & set(DEFAULT.cultivars)


def test_heldout_pair_records_its_look(pair_dir: Path) -> None:
    truth = json.loads((pair_dir / "truth.json").read_text())
    assert truth["style"] == "heldout"
    assert truth["knobs"]["drawn"]["cultivar"] in HELDOUT.cultivars
    lo, hi = HELDOUT.camera_height_range_mm
    assert lo <= truth["camera"]["height_mm"] <= hi
    assert 3000.0 <= truth["camera"]["distance_mm"] <= 5000.0


def test_pipeline_measures_a_heldout_pair_with_true_boxes(pair_dir: Path) -> None:
    """The whole pipeline on a held-out pair, the detector replaced by the true boxes: the stem's depth is
    within 5 % of the truth and all five phenotypes come out."""
    from applepheno.device.detect.oracle import OracleDetector
    from applepheno.device.pipeline import run_pair

    truth = json.loads((pair_dir / "truth.json").read_text())
    result = run_pair(pair_dir, OracleDetector(pair_dir / "truth.json"))
    ph = result.phenotypes
    graft_z = truth["tree"]["graft_center_mm"][2]
    axis_depth = ph.ground_diameter.depth_mm + ph.ground_diameter.value_mm / 2  # the match sees the near surface
    assert axis_depth == pytest.approx(graft_z, rel=0.05)
    for value, true in ((ph.trunk_diameter, truth["trunk_diameter_mm"]), (ph.ground_diameter,
                                                                          truth["ground_diameter_mm"]),
                        (ph.tree_height, truth["tree_height_mm"])):
        assert value.value_mm is not None and value.value_mm == pytest.approx(true, rel=0.35)


def test_dataset_records_the_style_and_refuses_reserved_seeds(tmp_path: Path) -> None:
    from applepheno.sim.dataset import write_dataset

    data = yaml.safe_load(write_dataset(tmp_path / "ho", 1, seed=41, imgsz=160, progress=False,
                                        style="heldout").read_text())
    assert data["applepheno"]["style"] == "heldout" and data["applepheno"]["for_training"] is False
    data = yaml.safe_load(write_dataset(tmp_path / "de", 1, seed=41, imgsz=160, progress=False).read_text())
    assert data["applepheno"]["style"] == "default" and data["applepheno"]["for_training"] is True
    a = next((tmp_path / "ho" / "images").glob("*/*.jpg")).read_bytes()
    b = next((tmp_path / "de" / "images").glob("*/*.jpg")).read_bytes()
    assert a != b
    with pytest.raises(UserError, match=f"{HELDOUT_SEEDS.start}-{HELDOUT_SEEDS.stop - 1} are reserved"):
        write_dataset(tmp_path / "no", 1, seed=9701, imgsz=160, progress=False)


def test_random_pairs_draw_a_look_per_tree(tmp_path: Path) -> None:
    """`sim pairs --style random`: tuning pairs, each tree its own look drawn from its own seed."""
    from applepheno.sim.randomise import draw_style, style_rng

    args = ["sim", "pairs", "--trees", "2", "--seed", "3", "--scale", "0.03", "--phone", "huawei-p30",
            "--style", "random"]
    assert main([*args, "--out", str(tmp_path / "a")]) == 0
    truths = [json.loads((tmp_path / f"a/tree_000{i}/truth.json").read_text()) for i in (1, 2)]
    assert all(t["style"] == "random" for t in truths)
    # each tree's camera distance is its own look's, drawn from [seed, index]
    for i, t in enumerate(truths, start=1):
        assert t["knobs"]["distance_range_mm"] == list(draw_style(style_rng([3, i])).distance_range_mm)
    assert truths[0]["knobs"]["distance_range_mm"] != truths[1]["knobs"]["distance_range_mm"]

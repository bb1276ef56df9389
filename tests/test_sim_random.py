"""The random look (sim/randomise.py): one Style per image drawn from its seed, inside documented meta-ranges,
recorded beside the dataset, never on the held-out seeds; the fixed looks are untouched by its fields."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import yaml

from applepheno.errors import UserError
from applepheno.sim.randomise import (
    FRUIT_KINDS,
    META,
    RANDOM,
    STYLE_STREAM,
    TEXTURE_VARIANTS,
    draw_style,
    meta_table,
    out_of_range,
    style_rng,
)
from applepheno.sim.scene import Knobs, make_scene, style_knobs
from applepheno.sim.styles import DEFAULT, HELDOUT, HELDOUT_SEEDS

DOCS = Path(__file__).resolve().parents[1] / "docs" / "sim_styles.md"


def _roundtrip(d: dict) -> dict:
    return json.loads(json.dumps(d))  # tuples become lists, as in the metadata files


def test_draw_is_deterministic_per_seed_and_differs_between_seeds() -> None:
    a = draw_style(style_rng([5, 1]))
    assert a == draw_style(style_rng([5, 1]))
    assert a.name == RANDOM
    others = [draw_style(style_rng(s)) for s in ([5, 2], [6, 1], [1, 5])]
    for o in others:
        assert o != a
        # not one field by chance: most of the look changes with the seed
        diff = [k for k, v in a.as_dict().items() if o.as_dict()[k] != v]
        assert len(diff) > 0.8 * len(META)
    # the look's stream is not the scene's: a scene seeded [5, 1] does not draw the same numbers
    assert style_rng([5, 1]).random() != np.random.default_rng([5, 1]).random()
    assert style_rng(7).random() == np.random.default_rng([7, STYLE_STREAM]).random()


def test_every_drawn_value_lies_within_its_meta_range() -> None:
    draws = [draw_style(style_rng([11, i])) for i in range(300)]
    for st in draws:
        assert out_of_range(st) == [], st
    # broad: together the draws reach both ends of the size-like meta-ranges, and every kind shows up
    for name in ("trunk_diameter_range_mm", "tree_height_range_mm", "graft_height_range_mm",
                 "camera_height_range_mm", "distance_range_mm", "leaf_half_length_range_mm"):
        (lo, hi), = set(META[name])
        span = hi - lo
        assert min(getattr(s, name)[0] for s in draws) < lo + 0.1 * span, name
        assert max(getattr(s, name)[1] for s in draws) > hi - 0.1 * span, name
    assert {s.cultivars[0] for s in draws} == set(FRUIT_KINDS)
    assert {s.sunny_p for s in draws} == {0.0, 1.0}
    assert {s.texture_variant for s in draws} == set(TEXTURE_VARIANTS)
    nets = [s.hail_net_opacity > 0 for s in draws]
    assert 0.2 < np.mean(nets) < 0.5
    assert len({s.jpeg_quality for s in draws}) > 20 and len({s.focal_scale for s in draws}) == len(draws)
    # young trees are thin: the age latent ties trunk and height together
    trunk = [np.mean(s.trunk_diameter_range_mm) for s in draws]
    height = [np.mean(s.tree_height_range_mm) for s in draws]
    assert np.corrcoef(trunk, height)[0, 1] > 0.5


def test_range_check_catches_values_outside() -> None:
    """A mutation check of the checker itself: each broken field is reported."""
    st = draw_style(style_rng([3, 3]))
    assert out_of_range(st) == []
    bad = {
        "trunk_diameter_range_mm": (10.0, 30.0),
        "texture_variant": 1,  # the held-out look's tiles
        "graft_height_range_mm": (300.0, 200.0),  # low above high
        "shank_profile": (0.5, 0.6),
        "soil_rgb": (0.1, 0.2, 0.9),  # blue soil
        "fruit_colour": ((200.0, 0.5, 0.5), st.fruit_colour[1], st.fruit_colour[2]),
        "wire_heights_mm": (100.0,),
    }
    for name, value in bad.items():
        problems = out_of_range(replace(st, **{name: value}))
        assert problems and any(name.split("_rgb")[0] in p or "fruit" in p or "texture" in p for p in problems), name
    # the fixed looks are not draws of the random one
    assert out_of_range(HELDOUT) and out_of_range(DEFAULT)


def test_docs_carry_the_meta_table() -> None:
    text = DOCS.read_text()
    assert meta_table() in text, "docs/sim_styles.md: paste the output of sim.randomise.meta_table()"
    for name in META:
        assert f"`{name}`" in text


def test_fixed_looks_keep_their_knobs_and_scenes() -> None:
    """The fields the random look added are off in the fixed looks: their knobs are the old ones."""
    assert style_knobs(DEFAULT) == Knobs()
    for st in (DEFAULT, HELDOUT):
        assert st.hail_net_opacity == 0.0 and st.fruit_colour is None and st.focal_scale == 1.0
        k = style_knobs(st)
        assert (k.lens_blur_px, k.noise_sigma, k.jpeg_quality) == (0.6, 1.5, 92)


def test_scene_uses_the_drawn_look() -> None:
    """A scene made with a drawn style lands in that style's ranges (so the recorded draw is what was seen)."""
    for i in range(3):
        st = draw_style(style_rng([8, i]))
        knobs = style_knobs(st)
        assert (knobs.jpeg_quality, knobs.noise_sigma, knobs.lens_blur_px) == (st.jpeg_quality, st.noise_sigma,
                                                                                st.lens_blur_px)
        scene = make_scene(np.random.default_rng([8, i]), knobs, vfov_half_deg=33.0, wide=False, style=st)
        tree = scene.trees[scene.target]
        assert st.trunk_diameter_range_mm[0] <= tree.trunk_diameter_mm <= st.trunk_diameter_range_mm[1]
        assert st.graft_height_range_mm[0] <= tree.graft_height_mm <= st.graft_height_range_mm[1]
        assert st.camera_height_range_mm[0] <= scene.rig.camera_height_mm <= st.camera_height_range_mm[1]
        assert scene.cultivar == st.cultivars[0] and scene.light.sunny == (st.sunny_p == 1.0)
        assert [w.radius_mm for w in scene.wires] == [st.wire_radius_mm] * 2 * len(st.wire_heights_mm)
        base = np.array([f.base_color for t in scene.trees for f in t.fruits])
        if len(base):
            from applepheno.sim.scene import hsv_color

            want = hsv_color(np.random.default_rng(0), *st.fruit_colour[0], (0.0, 0.0, 0.0))
            assert np.abs(np.median(base, axis=0) - want).max() < 0.12


def test_hail_net_veils_the_sky_only() -> None:
    from applepheno.sim.background import _hail_net

    st = replace(draw_style(style_rng([1, 1])), hail_net_opacity=0.5, hail_net_rgb=(0.0, 0.0, 0.0),
                 hail_net_height_mm=4500.0)
    dx = np.zeros((2, 3), np.float32)
    dy = np.array([[-1.0] * 3, [1.0] * 3], np.float32)  # row 0 looks up, row 1 down
    dz = np.ones((2, 3), np.float32)
    rgb = np.full((2, 3, 3), 0.8, np.float32)
    _hail_net(rgb, st, dx, dy, dz, (0.0, 0.0, 0.0), 1200.0, 200.0, 0.4)
    assert np.all(rgb[1] == np.float32(0.8))
    assert np.all((rgb[0] < 0.6) & (rgb[0] > 0.0))


@pytest.fixture(scope="module")
def random_set(tmp_path_factory) -> Path:
    from applepheno.sim.dataset import write_dataset

    root = tmp_path_factory.mktemp("random") / "set"
    write_dataset(root, 3, seed=23, imgsz=128, progress=False, style=RANDOM)
    return root


def test_random_dataset_records_each_images_draw(random_set: Path) -> None:
    data = yaml.safe_load((random_set / "data.yaml").read_text())["applepheno"]
    assert data["style"] == "random" and data["for_training"] is True
    images = sorted(random_set.glob("images/*/*.jpg"))
    metas = sorted(random_set.glob("meta/*/*.json"))
    assert len(images) == len(metas) == 3
    assert not list(random_set.glob("labels/*/*.json"))  # Ultralytics' label folders hold .txt only
    seen = []
    for m in metas:
        rec = json.loads(m.read_text())
        split, stem = m.parent.name, m.stem
        assert rec["image"] == f"images/{split}/{stem}.jpg" and (random_set / rec["image"]).is_file()
        assert (random_set / rec["labels"]).is_file()
        assert rec["seed"] == [23, int(stem.rsplit("_", 1)[1])]
        drawn = draw_style(style_rng(rec["seed"]))
        assert rec["style"] == _roundtrip(drawn.as_dict())
        assert rec["style_seed"] == [*rec["seed"], STYLE_STREAM]
        assert rec["knobs"]["jpeg_quality"] == drawn.jpeg_quality
        assert rec["knobs"]["noise_sigma"] == drawn.noise_sigma
        assert rec["cultivar"] == drawn.cultivars[0] and rec["sunny"] == (drawn.sunny_p == 1.0)
        seen.append(json.dumps(rec["style"], sort_keys=True))
    assert len(set(seen)) == 3  # one look per image


def test_random_images_differ_from_the_default_look(random_set: Path, tmp_path: Path) -> None:
    """Same seeds, other look: a random set that ignored its draws would repeat the default set's bytes."""
    from applepheno.sim.dataset import write_dataset

    write_dataset(tmp_path / "de", 3, seed=23, imgsz=128, progress=False)
    for a in sorted(random_set.glob("images/*/*.jpg")):
        b = tmp_path / "de" / a.relative_to(random_set)
        assert b.is_file() and a.read_bytes() != b.read_bytes()
    assert not (tmp_path / "de" / "meta").exists()
    assert "style_draws" not in yaml.safe_load((tmp_path / "de" / "data.yaml").read_text())["applepheno"]


def test_random_dataset_refuses_heldout_seeds(tmp_path: Path) -> None:
    from applepheno.sim.dataset import write_dataset
    from applepheno.sim.preview import write_preview

    for seed in (HELDOUT_SEEDS.start, HELDOUT_SEEDS.stop - 1):
        with pytest.raises(UserError, match="reserved"):
            write_dataset(tmp_path / "no", 1, seed=seed, imgsz=96, progress=False, style=RANDOM)
        with pytest.raises(UserError, match="reserved"):
            write_preview(tmp_path / "no.png", 1, seed, 96, [RANDOM])
    assert not (tmp_path / "no").exists() and not (tmp_path / "no.png").exists()


def test_cli_random_dataset_and_preview(tmp_path: Path) -> None:
    from applepheno.cli import main

    assert main(["sim", "dataset", "--style", "random", "--images", "1", "--seed", "4", "--imgsz", "96",
                 "--out", str(tmp_path / "ds")]) == 0
    assert len(list((tmp_path / "ds").glob("meta/*/*.json"))) == 1
    assert main(["sim", "preview", "--style", "random", "--scenes", "2", "--seed", "4", "--width", "72",
                 "--out", str(tmp_path / "p.png")]) == 0
    assert (tmp_path / "p.png").stat().st_size > 1000
    # `sim pairs --style random` draws a look per tree (tests/test_sim_styles.py); an unknown look is refused
    with pytest.raises(SystemExit):
        main(["sim", "pairs", "--style", "nosuch", "--out", str(tmp_path / "pp")])

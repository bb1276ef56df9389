"""The plausibility table: every rule flags what breaks it, keeps the number, and lets a sound tree through."""

from __future__ import annotations

import pytest

from applepheno.device.measure.phenotypes import FruitValue, Phenotypes, Value
from applepheno.device.measure.plausibility import RANGES, check_phenotypes, is_implausible


def _tree(trunk=40.0, ground=90.0, height=3000.0, incl=3.0, depth=3000.0, fruits=((70.0, 66.0),)) -> Phenotypes:
    fv = [FruitValue(i, (0, 0, 1, 1), Value(h, "measured"), Value(v, "measured")) for i, (h, v) in enumerate(fruits)]
    return Phenotypes(Value(trunk, "measured"), Value(ground, "measured"), Value(height, "measured"), fv, incl,
                      depth, "stem median")


def test_a_sound_tree_passes_untouched():
    phen = _tree()
    assert check_phenotypes(phen) == []
    assert [v.flag for v in (phen.trunk_diameter, phen.ground_diameter, phen.tree_height)] == ["measured"] * 3


def test_the_85_degree_trunk_of_a_full_resolution_tree_is_not_measured():
    """The case seen on a 64 MP tree: trunk 1.26 mm, ground 2.74 mm, inclination 85 degrees, flagged measured."""
    phen = _tree(trunk=1.26, ground=2.74, incl=85.0)
    broken = check_phenotypes(phen)
    assert broken[:2] == ["inclination", "trunk_diameter"] and "ground_diameter" in broken
    assert phen.trunk_diameter.flag == "implausible:inclination"  # the first rule it broke
    assert phen.ground_diameter.flag == "implausible:ground_diameter"
    assert phen.trunk_diameter.value_mm == 1.26  # the number is kept for a person to read
    assert phen.trunk_diameter.detail["plausibility"]["flag_was"] == "measured"


@pytest.mark.parametrize(("kwargs", "rule", "flagged"), [
    ({"trunk": 150.0, "ground": 240.0}, "trunk_diameter", ("trunk_diameter",)),
    ({"ground": 9.5, "trunk": 9.0}, "ground_diameter", ("ground_diameter",)),
    ({"trunk": 60.0, "ground": 50.0}, "ground_below_trunk", ("trunk_diameter", "ground_diameter")),
    ({"height": 9000.0}, "tree_height", ("tree_height",)),
    ({"incl": -40.0}, "inclination", ("trunk_diameter",)),
    ({"depth": 12000.0}, "depth", ("trunk_diameter", "ground_diameter", "tree_height")),
])
def test_each_tree_rule_flags_what_breaks_it(kwargs, rule, flagged):
    phen = _tree(**kwargs)
    assert rule in check_phenotypes(phen)
    for name in flagged:
        v = getattr(phen, name)
        assert is_implausible(v.flag) and v.value_mm is not None, name
    for name in {"trunk_diameter", "ground_diameter", "tree_height"} - set(flagged):
        assert not is_implausible(getattr(phen, name).flag), name


def test_fruit_rules_flag_one_fruit_and_leave_the_others():
    phen = _tree(fruits=((70.0, 66.0), (203.0, 190.0), (60.0, 110.0)))
    assert check_phenotypes(phen) == ["fruit_diameter", "fruit_shape"]
    ok, big, tall = phen.fruits
    assert ok.horizontal.flag == ok.vertical.flag == "measured"
    assert big.horizontal.flag == big.vertical.flag == "implausible:fruit_diameter"
    assert tall.horizontal.flag == "implausible:fruit_shape" and tall.vertical.flag == "implausible:fruit_shape"


def test_range_edges_hold():
    phen = _tree(trunk=RANGES["ground_diameter"].lo, ground=RANGES["ground_diameter"].lo,
                 height=RANGES["tree_height"].hi, incl=RANGES["inclination"].hi, depth=RANGES["depth"].lo)
    assert check_phenotypes(phen) == []


def test_fallback_values_are_checked_too():
    phen = _tree(trunk=200.0, ground=436.0)
    phen.trunk_diameter.flag = "fallback:graft/2.18"
    check_phenotypes(phen)
    assert phen.trunk_diameter.flag == "implausible:trunk_diameter"
    assert phen.trunk_diameter.detail["plausibility"]["flag_was"] == "fallback:graft/2.18"


def _result(phen: Phenotypes) -> dict:
    return {"phenotypes": phen.as_dict(), "flags": [], "geometry_source": "profile", "rectification": "capture.json"}


def test_quality_says_good_only_when_all_five_are_measured_and_plausible():
    from applepheno.device.measure.results import quality, tree_row

    phen = _tree(fruits=((70.0, 66.0), (72.0, 70.0)))
    check_phenotypes(phen)
    assert quality(_result(phen)) == "good"
    phen = _tree(trunk=1.26, ground=2.74, incl=85.0, fruits=((70.0, 66.0), (203.0, 190.0)))
    check_phenotypes(phen)
    phen.tree_height.flag = "fallback:depth-of-fruit#3"
    q = quality(_result(phen))
    assert q == "check: trunk implausible, ground implausible, height fallback, fruit 1 of 2 implausible"
    row = tree_row("t", _result(phen))
    assert row["quality"] == q
    assert row["fruit_horizontal_mean_mm"] == "70.00" and row["n_fruit_measured"] == 1  # the 203 mm one left out

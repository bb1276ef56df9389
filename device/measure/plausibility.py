"""Physical ranges a measured tree must fall in: a value outside keeps its number but is never `measured`.

A detector that is wrong in the ways detectors are (a branch taken for the trunk, a wire for its edge, a
tree of the next row for the target) still yields numbers, and nothing in the pinhole model objects to a
1 mm trunk or a 200 mm apple. These checks do: each rule is a range from the biology of orchard apple
trees, chosen wide enough that no tree or fruit a survey meets falls outside it, and with nothing tuned to
any simulator. A failed value is flagged `implausible:<rule>` and its detail says the range and the flag it
had, so a person can still read what was measured.

The table (docs/plausibility.md explains each range):

| rule | applies to | range |
|---|---|---|
| trunk_diameter | trunk diameter, 10 cm above the graft | 8 - 120 mm |
| ground_diameter | ground (graft union) diameter | 10 - 250 mm |
| ground_below_trunk | ground diameter / trunk diameter | >= 1.0 |
| tree_height | tree height | 0.8 - 6.0 m |
| inclination | the trunk's lean from vertical | <= 35 degrees |
| depth | the tree's (stem's) depth | 0.8 - 8.0 m |
| fruit_diameter | each fruit's horizontal and vertical diameter | 20 - 120 mm |
| fruit_shape | each fruit's vertical / horizontal diameter | 0.6 - 1.6 |
"""

from __future__ import annotations

from dataclasses import dataclass

IMPLAUSIBLE = "implausible:"


@dataclass(frozen=True)
class Range:
    lo: float
    hi: float
    unit: str

    def holds(self, value: float) -> bool:
        return self.lo <= value <= self.hi

    def text(self) -> str:
        return f"{self.lo:g}-{self.hi:g} {self.unit}"


RANGES: dict[str, Range] = {
    "trunk_diameter": Range(8.0, 120.0, "mm"),
    "ground_diameter": Range(10.0, 250.0, "mm"),
    "ground_below_trunk": Range(1.0, float("inf"), "x trunk"),
    "tree_height": Range(800.0, 6000.0, "mm"),
    "inclination": Range(0.0, 35.0, "deg"),
    "depth": Range(800.0, 8000.0, "mm"),
    "fruit_diameter": Range(20.0, 120.0, "mm"),
    "fruit_shape": Range(0.6, 1.6, "vertical / horizontal"),
}


def is_implausible(flag: str) -> bool:
    return flag.startswith(IMPLAUSIBLE)


def flag_implausible(value, rule: str, observed: float) -> None:
    """Mark a phenotypes.Value as failing `rule`; the first failed rule is the one the flag names."""
    if value.value_mm is None or is_implausible(value.flag):
        return
    value.detail.setdefault("plausibility", {"rule": rule, "observed": round(float(observed), 3),
                                             "range": RANGES[rule].text(), "flag_was": value.flag})
    value.flag = IMPLAUSIBLE + rule


def check_phenotypes(phen) -> list[str]:
    """Flag every value of a phenotypes.Phenotypes that breaks a rule; returns the rules broken, in order."""
    broken: list[str] = []

    def fail(rule: str, observed: float, *values) -> None:
        for v in values:
            flag_implausible(v, rule, observed)
        if rule not in broken:
            broken.append(rule)

    trunk, ground, height = phen.trunk_diameter, phen.ground_diameter, phen.tree_height
    depth = phen.tree_depth_mm
    if depth is not None and not RANGES["depth"].holds(depth):
        fail("depth", depth, trunk, ground, height)
    if phen.inclination_deg is not None and not RANGES["inclination"].holds(abs(phen.inclination_deg)):
        # a "trunk" leaning like that is a branch or a wire, and so is the width read across it
        fail("inclination", abs(phen.inclination_deg), trunk)
    for name, v in (("trunk_diameter", trunk), ("ground_diameter", ground), ("tree_height", height)):
        if v.value_mm is not None and not RANGES[name].holds(v.value_mm):
            fail(name, v.value_mm, v)
    if trunk.value_mm and ground.value_mm is not None:
        ratio = ground.value_mm / trunk.value_mm
        if not RANGES["ground_below_trunk"].holds(ratio):
            fail("ground_below_trunk", ratio, trunk, ground)  # which one is wrong is not known: both
    for f in phen.fruits:
        for v in (f.horizontal, f.vertical):
            if v.value_mm is not None and not RANGES["fruit_diameter"].holds(v.value_mm):
                fail("fruit_diameter", v.value_mm, v)
        h, w = f.vertical.value_mm, f.horizontal.value_mm
        if h and w and not RANGES["fruit_shape"].holds(h / w):
            fail("fruit_shape", h / w, f.horizontal, f.vertical)
    return broken

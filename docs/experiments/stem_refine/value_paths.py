"""Which way each tree's trunk and ground were read in each hold, and whether the landscape twins that
disagree with portrait by more than 1 % took another way. An ab_options run made once per hold
(PREFIX_portrait, PREFIX_landscape-left, PREFIX_landscape-right) on `bench.landscape`'s pairs:

    python docs/experiments/stem_refine/value_paths.py runs/sr/t64_oracle runs/landscape_tune64/pairs defaults
"""

import json
import sys
from pathlib import Path

HOLDS = ("portrait", "landscape-left", "landscape-right")


def path_of(value: dict, name: str) -> str:
    """The way a value was read; a flag that only doubts it (unconfirmed:...) is not another way."""
    flag = value["flag"].split(" (")[0]
    if flag.startswith("fallback"):
        return flag
    return value.get("method") or "edges"


def main(prefix: str, pairs: Path, variant: str) -> None:
    trees = sorted(p.stem for p in (Path(f"{prefix}_portrait") / variant / "results_trees").glob("*.json"))
    for name in ("trunk_diameter", "ground_diameter"):
        same_path, other_path = [], []
        print(f"\n{name}: error % against the truth, and the way it was read, per hold")
        for t in trees:
            got = {}
            for h in HOLDS:
                p = json.loads((Path(f"{prefix}_{h}") / variant / "results_trees" / f"{t}.json").read_text())
                truth = json.loads((pairs / h / t / "truth.json").read_text())[f"{name}_mm"]
                v = p["phenotypes"][name]
                got[h] = (v["value_mm"], path_of(v, name), truth)
            cells = [f"{100 * (v / tr - 1):+6.1f} {how[:26]:26s}" if v else f"{'-':>6s} {how[:26]:26s}"
                     for v, how, tr in got.values()]
            print(f"  {t}: " + " | ".join(cells))
            pv, ph, _ = got["portrait"]
            for h in HOLDS[1:]:
                lv, lh, _ = got[h]
                if pv and lv:
                    (same_path if lh == ph else other_path).append(abs(lv / pv - 1) * 100)
        for label, d in (("same way as portrait", same_path), ("another way", other_path)):
            d = sorted(d)
            if d:
                print(f"  landscape twins read {label}: {len(d)}, |L/P - 1| median {d[len(d) // 2]:.1f} %, "
                      f"within 1 %: {sum(x <= 1 for x in d)}")


if __name__ == "__main__":
    main(sys.argv[1], Path(sys.argv[2]), sys.argv[3])

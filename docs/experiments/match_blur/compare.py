"""Each variant of a tune.sh OUT against a base variant: per run, the base's MAPE % (trunk, height, ground,
fruit H, fruit V) and each variant minus it, in points; then cells better / worse and the mean change, for all
runs, the random look's runs and the rest.

    python docs/experiments/match_blur/compare.py OUT [BASE]        (BASE: def)"""
import re
import sys
from pathlib import Path

import numpy as np

root, base = Path(sys.argv[1]), sys.argv[2] if len(sys.argv) > 2 else "def"
table: dict[str, dict[str, np.ndarray]] = {}
for ab in sorted(root.glob("*/ab.md")):
    for line in ab.read_text().splitlines():
        m = re.match(r"\| (\S+) \|", line)
        values = [float(x) for x in re.findall(r"([\d.]+) \(n=", line)]
        if m and len(values) == 5:
            table.setdefault(ab.parent.name, {})[m.group(1)] = np.array(values)
variants = sorted({v for r in table.values() for v in r} - {base})
print("run".ljust(46), base.ljust(34), "  ".join(v.ljust(30) for v in variants))
changes: dict[str, list] = {v: [] for v in variants}
for run, r in table.items():
    if base not in r:
        continue
    line = run[:45].ljust(46) + " ".join(f"{x:6.2f}" for x in r[base]) + "  "
    for v in variants:
        if v in r:
            d = r[v] - r[base]
            changes[v].append((run, d))
            line += " ".join(f"{x:+5.2f}" for x in d) + "  "
    print(line)


def is_random(run: str) -> bool:
    return "r92" in run or "random" in run


for v, rows in changes.items():
    d = np.array([x for _, x in rows])
    rnd = np.array([x for r, x in rows if is_random(r)])
    rest = np.array([x for r, x in rows if not is_random(r)])
    print(f"{v}: {len(d)} runs, better in {(d < 0).sum()} cells, worse in {(d > 0).sum()}, of {d.size}; "
          f"mean change {np.round(d.mean(0), 2)}; random look {np.round(rnd.mean(0), 2) if len(rnd) else '-'}; "
          f"the rest {np.round(rest.mean(0), 2) if len(rest) else '-'}")

"""The stem-edge stage's time inside real 64 MP runs, one trunk probe against five (true boxes, so no detector).

    python docs/experiments/trunk_probes/time_edges.py runs/accuracy/pairs_final
"""

import statistics
import sys
import time
from pathlib import Path

from applepheno.device import pipeline as P
from applepheno.device.detect.oracle import OracleDetector
from applepheno.device.measure.phenotypes import MeasureOptions

read_stem_edges = P.read_stem_edges
times_ms: list[float] = []


def timed(*args, **kwargs):
    t = time.perf_counter()
    out = read_stem_edges(*args, **kwargs)
    times_ms.append((time.perf_counter() - t) * 1000)
    return out


P.read_stem_edges = timed
pairs = sorted(Path(sys.argv[1]).glob("tree_*"))[:10]
for probes in (1, 5, 1, 5):
    times_ms.clear()
    for pair in pairs:
        P.run_pair(pair, OracleDetector(pair / "truth.json", all_trees=True),
                   P.PipelineOptions(measure=MeasureOptions(trunk_probes=probes)))
    print(f"{probes} probe(s): read_stem_edges median {statistics.median(times_ms):.2f} ms, "
          f"max {max(times_ms):.2f} ms over {len(times_ms)} trees")

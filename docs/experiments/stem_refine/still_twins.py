"""The still scenes (still.sh) against each other and against the usual renders, per tree; run from the
repository root: python docs/experiments/stem_refine/still_twins.py"""

from pathlib import Path

from applepheno.bench.landscape import AGREE_COLUMNS, agreement

pairs = {"still-left vs still-portrait": ("runs/s9605/o_still-portrait", "runs/s9605/o_still-left"),
         "portrait vs still-portrait (motion only)": ("runs/s9605/o_still-portrait", "runs/s9605/o_portrait"),
         "landscape-left vs portrait (usual, 20 trees)": ("runs/s9605/o_portrait", "runs/s9605/o_landscape-left")}
print("| pair | " + " | ".join(l for _, l in AGREE_COLUMNS) + " |")
for name, (a, b) in pairs.items():
    ag = agreement(Path(a) / "landscape/results.csv", Path(b) / "landscape/results.csv")
    cells = (f"{m:.1f} / {x:+.1f} / {k} of {n}" for m, x, k, n in (ag[c] for c, _ in AGREE_COLUMNS))
    print(f"| {name} | " + " | ".join(cells) + " |")

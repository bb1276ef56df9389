"""Each twin of a portrait photo against it, tree by tree: a second portrait photo (second_photo.py) and the
two landscape holds. An ab_options run per hold, PREFIX_HOLD/VARIANT/results.csv:

    python docs/experiments/stem_refine/twins.py runs/s9605/o landscape
"""

import sys
from pathlib import Path

from applepheno.bench.landscape import AGREE_COLUMNS, agreement

TWINS = ("portrait-again", "landscape-left", "landscape-right")


def main(prefix: str, variant: str) -> None:
    portrait = Path(f"{prefix}_portrait") / variant / "results.csv"
    print("| twin | " + " | ".join(label for _, label in AGREE_COLUMNS) + " |")
    print("|---" * (len(AGREE_COLUMNS) + 1) + "|")
    for twin in TWINS:
        csv = Path(f"{prefix}_{twin}") / variant / "results.csv"
        if not csv.is_file():
            continue
        agree = agreement(portrait, csv)
        print(f"| {twin} | " + " | ".join(f"{m:.1f} / {b:+.1f} / {k} of {n}"
                                         for m, b, k, n in (agree[c] for c, _ in AGREE_COLUMNS)) + " |")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])

"""Another photo of `bench.landscape`'s scenes from the same place. By default a second portrait photo:
the same scene, rig and phone pose as the portrait twin, only the sensor noise drawn anew (so also the
JPEG's rounding); measuring both says how far two photos of one tree agree when nothing but the noise
differs. `--still` renders a hold with nothing moving between the two exposures (fruit and leaves), and
`--noise-shift 0` keeps the noise, so that the still twins differ from the usual ones by the motion alone.

    python docs/experiments/stem_refine/second_photo.py --trees 20 --seed 9605 --scale 1.0 \\
        --out runs/landscape_9605/pairs/portrait-again
    python docs/experiments/stem_refine/second_photo.py --trees 10 --seed 9605 --hold left --still \\
        --noise-shift 0 --out runs/landscape_9605/pairs/landscape-left-still
"""

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from applepheno.device.capture.profiles import load_profile
from applepheno.sim.pairs import pair_scene, render_pair, tree_seed, write_pair
from applepheno.sim.scene import Knobs

NOISE_SEED_SHIFT = 7919  # any shift: the rig's own seed and seed + 1 (the ultra-wide's) must not recur


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--trees", type=int, default=20)
    p.add_argument("--seed", type=int, default=9605)
    p.add_argument("--scale", type=float, default=1.0)
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--hold", choices=("portrait", "left", "right"), default="portrait")
    p.add_argument("--still", action="store_true", help="nothing moves between the two exposures")
    p.add_argument("--noise-shift", type=int, default=NOISE_SEED_SHIFT)
    args = p.parse_args(argv)
    knobs = Knobs(fit_landscape=True) if args.hold == "portrait" else Knobs(landscape=args.hold)
    if args.still:
        # the motion knobs scale motions drawn anyway, so the scene is otherwise the same
        knobs = replace(knobs, fruit_motion_mm=0.0, leaf_motion_mm=0.0)
    prof = load_profile("realme-gt-neo2")
    for i in range(1, args.trees + 1):
        out = args.out / f"tree_{i:04d}"
        if (out / "truth.json").is_file():
            continue
        scene = pair_scene(prof, tree_seed(args.seed, i), knobs)
        scene.rig.noise_seed += args.noise_shift
        write_pair(render_pair(prof, scene, args.scale), out, True, False)
        print(f"{i}/{args.trees} {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

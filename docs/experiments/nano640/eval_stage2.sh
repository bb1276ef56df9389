#!/bin/bash
# The YOLOv5n after stage 2 (COMMAND_stage2.sh), scored as the mixed YOLOv5s runs were
# (docs/experiments/two_pass/eval_epoch1.sh), cut to what a CPU hour allows: the ncnn export in two passes over
# the frame, AP inside the tree on the default look's val split (one 1280x960 pass and two passes), real fruit,
# and the phenotype table of the README's default-look 64 MP trees (seed 9101).
set -x
cd /work/main
W=${W:-runs/train/n_mix/weights/best.pt}
C=${C:-runs/candidate_nmix}
E=${E:-runs/eval_nmix}
mkdir -p $E
.venv/bin/python -m applepheno export ncnn --weights $W --out $C --imgsz 1280 960 --two-pass frame > $E/export.log 2>&1
SIDE=$(ls $C/*.yaml | head -1)
.venv/bin/python -m applepheno val --weights $W --data ../shared/data/apples-bbch81 --imgsz 640 > $E/real_val.txt 2>&1
cat > $E/ap.py <<'PY'
import json, sys
from applepheno.bench.detector_map import detector_map50
from applepheno.device.detect.two_pass import TwoPassSettings
side = sys.argv[1]
for data in ("data/sim300-1280-paper/data.yaml",):
    for label, tp in (("one pass 1280", None), ("two passes, frame", TwoPassSettings(region="frame", window_px=1280))):
        r = detector_map50(side, "ncnn", data, split="val", two_pass=tp, inside_tree=True)
        print(json.dumps({"data": data, "how": label, "inside_tree": {"map50": r["map50"], "ap50": r["ap50_per_class"]},
                          "all_labels": r["all_labels"], "images": r["images"], "input_px": r["input_px_mean"]}), flush=True)
PY
.venv/bin/python $E/ap.py $SIDE > $E/ap.jsonl 2> $E/ap.log
.venv/bin/python -m applepheno measure runs/accuracy/pairs_final --model $SIDE --out $E/default30.csv > $E/measure_default.log 2>&1
.venv/bin/python -m applepheno evaluate $E/default30.csv --truth runs/accuracy/pairs_final > $E/eval_default.txt 2>&1
echo done > $E/DONE

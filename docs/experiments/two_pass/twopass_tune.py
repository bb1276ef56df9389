import json, sys, time
from applepheno.bench.detector_map import detector_map50
from applepheno.device.detect.two_pass import TwoPassSettings
side, data, lim = sys.argv[1], sys.argv[2], int(sys.argv[3])
for label, tp in (("one", None), ("two drop_cut", TwoPassSettings()), ("two keep cut", TwoPassSettings(drop_cut=False))):
    t = time.time()
    r = detector_map50(side, "ncnn", data, split="val", limit=lim, two_pass=tp, inside_tree=True)
    print(label, json.dumps({k: r[k] for k in ("map50", "ap50_per_class", "input_px_mean")}), f"{time.time()-t:.0f}s", flush=True)

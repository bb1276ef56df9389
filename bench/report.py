"""bench/results/latest.json and latest.md: every figure with its machine, threads, model file and command."""

from __future__ import annotations

import json
import math
from pathlib import Path

from applepheno.bench.detection import PAPER_DETECT_MS
from applepheno.bench.whole_tree import PAPER_TREE_S, STAGES


def _f(v, nd: int = 1, unit: str = "") -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    return f"{v:.{nd}f}{unit}"


def _table(head: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return lines


def _section_head(lines: list[str], title: str, sec: dict | None) -> bool:
    lines += ["", f"## {title}", ""]
    if not sec:
        lines.append("not run")
        return False
    meta = sec.get("meta", {})
    if meta:
        lines.append(f"*command: `{meta.get('command', '?')}`, {meta.get('generated_utc', '?')}, "
                     f"{meta.get('wall_s', 0):.0f} s; other processes used {meta.get('other_load_cores', 0):.2f} "
                     f"cores meanwhile*")
        if meta.get("note"):
            lines += ["", f"> {meta['note']}"]
        lines.append("")
    if sec.get("not_run"):
        lines.append(f"not run: {sec['not_run']}")
        return False
    return True


def targets(results: dict) -> list[dict]:
    """The issue's targets, each with the measured value and whether it was met (None = not measured)."""
    out = []
    det = (results.get("detect") or {}).get("rows", {})
    floor = (results.get("floor") or {}).get("floor_ms", {})

    def med(label: str, size: str) -> float | None:
        row = det.get(f"{label}|{size}")
        return row["net"]["median_ms"] if row and "net" in row else None

    size = "640x480"
    fp32 = [(r["label"], r["net"]["median_ms"]) for r in det.values()
            if r.get("size") == size and "net" in r and "int8" not in r["label"]]
    if fp32 and floor.get(size):
        label, best = min(fp32, key=lambda x: x[1])
        ratio = best / floor[size]
        out.append({"target": "fp32 detection at 640x480 within 1.2x of the FLOP floor (best backend)",
                    "value": f"{label}: {best:.1f} ms = {ratio:.2f}x floor {floor[size]:.1f} ms", "met": ratio <= 1.2})
    i8 = med("onnxruntime int8", size)
    acc = (results.get("int8") or {}).get("accuracy") or {}
    if i8 is not None:
        drop = acc.get("drop_points")
        ok_acc = None if drop is None or acc.get("random_weights") else drop <= 1.0
        met = False if i8 >= 30.0 else ok_acc  # None: fast enough, accuracy not (meaningfully) measured
        acc_size = (results.get("int8") or {}).get("size")
        acc_txt = ("mAP not measured" if drop is None else
                   f"mAP@0.5 drop {drop:.2f} points" + (f" at {acc_size}" if acc_size and acc_size != size else "")
                   + (" (random weights: meaningless)" if acc.get("random_weights") else ""))
        out.append({"target": "int8 detection under 30 ms with mAP@0.5 within 1 point",
                    "value": f"{i8:.1f} ms; {acc_txt}", "met": met})
    own = (results.get("model") or {}).get("own_size")
    if own and own != size:
        rows = [(r["label"], r["net"]["median_ms"]) for r in det.values()
                if r.get("size") == own and "net" in r and "int8" not in r["label"]]
        if rows:
            label, best = min(rows, key=lambda x: x[1])
            ncnn = med("ncnn (our files)", own)
            out.append({"target": f"the shipped detector at its own input {own}: under the paper's 190 ms "
                                  "(best fp32 backend)",
                        "value": f"{label}: {best:.1f} ms" + (f"; ncnn (our files) {ncnn:.1f} ms" if ncnn else ""),
                        "met": best < 190.0})
            own_i8 = med("onnxruntime int8", own)
            if own_i8 is not None:
                out.append({"target": f"int8 at the shipped input {own}: faster than its best fp32 backend",
                            "value": f"{own_i8:.1f} vs {best:.1f} ms ({label})", "met": own_i8 < best})
    inter = ((results.get("detect") or {}).get("ours_vs_pnnx") or {}).get("sizes", {})
    for sz in ("640x640", "640x480"):
        if sz in inter:  # interleaved in one process: the fairer comparison
            ours, peer, how = inter[sz]["ours_ms"], inter[sz]["pnnx_ms"], "interleaved in one process"
        else:
            ours, peer, how = med("ncnn (our files)", sz), med("ncnn (pnnx files)", sz), "separate processes"
        if ours and peer:
            out.append({"target": f"our NCNN files no slower than pnnx's in the same ncnn ({sz})",
                        "value": f"{ours:.1f} vs {peer:.1f} ms = {ours / peer:.3f}x, {how} (issue 5 allows 1.05x)",
                        "met": ours / peer <= 1.05})
    trees = (results.get("tree") or {}).get("phones", {})
    rm = trees.get("realme-gt-neo2")
    if rm and "stages" in rm:
        total, rss = rm["stages"]["total"]["median_ms"], rm["peak_rss_mib"]
        out.append({"target": "whole 64 MP Realme tree under 1 s with peak memory under 1.5 GiB",
                    "value": f"{total:.0f} ms, {rss:.0f} MiB", "met": total < 1000 and rss < 1536})
    for phone, t in trees.items():
        if "stages" in t:
            total = t["stages"]["total"]["median_ms"]
            out.append({"target": f"paper: a tree within {PAPER_TREE_S:.0f} s ({phone}, {t['main_mp']} MP)",
                        "value": f"{total / 1000:.2f} s", "met": total < PAPER_TREE_S * 1000})
    return out


def markdown(results: dict) -> str:
    m = results.get("machine", {})
    model = results.get("model", {})
    lines = ["# applepheno benchmarks", "",
             f"Machine: **{m.get('cpu', '?')}**, {m.get('usable_cores', '?')} usable of {m.get('logical_cores', '?')} "
             f"logical cores, flags {', '.join(m.get('cpu_flags', [])) or '-'}; kernel {m.get('kernel', '?')}; "
             + ", ".join(f"{k} {v}" for k, v in (m.get("versions") or {}).items() if v),
             f"Threads: **{results.get('threads', '?')}** for every detector, BLAS/OpenMP pools pinned by env. "
             f"Last command: `{results.get('command', '?')}` ({results.get('generated_utc', '?')}); each section "
             "below names the command and time that produced it.",
             f"Model: {model.get('weights', '?')}"
             + (" - **random weights**: timings are valid, accuracy figures are not" if model.get("random_weights")
                else "") + "."]
    busy = [f"{name} ({sec['meta']['other_load_cores']:.2f} cores)" for name, sec in results.items()
            if isinstance(sec, dict) and (sec.get("meta") or {}).get("note")]
    if busy:
        lines += ["", "> **Measured on a busy machine**: other processes kept cores busy during " + ", ".join(busy)
                  + ". Those timings are inflated; take final figures with `make bench` on a quiet machine."]
    quick = [name for name, sec in results.items() if isinstance(sec, dict) and (sec.get("meta") or {}).get("quick")]
    if quick:
        lines += ["", f"> Sections from a `--quick` run (too few runs for final figures): {', '.join(quick)}."]

    tg = targets(results)
    lines += ["", "## Targets", ""]
    lines += _table(["target", "measured", "met"],
                    [[t["target"], t["value"], {True: "yes", False: "**no**", None: "n/a"}[t["met"]]] for t in tg])

    fl = results.get("floor")
    if _section_head(lines, "FLOP floor", fl):
        s = fl["sgemm"]
        lines.append(f"sgemm: **{s['gflops']:.0f} GFLOP/s** on {s['threads']} threads ({s['method']}; "
                     f"per size {s['gflops_per_size']}). Model FLOPs: {fl['convention']}.")
        lines.append("")
        lines += _table(["input HxW", "GMACs", "GFLOPs", "floor ms", "ONNX"],
                        [[sz, _f(v["macs"] / 1e9, 3), _f(v["gflops"], 2), _f(fl["floor_ms"][sz], 1), v["file"]]
                         for sz, v in fl["model_flops"].items()])

    de = results.get("detect")
    if _section_head(lines, "Detection per image", de):
        lines.append(f"{de['threads']} threads; network alone (`Detector.run`) and whole call (letterbox + network + "
                     f"decode + NMS); median/p90 over {de['rounds']} rounds x {de['runs_per_round']} runs after "
                     f"{de['warmup']} warm-up runs per round, the second round in reverse order (a process stops "
                     f"timing after {de.get('max_config_s')} s once 3 runs are done: see the runs column); "
                     f"OMP_WAIT_POLICY {de.get('omp_wait_policy', 'library default')}; image {de['image']}. "
                     f"Ratios: median / paper's {PAPER_DETECT_MS:.0f} ms, median / FLOP floor (the fp32 floor, also "
                     "for int8, whose arithmetic peaks higher). Input 640x480 is H x W (portrait, the photos' 3:4).")
        lines.append("")
        rows = []
        for r in de["rows"].values():
            if "net" not in r:
                rows.append([r["label"], r["size"], 0, f"failed: {r['error']}", "", "", "", "", "", "",
                             r["model_file"]])
                continue
            rows.append([r["label"], r["size"], r["net"]["runs"], _f(r["net"]["median_ms"]), _f(r["net"]["p90_ms"]),
                         _f(r["call"]["median_ms"]), _f(r["net_over_190"], 2), _f(r["net_over_floor"], 2),
                         " / ".join(_f(x) for x in r["round_medians_ms"]), _f(r["peak_rss_mib"], 0),
                         r["model_file"]])
        lines += _table(["backend", "HxW", "runs", "net median ms", "net p90 ms", "call median ms", "x 190 ms",
                         "x floor", "round medians ms", "peak RSS MiB", "model file"], rows)
        ovp = de.get("ours_vs_pnnx") or {}
        lines += ["", "Our NCNN files vs pnnx's, runs interleaved in one process (bench/detect_speed.py): "]
        if ovp.get("sizes"):
            lines.append("")
            lines += _table(["HxW", "ours median ms", "pnnx median ms", "ours / pnnx", "runs each", "fp16 storage"],
                            [[sz, _f(v["ours_ms"]), _f(v["pnnx_ms"]), _f(v["ratio"], 3), len(v["ours_runs_ms"]),
                              v.get("fp16_storage")] for sz, v in ovp["sizes"].items()])
        else:
            lines[-1] += f"not run ({ovp.get('not_run', 'absent')})."

    i8 = results.get("int8")
    if _section_head(lines, "int8 (onnxruntime static quantization)", i8):
        q = i8.get("quantization", {})
        lines.append(f"{q.get('format')}, activations {q.get('activations')}, weights {q.get('weights')}, "
                     f"{q.get('calibration')} calibration on {i8.get('calibration_images')} images "
                     f"({i8.get('calibration_source')}) through the detector's letterbox. "
                     f"Sidecar: {i8.get('sidecar')}.")
        if "reduce_range" in q:
            lines.append(f"Weights {q.get('weights_bits')}-bit (reduce_range {q['reduce_range']}, chosen "
                         f"{q.get('range_chosen')}); quantised on {q.get('cpu')}, flags "
                         f"{', '.join(q.get('cpu_flags') or []) or 'none of avx2/avx512/vnni/amx'}.")
        acc = i8.get("accuracy")
        lines.append("")
        if not acc or acc.get("not_run"):
            lines.append(f"mAP@0.5: not run ({(acc or {}).get('not_run', 'no validation split')}).")
        else:
            lines += _table(["model", "mAP@0.5", "mAP@0.5:0.95", "images", "split"],
                            [["fp32 onnxruntime", _f(acc["fp32"]["map50"], 4), _f(acc["fp32"]["map50_95"], 4),
                              acc["fp32"]["images"], acc["data"]],
                             ["int8 onnxruntime", _f(acc["int8"]["map50"], 4), _f(acc["int8"]["map50_95"], 4),
                              acc["int8"]["images"], acc["data"]]])
            lines.append("")
            lines.append(f"drop {acc['drop_points']:.2f} points on {q.get('cpu', '?')} "
                         f"({', '.join(q.get('cpu_flags') or []) or '-'}); offered by the device runtime: "
                         f"**{'yes' if acc['offered'] else 'no'}**"
                         + (" (random weights: the comparison says nothing about a trained model)"
                            if acc.get("random_weights") else ""))

    dc = results.get("decode")
    if _section_head(lines, "JPEG decode (cv2.imread, one thread)", dc):
        lines.append(f"{dc['file']} ({dc['file_mib']} MiB)")
        lines.append("")
        lines += _table(["flag", "decoded WxH", "median ms", "p90 ms", "runs"],
                        [[v["flag"], f"{v['decoded_wh'][0]}x{v['decoded_wh'][1]}", _f(v["median_ms"]),
                          _f(v["p90_ms"]), v["runs"]] for v in dc["per_reduction"].values()])

    tr = results.get("tree")
    if _section_head(lines, "Whole tree (two JPEGs -> five phenotypes)", tr):
        lines.append(f"device.pipeline.run_pair with default PipelineOptions, detector {tr['detector']}; median over "
                     f"{tr['runs']} runs after {tr['warmup']} warm-up in a fresh process per phone; peak RSS of that "
                     f"process (detector included). Boxes: {tr.get('boxes', 'the detector')}. "
                     f"Paper: within {PAPER_TREE_S:.0f} s per tree.")
        lines.append("")
        rows = []
        for phone, t in tr["phones"].items():
            if "stages" not in t:
                rows.append([phone, "-", f"failed: {t.get('error')}"] + [""] * (len(STAGES) + 1))
                continue
            rows.append([phone, f"{t['main_mp']} MP", f"{t['virtual']['size_px'][0]}x{t['virtual']['size_px'][1]}"]
                        + [_f(t["stages"][s]["median_ms"], 0) for s in STAGES] + [_f(t["peak_rss_mib"], 0)])
        lines += _table(["phone", "main", "virtual WxH"] + [f"{s} ms" for s in STAGES] + ["peak RSS MiB"], rows)
        for phone, t in tr["phones"].items():
            if "phenotypes" in t:
                lines.append("")
                lines.append(f"{phone}: main decoded at 1/{t.get('main_decode_reduction', '?')}, ultra-wide "
                             f"resampled x{t.get('ultrawide_upscale', '?')} into the virtual image; "
                             f"{t['detections']} boxes; flags {t['flags'] or 'none'}")

    sm = results.get("sim")
    if _section_head(lines, "Simulator speed", sm):
        res = sm.get("result") or {}
        lines.append(f"bench/sim_speed.py measure_sim_speed, {sm.get('threads', 1)} thread(s), fresh process "
                     f"(peak RSS {_f(sm.get('peak_rss_mib'), 0)} MiB)")
        lines.append("")
        lines += _table(["figure", "value"], [[k, _f(v, 3) if isinstance(v, float) else v] for k, v in res.items()
                                              if isinstance(v, (int, float, str))]
                        + [[f"target {k}", v] for k, v in (res.get("targets") or {}).items()])

    ac = results.get("accuracy")
    if _section_head(lines, "Accuracy (paper Table 3 layout)", ac):
        lines.append(f"from {ac['source']}; {ac['trees']} trees")
        lines.append("")
        phen = ac.get("phenotypes") or []
        rows = []
        for metric, key, unit in (("MAPE", "mape_pct", "%"), ("MAE", "mae_mm", "mm"), ("RMSE", "rmse_mm", "mm")):
            rows.append([f"{metric} ({unit}) ours"] + [_f(ac["ours"][k][key], 2) for k, _ in phen])
            rows.append([f"{metric} ({unit}) paper"] + [_f(ac["paper"][k][key], 2) for k, _ in phen])
        rows.append(["n"] + [str(ac["ours"][k]["n"]) for k, _ in phen])
        lines += _table([""] + [title for _, title in phen], rows)
        if ac.get("fruit_recall") is not None:
            lines += ["", f"fruit recall {_f(ac['fruit_recall'], 3)}, precision {_f(ac.get('fruit_precision'), 3)}"]
    lines.append("")
    return "\n".join(lines)


def write_report(results: dict, out_dir: str | Path) -> tuple[Path, Path]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    results = {**results, "targets": targets(results)}
    js, md = out_dir / "latest.json", out_dir / "latest.md"
    for path, text in ((js, json.dumps(results, indent=1, default=str)), (md, markdown(results))):
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(text)
        tmp.replace(path)
    return js, md

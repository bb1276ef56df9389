"""A static HTML report of a batch: one folder that opens from disk, with no server and no external URL.

index.html holds the table of trees (sortable by any column, filterable by text, status and flags, with the
flags highlighted), a thumbnail of each tree's overlay linking to the full overlay and to the tree's JSON, the
distributions of the five phenotypes and, given the truth, the measured-vs-true scatter plots and Table 3. The
overlays and JSON records are linked (or copied) into the folder, so it can be zipped and read anywhere.
"""

from __future__ import annotations

import html
import json
import math
import os
import shutil
from pathlib import Path

from applepheno.device.measure import results as res
from applepheno.errors import UserError

THUMB_PX = 160  # the thumbnail fits this square
# column key, header, kind (num sorts as a number), flag column or None
COLUMNS = [
    ("tree", "tree", "text", None),
    ("status", "status", "text", None),
    ("trunk_diameter_mm", "trunk mm", "num", "trunk_diameter_flag"),
    ("ground_diameter_mm", "ground mm", "num", "ground_diameter_flag"),
    ("tree_height_mm", "height mm", "num", "tree_height_flag"),
    ("n_fruit", "fruit", "num", None),
    ("fruit_horizontal_mean_mm", "fruit h mm", "num", None),
    ("fruit_vertical_mean_mm", "fruit v mm", "num", None),
    ("tree_depth_mm", "depth mm", "num", None),
    ("quality", "quality", "text", None),
    ("flags", "flags", "text", None),
]

CSS = """
body{font:14px system-ui,sans-serif;margin:1.2em;color:#222}
h1{font-size:1.4em;margin:0 0 .3em} h2{font-size:1.15em;margin:1.2em 0 .4em}
.controls{margin:.6em 0;display:flex;gap:.8em;align-items:center;flex-wrap:wrap}
table{border-collapse:collapse} td,th{border:1px solid #ccc;padding:3px 6px;vertical-align:middle}
th{background:#eee;cursor:pointer;user-select:none;position:sticky;top:0}
th.asc::after{content:" \\25B2"} th.desc::after{content:" \\25BC"}
td.num{text-align:right;font-variant-numeric:tabular-nums}
td.flag{background:#fff1c2} td.flag small{color:#7a4b00} td.flags{max-width:28em;font-size:12px;color:#7a4b00}
tr.failed td{background:#fbd5d5} tr.unmeasured td{background:#fde6c8}
img.thumb{max-width:THUMBpx;max-height:THUMBpx;display:block} .summary span{margin-right:1.2em}
img.plot{max-width:100%} .tbl3 td{text-align:right} .missing{color:#999}
""".replace("THUMB", str(THUMB_PX))

JS = """
(function(){
  var table=document.getElementById('trees'), body=table.tBodies[0];
  var rows=Array.prototype.slice.call(body.rows);
  var text=document.getElementById('filter'), status=document.getElementById('status'),
      flagged=document.getElementById('flagged'), shown=document.getElementById('shown');
  function apply(){
    var q=text.value.toLowerCase(), s=status.value, f=flagged.checked, n=0;
    rows.forEach(function(r){
      var ok=(!q||r.textContent.toLowerCase().indexOf(q)>=0)&&(!s||r.dataset.status===s)&&(!f||r.dataset.flagged==='1');
      r.style.display=ok?'':'none'; if(ok)n++;
    });
    shown.textContent=n+' of '+rows.length+' trees shown';
  }
  [text,status,flagged].forEach(function(el){el.addEventListener('input',apply);el.addEventListener('change',apply);});
  Array.prototype.forEach.call(table.tHead.rows[0].cells,function(th,i){
    if(!th.dataset.kind)return;
    th.addEventListener('click',function(){
      var asc=!th.classList.contains('asc');
      Array.prototype.forEach.call(table.tHead.rows[0].cells,function(c){c.classList.remove('asc','desc');});
      th.classList.add(asc?'asc':'desc');
      var num=th.dataset.kind==='num';
      rows.sort(function(a,b){
        var x=a.cells[i].dataset.v, y=b.cells[i].dataset.v;
        if(num){x=x===''?NaN:+x;y=y===''?NaN:+y;
          if(isNaN(x)&&isNaN(y))return 0; if(isNaN(x))return 1; if(isNaN(y))return -1;
          return asc?x-y:y-x;}
        return asc?x.localeCompare(y):y.localeCompare(x);
      });
      rows.forEach(function(r){body.appendChild(r);});
    });
  });
  apply();
})();
"""


def _place(src: Path, dst: Path) -> None:
    """A hard link where the file system allows it (no second copy of 10,000 overlays), else a copy."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    tmp = dst.with_name(f".{dst.name}.tmp")
    tmp.unlink(missing_ok=True)
    try:
        os.link(src, tmp)
    except OSError:
        shutil.copyfile(src, tmp)
    os.replace(tmp, dst)


def _thumbnail(src: Path, dst: Path) -> bool:
    import cv2

    if dst.exists() and dst.stat().st_mtime >= src.stat().st_mtime:
        return True
    img = cv2.imread(str(src), cv2.IMREAD_COLOR)
    if img is None:
        return False
    h, w = img.shape[:2]
    k = THUMB_PX / max(h, w)
    small = cv2.resize(img, (max(1, round(w * k)), max(1, round(h * k))), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, 85])
    if ok:
        res.write_atomic_bytes(dst, buf.tobytes())
    return bool(ok)


def _floats(rows: list[dict], key: str) -> list[float]:
    return [float(r[key]) for r in rows if r.get(key)]


def distributions_png(rows: list[dict], fruits: list[dict], out_png: Path) -> Path:
    """Histograms of the five phenotypes: three per tree, the fruit diameters per fruit."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    series = [("Trunk diameter (mm)", _floats(rows, "trunk_diameter_mm")),
              ("Ground diameter (mm)", _floats(rows, "ground_diameter_mm")),
              ("Tree height (mm)", _floats(rows, "tree_height_mm")),
              ("Fruit horizontal (mm), per fruit", _floats(fruits, "horizontal_mm")),
              ("Fruit vertical (mm), per fruit", _floats(fruits, "vertical_mm"))]
    fig, axes = plt.subplots(1, 5, figsize=(20, 3.6))
    for ax, (title, vals) in zip(axes, series):
        if vals:
            ax.hist(vals, bins=min(30, max(5, int(math.sqrt(len(vals))) + 1)), color="#4a7f3a")
            ax.set_title(f"{title}\nn={len(vals)}, median {sorted(vals)[len(vals) // 2]:.1f}", fontsize=9)
        else:
            ax.set_title(f"{title}\nnothing measured", fontsize=9)
        ax.set_ylabel("count")
    fig.tight_layout()
    out_png.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_png.with_name(f".{out_png.stem}.tmp.png")
    fig.savefig(tmp, dpi=90, metadata={"Software": None})
    plt.close(fig)
    os.replace(tmp, out_png)
    return out_png


def _table3_html(report: dict) -> str:
    from applepheno.device.measure.evaluate import PAPER_TABLE3, PHENOTYPES

    head = "".join(f"<th>{html.escape(t)}</th>" for _, t in PHENOTYPES)
    lines = [f"<table class='tbl3'><thead><tr><th></th>{head}</tr></thead><tbody>"]
    for label, idx in (("MAPE (%)", 0), ("MAE (mm)", 1), ("RMSE (mm)", 2)):
        ours = []
        for k, _ in PHENOTYPES:
            e = report["table"][k]
            v = (e.mape_pct, e.mae_mm, e.rmse_mm)[idx]
            ours.append("-" if math.isnan(v) else f"{v:.2f}")
        lines.append(f"<tr><th>{label} ours</th>" + "".join(f"<td>{v}</td>" for v in ours) + "</tr>")
        lines.append(f"<tr><th>{label} paper</th>"
                     + "".join(f"<td>{PAPER_TABLE3[k][idx]:.2f}</td>" for k, _ in PHENOTYPES) + "</tr>")
    lines.append("<tr><th>n</th>" + "".join(f"<td>{report['table'][k].n}</td>" for k, _ in PHENOTYPES) + "</tr>")
    lines.append("</tbody></table>")
    lines.append(f"<p>{report['trees']} trees with truth; fruit recall {report['fruit_recall']:.3f} "
                 f"({report['fruit_matched']}/{report['fruit_true']} true fruit at least "
                 f"{report['min_visible']:.0%} visible, IoU &ge; {report['iou_min']}), fruit precision "
                 f"{report['fruit_precision']:.3f}.</p>")
    return "\n".join(lines)


def _cell(row: dict, key: str, kind: str, flag_key: str | None) -> str:
    v = row.get(key, "") or ""
    cls = [kind] if kind == "num" else []
    flag = row.get(flag_key, "") if flag_key else ""
    title = ""
    if flag and flag != "measured":
        cls.append("flag")
        title = f" title='{html.escape(flag, quote=True)}'"
    if key == "quality" and v and v != "good":
        cls.append("flag")  # "check: ..." says what to look at
    if key == "flags":
        cls.append("flags")
        v = v or row.get("error", "")
    shown = html.escape(str(v)) if v != "" else "<span class='missing'>-</span>"
    if title:
        shown += f"<br><small>{html.escape(flag)}</small>"
    return f"<td class='{' '.join(cls)}' data-v='{html.escape(str(v), quote=True)}'{title}>{shown}</td>"


def build_report(results_csv: Path, out_dir: Path, overlay_dir: Path | None = None,
                 truth: Path | None = None) -> Path:
    """Write the report folder; returns its index.html. Overlays come from `overlay_dir` or the manifest."""
    results_csv, out_dir = Path(results_csv), Path(out_dir)
    if not results_csv.is_file():
        raise UserError(f"{results_csv}: no such results file")
    rows = res.read_csv(results_csv)
    if rows and not {"tree", "status"} <= set(rows[0]):
        raise UserError(f"{results_csv}: not a results CSV from `applepheno measure` (no tree/status columns)")
    fruits_path = res.fruits_csv_path(results_csv)
    fruits = res.read_csv(fruits_path) if fruits_path.exists() else []
    manifest = {}
    if res.manifest_path(results_csv).exists():
        manifest = json.loads(res.manifest_path(results_csv).read_text())
    if overlay_dir is None and manifest.get("overlay_dir"):
        overlay_dir = Path(manifest["overlay_dir"])
    out_dir.mkdir(parents=True, exist_ok=True)

    body_rows = []
    for r in rows:
        name = r["tree"]
        record = res.json_dir(results_csv) / f"{name}.json"
        tree_link = html.escape(name)
        if record.is_file():
            _place(record, out_dir / "trees" / f"{name}.json")
            tree_link = f"<a href='trees/{html.escape(name, quote=True)}.json'>{html.escape(name)}</a>"
        thumb = "<span class='missing'>no overlay</span>"
        src = overlay_dir / f"{name}.jpg" if overlay_dir is not None else None
        if src is not None and src.is_file():
            _place(src, out_dir / "overlays" / f"{name}.jpg")
            q = html.escape(name, quote=True)
            if _thumbnail(src, out_dir / "thumbs" / f"{name}.jpg"):
                thumb = f"<a href='overlays/{q}.jpg'><img class='thumb' src='thumbs/{q}.jpg' alt='{q}'></a>"
        flagged = r["status"] != "ok" or bool(r.get("flags")) or any(
            r.get(f) not in ("", "measured") for _, _, _, f in COLUMNS if f)
        cells = [f"<td>{thumb}</td>"]
        for key, _, kind, flag_key in COLUMNS:
            cell = _cell(r, key, kind, flag_key)
            if key == "tree":
                cell = cell.replace(f">{html.escape(name)}</td>", f">{tree_link}</td>", 1)
            cells.append(cell)
        body_rows.append(f"<tr class='{html.escape(r['status'])}' data-status='{html.escape(r['status'])}' "
                         f"data-flagged='{int(flagged)}'>{''.join(cells)}</tr>")

    distributions_png(rows, fruits, out_dir / "distributions.png")
    counts = {s: sum(r["status"] == s for r in rows) for s in ("ok", "unmeasured", "failed")}
    truth_html = ""
    if truth is not None:
        from applepheno.device.measure.evaluate import evaluate, scatter_plots

        report = evaluate(results_csv, Path(truth))
        scatter_plots(report, out_dir / "scatter.png")
        truth_html = ("<h2>Measured against truth</h2><img class='plot' src='scatter.png' alt='scatter plots'>"
                      f"<h2>Table 3</h2>{_table3_html(report)}")
    heads = "<th>overlay</th>" + "".join(f"<th data-kind='{kind}'>{html.escape(h)}</th>" for _, h, kind, _ in COLUMNS)
    options = manifest.get("options")
    stamp = (f"<p>fingerprint {html.escape(manifest.get('fingerprint', ''))}, model sha256 "
             f"{html.escape((manifest.get('model_sha256') or '')[:12])}, options "
             f"<code>{html.escape(json.dumps(options, sort_keys=True))}</code></p>") if options else ""
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>applepheno report: {html.escape(results_csv.name)}</title>
<style>{CSS}</style></head><body>
<h1>applepheno: {html.escape(str(results_csv))}</h1>
<p class="summary"><span>{len(rows)} trees</span><span>{counts['ok']} measured</span>
<span>{counts['unmeasured']} unmeasured</span><span>{counts['failed']} failed</span></p>
{stamp}
<h2>Distributions</h2><img class="plot" src="distributions.png" alt="distributions of the five phenotypes">
{truth_html}
<h2>Trees</h2>
<div class="controls"><input id="filter" type="search" placeholder="filter: tree, flag, value...">
<select id="status"><option value="">any status</option><option value="ok">ok</option>
<option value="unmeasured">unmeasured</option><option value="failed">failed</option></select>
<label><input id="flagged" type="checkbox"> flagged only</label> <span id="shown"></span></div>
<table id="trees"><thead><tr>{heads}</tr></thead><tbody>
{chr(10).join(body_rows)}
</tbody></table>
<p>Highlighted cells: the value is a fallback or missing (hover for the reason). Click a header to sort.</p>
<script>{JS}</script>
</body></html>
"""
    index = out_dir / "index.html"
    res.write_atomic(index, page)
    return index


CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync"]


def screenshot(index_html: Path, png: Path, chromium: str = "/usr/bin/chromium", width_px: int = 1400) -> list[str]:
    """A full-page PNG of the report in headless Chromium; returns the page's console errors (none expected)."""
    try:
        from playwright.sync_api import Error, sync_playwright
    except ImportError:
        raise UserError("--screenshot needs playwright: pip install playwright (it drives chromium)") from None
    if not Path(chromium).is_file():
        raise UserError(f"{chromium}: no such browser (apt-get install chromium, or give --chromium)")
    errors: list[str] = []
    png = Path(png)
    png.parent.mkdir(parents=True, exist_ok=True)
    tmp = png.with_name(f".{png.stem}.tmp.png")
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": width_px, "height": 900})
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(Path(index_html).resolve().as_uri())
            page.wait_for_load_state("load")
            page.screenshot(path=str(tmp), full_page=True)
            browser.close()
    except Error as exc:
        raise UserError(f"{chromium}: the browser failed ({str(exc).splitlines()[0]})") from None
    os.replace(tmp, png)
    return errors

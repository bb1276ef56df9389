"""The HTML report opened in a real headless Chromium (Debian's package, driven by playwright): it loads from
disk with no request leaving file://, no console error, one table row per tree, working sort and filters."""

import re
import shutil
from pathlib import Path

import pytest

from applepheno.cli import main
from applepheno.device.capture.profiles import load_profile
from applepheno.device.report import CHROMIUM_ARGS
from applepheno.sim.pairs import make_pair
from applepheno.sim.scene import Knobs

ROOT = Path(__file__).resolve().parents[1]
MODEL = ROOT / "models" / "yolov5s-apple.yaml"
CHROMIUM = "/usr/bin/chromium"  # Debian's package: .ci/run installs it


@pytest.fixture(scope="module")
def measured(tmp_path_factory) -> tuple[Path, Path, Path]:
    """Three good trees, one pair of two scenes (unmeasured) and one broken photo (failed), measured with
    --overlay and --report: (pairs, results.csv, report folder)."""
    root = tmp_path_factory.mktemp("report")
    pairs = root / "pairs"
    for i in (1, 2, 3):
        make_pair(load_profile("realme-gt-neo2"), 55, i, pairs, 0.25, Knobs(), True, False)
    good = sorted(pairs.glob("tree_*"))
    mixed = pairs / "tree_mixed"
    mixed.mkdir()
    shutil.copy(good[0] / "main.jpg", mixed / "main.jpg")
    shutil.copy(good[1] / "ultrawide.jpg", mixed / "ultrawide.jpg")
    broken = pairs / "tree_broken"
    shutil.copytree(good[2], broken)
    (broken / "ultrawide.jpg").write_text("not a photo\n")
    out = root / "out" / "results.csv"
    rc = main(["measure", str(pairs), "--out", str(out), "--model", str(MODEL), "--overlay",
               str(root / "out" / "overlay"), "--report", str(root / "report")])
    assert rc == 1  # one unmeasured, one failed
    return pairs, out, root / "report"


def test_report_is_self_contained(measured):
    _, _, report = measured
    page = (report / "index.html").read_text()
    assert not re.search(r"(https?:)?//[a-z0-9.-]+\.[a-z]{2,}", page, re.I), "an external URL in the page"
    assert "<link" not in page and "<script src" not in page
    for ref in re.findall(r"(?:src|href)='([^']+)'", page) + re.findall(r'(?:src|href)="([^"]+)"', page):
        assert (report / ref).is_file(), ref  # every link resolves inside the folder


def test_report_cli_with_truth_adds_table3(measured, tmp_path, capsys):
    pairs, out, _ = measured
    shot = tmp_path / "shot.png"
    assert main(["report", str(out), "--out", str(tmp_path / "r"), "--truth", str(pairs), "--screenshot",
                 str(shot), "--chromium", CHROMIUM]) == 0  # 0: no console error either
    from PIL import Image

    with Image.open(shot) as im:
        assert im.width == 1400 and im.height > 1500  # the whole page: plots, Table 3 and five rows
    page = (tmp_path / "r" / "index.html").read_text()
    assert "Table 3" in page and "MAPE (%) paper" in page and "11.20" in page
    assert (tmp_path / "r" / "scatter.png").stat().st_size > 10_000
    assert "report -> " in capsys.readouterr().out


def test_report_in_headless_chromium(measured, tmp_path):
    import csv

    from playwright.sync_api import sync_playwright

    _, out, report = measured
    status = {r["tree"]: r["status"] for r in csv.DictReader(out.open())}
    trees = len(status)
    assert trees == 5 and status["tree_mixed"] == "unmeasured" and status["tree_broken"] == "failed"
    n_unmeasured = sum(s == "unmeasured" for s in status.values())
    errors, requests = [], []
    with sync_playwright() as p:
        # launch() gives the browser a fresh profile folder of its own, removed afterwards
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.on("request", lambda r: requests.append(r.url))
        page.goto((report / "index.html").as_uri())
        page.wait_for_load_state("load")
        shot = tmp_path / "report.png"
        page.screenshot(path=str(shot), full_page=True)
        rows = page.locator("#trees tbody tr")
        assert rows.count() == trees
        # every picture decoded: thumbnails of the trees with an overlay, and the distributions
        broken = page.evaluate("Array.from(document.images).filter(i => !i.complete || i.naturalWidth === 0)"
                               ".map(i => i.src)")
        assert broken == []
        assert page.evaluate("document.querySelectorAll('img.thumb').length") == trees - 1  # not the failed one
        assert page.locator("#trees tbody tr.failed").count() == 1
        assert page.locator("#trees tbody tr.unmeasured").count() == n_unmeasured
        assert page.locator("td.flag").count() >= 3 * n_unmeasured  # its missing values highlighted

        # sort by height, both ways: missing values last
        page.locator("#trees th", has_text="height mm").click()
        heights = page.eval_on_selector_all("#trees tbody tr", "rs => rs.map(r => r.cells[5].dataset.v)")
        values = [float(h) for h in heights if h]
        assert values == sorted(values) and len(values) >= 2 and all(not h for h in heights[len(values):])
        page.locator("#trees th", has_text="height mm").click()
        heights = page.eval_on_selector_all("#trees tbody tr", "rs => rs.map(r => r.cells[5].dataset.v)")
        assert [float(h) for h in heights if h] == sorted(values, reverse=True)

        # filters: status, then free text
        page.select_option("#status", "unmeasured")
        assert page.locator("#trees tbody tr:visible").count() == n_unmeasured
        assert page.locator("#shown").inner_text() == f"{n_unmeasured} of {trees} trees shown"
        page.select_option("#status", "")
        page.fill("#filter", "tree_broken")
        assert page.locator("#trees tbody tr:visible").count() == 1
        browser.close()
    assert errors == []
    assert requests and all(u.startswith("file://") for u in requests), [u for u in requests if "file:" not in u]
    assert shot.stat().st_size > 20_000


def test_a_pair_whose_matches_disagree_gets_no_depth_from_the_dense_map(measured):
    # Tree 3 of this seed is a real pair whose matches the pair check rejects (its cross-baseline spread), and
    # so is the pair of two scenes. The dense map of such a pair is no depth either: nothing may come from it.
    # Mutation caught: the map's depth given to the unmatched stem boxes (or the stem found in the map)
    # whatever the pair check said; the tree then went out with values.
    _, out, _ = measured
    import csv

    with open(out, newline="") as f:
        rows = list(csv.DictReader(f))
    rejected = [r for r in rows if "do not look like one scene" in r["flags"]]
    assert len(rejected) >= 2
    for r in rejected:
        assert r["status"] == "unmeasured", r["tree"]
        assert "from-map" not in r["tree_depth_source"] and "from-depth" not in r["tree_depth_source"]

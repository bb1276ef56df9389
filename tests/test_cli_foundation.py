"""`applepheno profile` and `applepheno pair`: what they print, and one-line errors for bad input."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from applepheno.cli import main
from applepheno.device.capture.exif import write_exif_jpeg
from applepheno.device.capture.images import stored_from_upright
from applepheno.device.capture.profiles import profiles_dir

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
ME = SHARED / "data" / "exif" / "metadata-extractor"


def _photo(path: Path, w: int, h: int, seed: int, **exif) -> Path:
    rng = np.random.default_rng(seed)
    img = cv2.resize(rng.integers(0, 255, (h // 8, w // 8, 3), dtype=np.uint8), (w, h),
                     interpolation=cv2.INTER_NEAREST)
    write_exif_jpeg(path, stored_from_upright(img, 6), orientation=6, **exif)
    return path


def _pair(folder: Path, make: str = "realme", model: str = "RMX3370") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    _photo(folder / "main.jpg", 434, 580, 1, make=make, model=model, focal_mm=5.58, focal_35mm=26)
    _photo(folder / "ultrawide.jpg", 153, 204, 2, make=make, model=model, focal_mm=1.66, focal_35mm=14)
    return folder


def _run(capsys, *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def _one_line_error(rc: int, err: str, *needles: str) -> None:
    assert rc == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    for n in needles:
        assert n in lines[0], (n, lines[0])


def test_profile_list(capsys):
    rc, out, _ = _run(capsys, "profile", "list")
    assert rc == 0
    rows = {line.split()[0]: line for line in out.splitlines()[2:]}
    assert set(rows) == {"realme-gt-neo2", "huawei-p30", "xiaomi-10"}
    for name, vfsf, res in (("realme-gt-neo2", "4.706", "6944x9280"), ("huawei-p30", "3.086", "5472x7296"),
                            ("xiaomi-10", "4.417", "9024x12032")):
        assert vfsf in rows[name].split() and res in rows[name].split()
    assert "(0, 12, 0)" in rows["realme-gt-neo2"] and "(0, -11, 0)" in rows["huawei-p30"]
    assert all(r.split()[-1] == "yes" for r in rows.values())  # all baselines nominal


def test_profile_show_by_name_and_path(capsys):
    rc, out, _ = _run(capsys, "profile", "show", "xiaomi-10")
    assert rc == 0 and "VFSF:        4.417" in out and "NOMINAL" in out and "6.72 mm = 8400.0 px" in out
    rc, out2, _ = _run(capsys, "profile", "show", str(profiles_dir() / "xiaomi-10.yaml"))
    assert rc == 0 and out2 == out


def test_pair_show(capsys, tmp_path):
    folder = _pair(tmp_path / "tree1")
    rc, out, err = _run(capsys, "pair", "show", str(folder))
    assert rc == 0 and err == ""
    assert f"main: {folder / 'main.jpg'}" in out and f"ultra-wide: {folder / 'ultrawide.jpg'}" in out
    assert "Realme GT Neo2 (profile realme-gt-neo2)" in out and "geometry:   profile" in out
    assert "434 x 580 px upright (stored 580 x 434, orientation 6)" in out
    assert f"pixel focal: {5580 / 0.8 / 16:.1f} px" in out
    assert "VFSF:       4.706" in out and "(0, 12, 0) mm" in out
    assert "warning:" in out and "binned or downscaled" in out


def test_pair_show_swapped_and_exif_only(capsys, tmp_path):
    folder = _pair(tmp_path / "p", make="Acme", model="Z9")
    (folder / "main.jpg").rename(folder / "tmp.jpg")
    (folder / "ultrawide.jpg").rename(folder / "main.jpg")
    (folder / "tmp.jpg").rename(folder / "ultrawide.jpg")
    rc, out, _ = _run(capsys, "pair", "show", str(folder), "--baseline-mm", "0,-11")
    assert rc == 0 and "no profile (EXIF-only)" in out and "geometry:   exif-only" in out
    assert f"main: {folder / 'ultrawide.jpg'}" in out and "note:       swapped" in out
    assert "(0, -11, 0) mm" in out and "from user" in out


def test_pair_show_digital_zoom_warning(capsys):
    # both landscape (Orientation 1): a pair the reader accepts (the J3 photo is portrait, see test_pair.py)
    rc, out, _ = _run(capsys, "pair", "show", str(SHARED / "data" / "exif" / "iphone_hdr_NO.jpg"),
                      str(ME / "Samsung SM-G935L (Galaxy S7 Edge).jpg"), "--baseline-mm", "10")
    assert rc == 0 and "warning:    iphone_hdr_NO.jpg: 35 mm value includes digital zoom" in out


def test_bad_inputs_give_one_line_errors(capsys, tmp_path):
    good = _pair(tmp_path / "good")
    # a truncated JPEG
    cut = tmp_path / "cut"
    _pair(cut)
    data = (cut / "ultrawide.jpg").read_bytes()
    (cut / "ultrawide.jpg").write_bytes(data[: len(data) // 2])
    _one_line_error(*_run(capsys, "pair", "show", str(cut))[::2], str(cut / "ultrawide.jpg"), "truncated")
    # a non-image file
    junk = tmp_path / "junk.jpg"
    junk.write_text("hello\n")
    _one_line_error(*_run(capsys, "pair", "show", str(junk), str(good / "main.jpg"))[::2], str(junk),
                    "not an image")
    # a JPEG without EXIF and no --phone
    bare = tmp_path / "bare"
    bare.mkdir()
    for name in ("main.jpg", "ultrawide.jpg"):
        cv2.imwrite(str(bare / name), np.full((80, 60, 3), 100, np.uint8))
    _one_line_error(*_run(capsys, "pair", "show", str(bare))[::2], str(bare / "main.jpg"), "no EXIF", "--phone")
    # an unknown phone without --baseline-mm
    unknown = _pair(tmp_path / "unknown", make="Acme", model="Z9")
    _one_line_error(*_run(capsys, "pair", "show", str(unknown))[::2], str(unknown / "main.jpg"), "'Acme'",
                    "--phone NAME or --baseline-mm")
    # an unknown profile name
    _one_line_error(*_run(capsys, "pair", "show", str(good), "--phone", "nokia-3310")[::2], "nokia-3310",
                    "unknown phone")
    # a folder that is not a pair, a missing path
    _one_line_error(*_run(capsys, "pair", "show", str(bare.parent))[::2], str(bare.parent), "not a recorded pair")
    _one_line_error(*_run(capsys, "pair", "show", str(tmp_path / "nope"))[::2], "nope", "no such")


@pytest.mark.parametrize("drop", ["cameras.main.focal_mm", "cameras.ultrawide.pixel_size_um", "baseline_mm",
                                  "exif.make", "cameras.ultrawide.resolution"])
def test_profile_with_a_missing_field(capsys, tmp_path, drop):
    raw = yaml.safe_load((profiles_dir() / "realme-gt-neo2.yaml").read_text())
    node = raw
    *parents, leaf = drop.split(".")
    for key in parents:
        node = node[key]
    del node[leaf]
    bad = tmp_path / "broken.yaml"
    bad.write_text(yaml.safe_dump(raw))
    _one_line_error(*_run(capsys, "profile", "show", str(bad))[::2], str(bad), f"missing field '{drop}'")
    good = _pair(tmp_path / "p")
    _one_line_error(*_run(capsys, "pair", "show", str(good), "--phone", str(bad))[::2], str(bad), drop)


def test_console_entry_point_prints_no_traceback(tmp_path):
    junk = tmp_path / "main.jpg"
    junk.write_bytes(b"\x89PNG not really")
    proc = subprocess.run([sys.executable, "-m", "applepheno", "pair", "show", str(junk), str(junk)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr and str(junk) in proc.stderr

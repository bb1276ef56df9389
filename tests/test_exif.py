"""EXIF reading and upright / reduced decoding, against real phone files and metadata-extractor's dumps."""

from __future__ import annotations

import dataclasses
import re
import struct
from pathlib import Path

import cv2
import numpy as np
import pytest

from applepheno.device.capture.exif import digital_zoom_warnings, read_exif, write_exif_jpeg
from applepheno.device.capture.images import apply_orientation, check_complete, read_image, stored_from_upright
from applepheno.errors import UserError

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
EXIF_DIR = SHARED / "data" / "exif"
ME_FILES = sorted((EXIF_DIR / "metadata-extractor").glob("*.jpg"))
ORIENT_DIR = EXIF_DIR / "orientation"

# metadata-extractor's words for EXIF Orientation 1..8 (the part before the parenthesis).
ORIENTATION_WORDS = {"top, left side": 1, "top, right side": 2, "bottom, right side": 3, "bottom, left side": 4,
                     "left side, top": 5, "right side, top": 6, "right side, bottom": 7, "left side, bottom": 8}


def parse_dump(path: Path) -> dict:
    """The fields our reader reports, from a metadata-extractor text dump (absent -> not in the dict)."""
    out: dict = {}
    for line in path.read_text(errors="replace").splitlines():
        m = re.match(r"\[(.+?) - 0x[0-9a-f]+\] (.+?) = (.*)$", line.strip())
        if not m:
            continue
        directory, name, value = m.groups()
        if directory == "JPEG" and name in ("Image Width", "Image Height"):
            out["width_px" if name == "Image Width" else "height_px"] = int(value.split()[0])
        elif directory == "Exif IFD0" and name in ("Make", "Model"):
            out[name.lower()] = value.strip()
        elif directory == "Exif IFD0" and name == "Orientation":
            out["orientation"] = ORIENTATION_WORDS[value.split("(")[0].strip().lower()]
        elif directory == "Exif SubIFD" and name == "Focal Length":
            out["focal_mm"] = float(value.split()[0])
        elif directory == "Exif SubIFD" and name == "Focal Length 35":
            out["focal_35mm"] = None if value.strip() == "Unknown" else float(value.split()[0])
        elif directory == "Exif SubIFD" and name == "Date/Time Original":
            out["datetime_original"] = value.strip()
    return out


def test_there_are_reference_files():
    assert len(ME_FILES) == 7 and all(Path(f"{p}.txt").exists() for p in ME_FILES)


@pytest.mark.parametrize("path", ME_FILES, ids=lambda p: p.stem)
def test_reader_agrees_with_metadata_extractor(path):
    ref = parse_dump(Path(f"{path}.txt"))
    info = read_exif(path)
    assert info.width_px == ref["width_px"] and info.height_px == ref["height_px"]
    assert info.make == ref.get("make") and info.model == ref.get("model")
    assert info.orientation == ref.get("orientation")
    assert info.datetime_original == ref.get("datetime_original")
    # metadata-extractor prints the focal length to one decimal
    if "focal_mm" in ref:
        assert info.focal_mm == pytest.approx(ref["focal_mm"], abs=0.05 + 1e-9)
    else:
        assert info.focal_mm is None
    assert info.focal_35mm == ref.get("focal_35mm")
    transposed = info.orientation in (5, 6, 7, 8)
    assert (info.upright_width_px, info.upright_height_px) == (
        (info.height_px, info.width_px) if transposed else (info.width_px, info.height_px))


def test_traps_give_notes_not_crashes():
    me = EXIF_DIR / "metadata-extractor"
    htc = read_exif(me / "HTC One M8.jpg")
    assert htc.focal_35mm is None and htc.focal_mm == pytest.approx(3.82)
    assert "FocalLengthIn35mmFilm is 0 (unknown)" in htc.notes
    for name in ("Nexus 4.jpg", "Motorola XT1068 (Moto G).jpg"):
        info = read_exif(me / name)
        assert info.focal_35mm is None and info.focal_mm is not None
        assert "no FocalLengthIn35mmFilm in EXIF" in info.notes
    lumia = read_exif(me / "Nokia Lumia 800.jpg")
    assert lumia.focal_mm is None and lumia.make == "Nokia"
    assert "no FocalLength in EXIF" in lumia.notes
    # iPhone 4S and Galaxy J3 are stored landscape and shown portrait
    for name in ("Apple iPhone 4S.jpg", "Samsung SM-J327T1.jpg"):
        info = read_exif(me / name)
        assert info.orientation == 6 and info.upright_height_px > info.upright_width_px


def test_digital_zoom_is_flagged():
    hdr = read_exif(EXIF_DIR / "iphone_hdr_NO.jpg")
    assert hdr.focal_mm == pytest.approx(4.15) and hdr.focal_35mm == 57
    assert hdr.digital_zoom_ratio == pytest.approx(1.971, abs=1e-3)
    (w,) = digital_zoom_warnings(hdr)
    assert "35 mm value includes digital zoom" in w and "29 mm" in w
    # without the DigitalZoomRatio tag: the lens's known 35 mm value, or the implausible sensor size, tells
    bare = dataclasses.replace(hdr, digital_zoom_ratio=None)
    assert "includes digital zoom" in digital_zoom_warnings(bare, lens_focal_35mm=29.0)[0]
    assert "digital zoom" in digital_zoom_warnings(bare)[0]
    # ordinary phone photos raise no such warning
    for path in ME_FILES + [EXIF_DIR / "Xiaomi_Mi_9T.jpg"]:
        assert digital_zoom_warnings(read_exif(path)) == [], path.name


def test_no_exif_gives_nones(tmp_path):
    img = np.full((40, 60, 3), 128, np.uint8)
    p = tmp_path / "plain.jpg"
    cv2.imwrite(str(p), img)
    info = read_exif(p)
    assert not info.has_exif and info.make is None and info.focal_mm is None and info.orientation is None
    assert (info.width_px, info.height_px, info.upright_width_px) == (60, 40, 60)
    assert "no EXIF metadata" in info.notes


def test_write_exif_round_trip(tmp_path):
    p = tmp_path / "w.jpg"
    write_exif_jpeg(p, np.zeros((30, 20, 3), np.uint8), make="realme", model="RMX3370", focal_mm=5.58,
                    focal_35mm=26, orientation=6, datetime_original="2024:05:01 10:00:00", digital_zoom_ratio=1.0)
    info = read_exif(p)
    assert (info.make, info.model, info.focal_mm, info.focal_35mm, info.orientation) == (
        "realme", "RMX3370", 5.58, 26, 6)
    assert info.datetime_original == "2024:05:01 10:00:00" and (info.upright_width_px, info.upright_height_px) == (
        30, 20)


@pytest.mark.parametrize("bad", ["truncated", "garbage", "missing", "folder"])
def test_unreadable_files_are_one_line_user_errors(tmp_path, bad):
    src = (EXIF_DIR / "metadata-extractor" / "Samsung SM-J327T1.jpg").read_bytes()
    p = tmp_path / "photo.jpg"
    if bad == "truncated":
        p.write_bytes(src[:200])  # cut inside the EXIF header
    elif bad == "garbage":
        p.write_text("this is not a picture\n")
    elif bad == "folder":
        p.mkdir()
    with pytest.raises(UserError) as exc:
        read_exif(p)
    msg = str(exc.value)
    assert msg.startswith(str(p)) and "\n" not in msg


# --- decoding -----------------------------------------------------------------------------------------

def _zscore(img: np.ndarray) -> np.ndarray:
    x = img.astype(np.float32)
    return (x - x.mean()) / x.std()


@pytest.mark.parametrize("kind", ["landscape", "portrait"])
def test_orientation_sets_decode_to_one_upright_image(kind):
    ref, _ = read_image(ORIENT_DIR / f"{kind}_1.jpg")
    assert (ref.shape[1] > ref.shape[0]) == (kind == "landscape")
    zref = _zscore(ref)
    for i in range(1, 9):
        path = ORIENT_DIR / f"{kind}_{i}.jpg"
        info = read_exif(path)
        assert info.orientation == i
        img, scale = read_image(path)
        assert scale == 1.0 and img.shape[:2] == (info.upright_height_px, info.upright_width_px) == ref.shape[:2]
        # file 1 is processed brighter than the rest, so compare after normalising each image;
        # JPEG noise and the digit drawn on each picture stay well below a wrong turn (> 0.6)
        assert np.abs(_zscore(img) - zref).mean() < 0.2, i
        assert np.abs(_zscore(cv2.flip(img, 1)) - zref).mean() > 0.5
        # cv2's own EXIF handling agrees with ours
        assert np.array_equal(img, cv2.imread(str(path)))


def test_stored_from_upright_inverts_apply_orientation():
    img = np.arange(3 * 5 * 3, dtype=np.uint8).reshape(3, 5, 3)
    for o in range(1, 9):
        assert np.array_equal(apply_orientation(stored_from_upright(img, o), o), img), o


@pytest.mark.parametrize("orientation", [1, 6])
@pytest.mark.parametrize("reduce", [1, 2, 4, 8])
def test_reduced_decode_scale_is_exact(tmp_path, reduce, orientation):
    # a smooth blob at a non-integer position; its centroid in the decoded image sits at (x + 0.5) * s - 0.5
    h, w = 600, 808
    x0, y0 = 411.3, 247.8
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    blob = 20 + 200 * np.exp(-((xx - x0) ** 2 + (yy - y0) ** 2) / (2 * 24.0 ** 2))
    upright = np.repeat(blob[..., None], 3, axis=2).astype(np.uint8)
    p = tmp_path / "blob.jpg"
    write_exif_jpeg(p, stored_from_upright(upright, orientation), make="x", model="y", orientation=orientation,
                    quality=98)
    img, scale = read_image(p, reduce)
    assert scale == 1.0 / reduce
    assert img.shape[:2] == (-(-h // reduce), -(-w // reduce))  # libjpeg rounds the size up
    g = img[..., 1].astype(np.float64) - 20
    g[g < 5] = 0
    ys, xs = np.mgrid[0:g.shape[0], 0:g.shape[1]]
    cx, cy = (g * xs).sum() / g.sum(), (g * ys).sum() / g.sum()
    assert cx == pytest.approx((x0 + 0.5) * scale - 0.5, abs=0.06)
    assert cy == pytest.approx((y0 + 0.5) * scale - 0.5, abs=0.06)


def test_truncated_and_trailer_files(tmp_path):
    me = EXIF_DIR / "metadata-extractor"
    # Samsung appends a trailer after EOI, Moto G pads with zeros: both are complete photos
    check_complete(me / "Samsung SM-G935L (Galaxy S7 Edge).jpg")
    check_complete(me / "Motorola XT1068 (Moto G).jpg")
    for src in (me / "Samsung SM-J327T1.jpg", me / "Samsung SM-G935L (Galaxy S7 Edge).jpg"):
        data = src.read_bytes()
        p = tmp_path / f"cut_{src.stem}.jpg"
        p.write_bytes(data[: len(data) * 2 // 3])  # the header is intact, the scan is not
        read_exif(p)  # the header still reads
        with pytest.raises(UserError, match="truncated") as exc:
            read_image(p)
        assert str(exc.value).startswith(str(p)) and "\n" not in str(exc.value)
    junk = tmp_path / "notes.jpg"
    junk.write_bytes(b"\x00\x01 not an image" * 10)
    with pytest.raises(UserError, match=str(junk)):
        read_image(junk)


def _jpeg_claiming(path, width_px: int, height_px: int):
    """A small real JPEG whose frame header (SOF0) claims another size: Pillow reads the header only."""
    data = bytearray(cv2.imencode(".jpg", np.full((12, 16, 3), 128, np.uint8))[1].tobytes())
    sof = data.index(b"\xff\xc0")
    data[sof + 5:sof + 9] = struct.pack(">HH", height_px, width_px)
    path.write_bytes(bytes(data))
    return path


def test_a_200_mp_photo_is_admitted_and_an_absurd_one_refused(tmp_path):
    from applepheno.device.capture.images import MAX_PHOTO_PIXELS

    big = read_exif(_jpeg_claiming(tmp_path / "192mp.jpg", 12000, 16000))  # Pillow alone refuses > 179 MP
    assert (big.width_px, big.height_px) == (12000, 16000) and MAX_PHOTO_PIXELS >= 16320 * 12240
    with pytest.raises(UserError, match=r"300mp\.jpg: 20000 x 15000 px \(300 MP\) is larger than any phone photo"):
        read_exif(_jpeg_claiming(tmp_path / "300mp.jpg", 20000, 15000))
    with pytest.raises(UserError, match=r"huge\.jpg: larger than any phone photo"):
        read_exif(_jpeg_claiming(tmp_path / "huge.jpg", 60000, 60000))  # past Pillow's own hard stop

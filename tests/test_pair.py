"""The recorded-pair reader: roles from EXIF, profile / capture.json / EXIF-only geometry, decoding."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from applepheno.device.capture import camera2
from applepheno.device.capture.exif import write_exif_jpeg
from applepheno.device.capture.images import stored_from_upright
from applepheno.device.capture.pair import find_pairs, load_images, read_pair
from applepheno.device.capture.profiles import load_profile
from applepheno.device.geometry import Intrinsics
from applepheno.errors import UserError

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
EXIF_DIR = SHARED / "data" / "exif"
REALME = load_profile("realme-gt-neo2")
DOWN = 16  # synthetic photos are the profile's resolution / 16: same aspect, small files


def _texture(w: int, h: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 255, (h // 8 + 1, w // 8 + 1, 3), dtype=np.uint8)
    return np.ascontiguousarray(np.kron(small, np.ones((8, 8, 1), np.uint8))[:h, :w])


def write_photo(path: Path, w: int, h: int, *, orientation: int = 6, seed: int = 0, **exif) -> Path:
    """An upright w x h picture stored the way phones store it (landscape + Orientation 6)."""
    write_exif_jpeg(path, stored_from_upright(_texture(w, h, seed), orientation), orientation=orientation,
                    datetime_original="2024:09:01 10:00:00", **exif)
    return path


def make_realme_pair(folder: Path, *, swap: bool = False, main_exif: dict | None = None,
                     uw_exif: dict | None = None, down: int = DOWN, uw_size: tuple[int, int] | None = None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    m, u = REALME.main, REALME.ultrawide
    mw, mh = m.width_px // down, m.height_px // down
    uw, uh = uw_size or (u.width_px // down, u.height_px // down)
    me = {"make": "realme", "model": "RMX3370", "focal_mm": 5.58, "focal_35mm": 26, **(main_exif or {})}
    ue = {"make": "realme", "model": "RMX3370", "focal_mm": 1.66, "focal_35mm": 14, **(uw_exif or {})}
    names = ("ultrawide.jpg", "main.jpg") if swap else ("main.jpg", "ultrawide.jpg")
    write_photo(folder / names[0], mw, mh, seed=1, **me)
    write_photo(folder / names[1], uw, uh, seed=2, **ue)
    return folder


def test_profile_from_exif_and_downscaled_photos(tmp_path):
    pair = read_pair(make_realme_pair(tmp_path / "p"))
    assert pair.phone == "realme-gt-neo2" and pair.source == "profile"
    assert Path(pair.main.path).name == "main.jpg" and pair.main.role == "main"
    assert (pair.main.width_px, pair.main.height_px) == (434, 580)
    assert pair.main.orientation == 6
    # same optics at 1/16 of the pixels: pixel focal / 16, pixel size * 16, VFSF unchanged (Table 2)
    assert pair.main.intrinsics.focal_px == pytest.approx(REALME.main.focal_px / DOWN)
    assert pair.ultrawide.pixel_size_um == pytest.approx(1.12 * DOWN)
    assert pair.main.intrinsics.cx_px == pytest.approx((434 - 1) / 2)
    assert round(pair.vfsf, 3) == 4.706
    assert pair.baseline_mm == (0.0, 12.0, 0.0) and pair.baseline_source == "profile (nominal)"
    assert sum("binned or downscaled" in w for w in pair.warnings) == 2
    assert any("nominal" in w for w in pair.warnings)
    assert pair.rotation_main_from_ultrawide is None and pair.gravity_main is None


def test_swapped_file_names_are_detected(tmp_path):
    pair = read_pair(make_realme_pair(tmp_path / "p", swap=True))
    assert Path(pair.main.path).name == "ultrawide.jpg" and Path(pair.ultrawide.path).name == "main.jpg"
    assert pair.main.focal_mm == 5.58 and pair.ultrawide.focal_mm == 1.66
    assert any(n.startswith("swapped") for n in pair.notes)
    assert round(pair.vfsf, 3) == 4.706


def test_two_explicit_paths_in_either_order(tmp_path):
    folder = make_realme_pair(tmp_path / "p")
    a = read_pair((folder / "ultrawide.jpg", folder / "main.jpg"))
    b = read_pair([str(folder / "main.jpg"), str(folder / "ultrawide.jpg")])
    assert a.main.path == b.main.path == str(folder / "main.jpg")
    assert a.folder is None and a.capture_path is None


def test_phone_option_and_mismatched_focal_warning(tmp_path):
    folder = make_realme_pair(tmp_path / "p", main_exif={"make": "Acme", "model": "X1"},
                              uw_exif={"make": "Acme", "model": "X1"})
    pair = read_pair(folder, phone="realme-gt-neo2")
    assert pair.phone == "realme-gt-neo2" and pair.source == "profile"
    # the same photos read as a Huawei P30 (also 3:4): the ultra-wide's focal length gives the mix-up away
    p30 = read_pair(folder, phone="huawei-p30")
    m, u = load_profile("huawei-p30").main, load_profile("huawei-p30").ultrawide
    assert p30.phone == "huawei-p30"
    assert p30.vfsf == pytest.approx((m.focal_px * 434 / m.width_px) / (u.focal_px * 153 / u.width_px))
    assert any("ultrawide.jpg: EXIF FocalLength 1.66 mm differs from the profile's ultrawide camera (2.26 mm)" in w
               for w in p30.warnings)
    assert not any("main.jpg: EXIF FocalLength" in w for w in p30.warnings)  # 5.58 mm on both phones


def test_different_aspect_ratio_is_an_error(tmp_path):
    folder = make_realme_pair(tmp_path / "p", uw_size=(153, 272))  # 9:16 instead of 3:4
    with pytest.raises(UserError) as exc:
        read_pair(folder)
    assert str(exc.value).startswith(str(folder / "ultrawide.jpg")) and "aspect ratio" in str(exc.value)
    turned = make_realme_pair(tmp_path / "q", uw_size=(204, 153))  # the ultra-wide alone in landscape
    with pytest.raises(UserError, match=r"ultrawide\.jpg: taken landscape.*not one capture of the pair"):
        read_pair(turned)


def test_exif_only_mode(tmp_path):
    folder = make_realme_pair(tmp_path / "p", main_exif={"make": "Acme", "model": "X1"},
                              uw_exif={"make": "Acme", "model": "X1"})
    with pytest.raises(UserError) as exc:
        read_pair(folder)
    msg = str(exc.value)
    assert "main.jpg" in msg and "--phone NAME or --baseline-mm" in msg and "'Acme'" in msg
    pair = read_pair(folder, baseline_mm=11.5)
    assert pair.source == "exif-only" and pair.phone is None
    assert pair.baseline_mm == (0.0, 11.5, 0.0) and pair.baseline_source == "user"
    diag = math.hypot(434, 580)
    assert pair.main.intrinsics.focal_px == pytest.approx(26 / math.hypot(36, 24) * diag)
    assert pair.main.pixel_size_um == pytest.approx(5.58 * 1000 / pair.main.intrinsics.focal_px)
    vec = read_pair(folder, baseline_mm=(1.0, -10.0))
    assert vec.baseline_mm == (1.0, -10.0, 0.0)


def test_zero_or_missing_35mm_value(tmp_path):
    # with a profile the 0 is only a warning ...
    folder = make_realme_pair(tmp_path / "p", main_exif={"focal_35mm": 0})
    pair = read_pair(folder)
    assert any("FocalLengthIn35mmFilm is 0 (unknown)" in w for w in pair.warnings)
    # ... in EXIF-only mode, which needs the value, it is an error that says what to give
    unknown = make_realme_pair(tmp_path / "q", main_exif={"focal_35mm": 0, "model": "X1"},
                               uw_exif={"model": "X1"})
    with pytest.raises(UserError, match=r"main\.jpg: EXIF-only mode needs FocalLengthIn35mmFilm, which is 0"):
        read_pair(unknown, baseline_mm=12)


def test_no_focal_length_falls_back_with_a_warning(tmp_path):
    folder = make_realme_pair(tmp_path / "p", main_exif={"focal_mm": None}, uw_exif={"focal_mm": None})
    pair = read_pair(folder)  # roles from the 35 mm values
    assert Path(pair.main.path).name == "main.jpg"
    assert any("decided by FocalLengthIn35mmFilm" in w for w in pair.warnings)
    assert pair.main.focal_mm == 5.58  # from the profile
    bare = make_realme_pair(tmp_path / "q", swap=True, main_exif={"focal_mm": None, "focal_35mm": None},
                            uw_exif={"focal_mm": None, "focal_35mm": None})
    pair = read_pair(bare)  # nothing to go by: the names win, and the reader says so
    assert Path(pair.main.path).name == "main.jpg"
    assert any("going by the file names" in w for w in pair.warnings)


def test_real_phone_files_exif_only(tmp_path):
    me = EXIF_DIR / "metadata-extractor"
    hdr, j3 = EXIF_DIR / "iphone_hdr_NO.jpg", me / "Samsung SM-J327T1.jpg"
    # The iPhone 6 photo is landscape (stored so, Orientation 1), the J3 one portrait: no one capture.
    with pytest.raises(UserError, match=r"SM-J327T1\.jpg: taken portrait .*not one capture of the pair"):
        read_pair((j3, hdr), baseline_mm=10)
    pair = read_pair((j3, me / "Apple iPhone 4S.jpg"), baseline_mm=10)
    assert pair.main.path == str(me / "Apple iPhone 4S.jpg")  # 4.28 mm > 2.47 mm, despite the order given
    assert (pair.ultrawide.width_px, pair.ultrawide.height_px) == (1932, 2576)  # Orientation 6 honoured
    s7 = me / "Samsung SM-G935L (Galaxy S7 Edge).jpg"
    pair = read_pair((hdr, s7), baseline_mm=10)  # both landscape, Orientation 1
    assert any("35 mm value includes digital zoom" in w for w in pair.warnings)
    assert pair.baseline_mm == (10.0, 0.0, 0.0)  # the phone's top assumed to the left: ultra-wide to the right
    assert any("top is assumed to the left" in n for n in pair.notes)
    # Lumia 800 has no focal length at all: a clear error in EXIF-only mode, never a crash
    with pytest.raises(UserError, match="Lumia 800.jpg: EXIF-only mode needs FocalLengthIn35mmFilm"):
        read_pair((me / "Nokia Lumia 800.jpg", me / "Samsung SM-G935L (Galaxy S7 Edge).jpg"), baseline_mm=10)
    with pytest.raises(UserError, match=r"Nexus 4\.jpg: EXIF-only mode needs FocalLengthIn35mmFilm, which is missing"):
        read_pair((me / "Nexus 4.jpg", j3), baseline_mm=10)
    with pytest.raises(UserError, match=r"HTC One M8\.jpg: .* is 0 \(unknown\)"):
        read_pair((me / "HTC One M8.jpg", j3), baseline_mm=10)


def test_no_exif_without_phone(tmp_path):
    import cv2

    folder = tmp_path / "p"
    folder.mkdir()
    cv2.imwrite(str(folder / "main.jpg"), _texture(434, 580, 1))
    cv2.imwrite(str(folder / "ultrawide.jpg"), _texture(153, 204, 2))
    with pytest.raises(UserError, match=r"main\.jpg: no EXIF metadata.*give --phone NAME"):
        read_pair(folder)
    pair = read_pair(folder, phone="realme-gt-neo2")
    assert pair.source == "profile" and any("going by the file names" in w for w in pair.warnings)


def _write_capture(folder: Path, rot_uw: np.ndarray, pos_uw_m: np.ndarray, kappa: tuple, gravity: np.ndarray,
                   main_intr: Intrinsics, uw_intr: Intrinsics) -> None:
    ideal = camera2.R_C_FROM_D_IDEAL
    main = camera2.camera_dict(main_intr, ideal, np.zeros(3), (0.0,) * 5, 0.8, 5.58)
    uw = camera2.camera_dict(uw_intr, rot_uw @ ideal, pos_uw_m, kappa, 1.12, 1.66)
    (folder / "capture.json").write_text(json.dumps(camera2.capture_dict(main, uw, gravity)))


def test_capture_json_overrides_the_profile(tmp_path):
    folder = make_realme_pair(tmp_path / "p")
    # capture.json describes the full 64 MP / 8 MP arrays; the photos are 1/16 copies
    main_full = Intrinsics(7000.0, 3470.0, 4641.0, 6944, 9280)
    uw_full = Intrinsics(1480.0, 1226.0, 1630.0, 2448, 3264)
    r_uw = camera2.rotation_from_euler_deg(0.3, -0.2, 0.5)  # R_uw_from_main
    pos = np.array([0.0005, -0.0121, 0.0])  # m, device frame: ultra-wide 12.1 mm *below* the main (device y up)
    kappa = (-0.02, 0.004, 0.0, 0.001, -0.0005)
    _write_capture(folder, r_uw, pos, kappa, np.array([0.1, 9.7, 0.4]), main_full, uw_full)
    pair = read_pair(folder)
    assert pair.source == "capture.json" and pair.phone == "realme-gt-neo2"
    assert pair.capture_path == str(folder / "capture.json")
    assert pair.main.intrinsics.focal_px == pytest.approx(7000.0 / DOWN)
    assert pair.main.intrinsics.cx_px == pytest.approx((3470.0 + 0.5) / DOWN - 0.5)
    assert pair.ultrawide.intrinsics.focal_px == pytest.approx(1480.0 / DOWN)
    assert pair.vfsf == pytest.approx(7000.0 / 1480.0)
    assert np.allclose(pair.baseline_mm, (0.5, 12.1, 0.0)) and pair.baseline_source == "capture.json"
    assert np.allclose(pair.rotation_main_from_ultrawide, r_uw.T)
    assert np.allclose(pair.ultrawide.distortion, kappa) and pair.main.distortion is None
    assert pair.ultrawide.distortion_opencv is not None and pair.ultrawide.distortion_opencv[0] > 0
    assert pair.gravity_main[1] > 0.99  # down is +y in the upright image
    assert pair.ultrawide.pixel_size_um == pytest.approx(1.12 * DOWN)
    # an explicit baseline still wins
    assert read_pair(folder, baseline_mm=13).baseline_mm == (0.0, 13.0, 0.0)


def test_capture_json_without_a_profile(tmp_path):
    folder = make_realme_pair(tmp_path / "p", main_exif={"model": "X1"}, uw_exif={"model": "X1"})
    _write_capture(folder, np.eye(3), np.array([0.0, -0.012, 0.0]), (0.0,) * 5, np.array([0.0, 9.8, 0.0]),
                   Intrinsics(7000.0, 3471.5, 4639.5, 6944, 9280), Intrinsics(1480.0, 1223.5, 1631.5, 2448, 3264))
    pair = read_pair(folder)
    assert pair.source == "capture.json" and pair.phone is None and np.allclose(pair.baseline_mm, (0, 12, 0))
    broken = tmp_path / "q"
    make_realme_pair(broken)
    (broken / "capture.json").write_text("{not json")
    with pytest.raises(UserError, match=r"capture\.json: not valid JSON"):
        read_pair(broken)


def test_truth_json_is_never_opened(tmp_path):
    folder = make_realme_pair(tmp_path / "p")
    (folder / "truth.json").write_text(json.dumps({"trunk_diameter_mm": 42.0}))
    opened: list[str] = []
    watching = [True]

    def hook(event, args):
        if watching[0] and event == "open" and isinstance(args[0], (str, bytes, Path)):
            opened.append(str(args[0]))

    sys.addaudithook(hook)
    try:
        pair = read_pair(folder)
        load_images(pair, 2, 1, parallel=True)
    finally:
        watching[0] = False
    assert any(p.endswith("main.jpg") for p in opened)  # the hook does see the reader's files
    assert not any(Path(p).name == "truth.json" for p in opened)


@pytest.mark.parametrize("main_reduce,uw_reduce", [(1, 1), (4, 2), (8, 1)])
def test_load_images_reduced(tmp_path, main_reduce, uw_reduce):
    pair = read_pair(make_realme_pair(tmp_path / "p"))
    main_img, uw_img, main_k, uw_k = load_images(pair, main_reduce, uw_reduce)
    for img, k, cam, r in ((main_img, main_k, pair.main, main_reduce), (uw_img, uw_k, pair.ultrawide, uw_reduce)):
        assert img.shape[:2] == (k.height_px, k.width_px) == (-(-cam.height_px // r), -(-cam.width_px // r))
        assert k.focal_px == pytest.approx(cam.intrinsics.focal_px / r)
        assert k.cx_px == pytest.approx((cam.intrinsics.cx_px + 0.5) / r - 0.5)
    # upright: the synthetic main photo is portrait although stored landscape
    assert main_img.shape[0] > main_img.shape[1]


def test_find_pairs(tmp_path):
    root = tmp_path / "root"
    make_realme_pair(root / "tree_b")
    make_realme_pair(root / "tree_a")
    (root / "empty").mkdir()
    (root / "notes.txt").write_text("x")
    assert find_pairs(root) == [root / "tree_a", root / "tree_b"]
    assert find_pairs(root / "tree_a") == [root / "tree_a"]
    assert find_pairs(root / "empty") == [] and find_pairs(tmp_path / "nope") == []
    with pytest.raises(UserError, match=r"empty: not a recorded pair \(no main\.jpg and ultrawide\.jpg\)"):
        read_pair(root / "empty")

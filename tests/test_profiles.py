"""Phone profiles: Table 2 of the paper, the nominal baselines, and schema errors that name file and field."""

from __future__ import annotations

import math

import pytest
import yaml

from applepheno.device.capture.profiles import (
    CameraSpec,
    list_profiles,
    load_profile,
    parse_profile,
    profile_for_exif,
    profiles_dir,
)
from applepheno.errors import UserError

# Paper Table 2: focal mm, resolution (portrait), pixel size um, per camera; VFSF.
TABLE2 = {
    "realme-gt-neo2": ((5.58, 6944, 9280, 0.8), (1.66, 2448, 3264, 1.12), 4.706),
    "huawei-p30": ((5.58, 5472, 7296, 0.8), (2.26, 3456, 4608, 1.0), 3.086),
    "xiaomi-10": ((6.72, 9024, 12032, 0.8), (2.13, 3120, 4208, 1.12), 4.417),
}
NOMINAL_BASELINES = {"realme-gt-neo2": (0.0, 12.0, 0.0), "huawei-p30": (0.0, -11.0, 0.0),
                     "xiaomi-10": (0.0, 13.5, 0.0)}


def test_the_three_phones_are_bundled():
    assert list_profiles() == sorted(TABLE2)


@pytest.mark.parametrize("name", sorted(TABLE2))
def test_profile_matches_table2(name):
    p = load_profile(name)
    (fm, wm, hm, pm), (fu, wu, hu, pu), vfsf = TABLE2[name]
    assert (p.main.focal_mm, p.main.width_px, p.main.height_px, p.main.pixel_size_um) == (fm, wm, hm, pm)
    assert (p.ultrawide.focal_mm, p.ultrawide.width_px, p.ultrawide.height_px, p.ultrawide.pixel_size_um) == (
        fu, wu, hu, pu)
    assert round(p.vfsf, 3) == vfsf  # Eq. 2
    assert p.vfsf == pytest.approx((fm / pm) / (fu / pu))
    assert p.main.focal_px == pytest.approx(fm * 1000 / pm)
    # principal point defaults to the image centre (pixel-centre convention)
    assert (p.main.cx_px, p.main.cy_px) == ((wm - 1) / 2, (hm - 1) / 2)
    assert p.baseline_mm == NOMINAL_BASELINES[name] and p.baseline_nominal
    assert p.baseline_length_mm == pytest.approx(math.hypot(*NOMINAL_BASELINES[name]))
    # the YAML itself says the baseline is nominal
    assert "NOMINAL" in (profiles_dir() / f"{name}.yaml").read_text()
    # a main camera is a normal lens, an ultra-wide a wide one (35 mm equivalents from the sensor geometry)
    assert 22 < p.main.focal_35mm < 36 and 10 < p.ultrawide.focal_35mm < 18


def test_profile_for_exif():
    assert profile_for_exif("realme", "RMX3370").name == "realme-gt-neo2"
    assert profile_for_exif("  REALME ", "rmx3370").name == "realme-gt-neo2"  # case and spaces
    assert profile_for_exif("HUAWEI", "ELE-L29").name == "huawei-p30"
    assert profile_for_exif("Xiaomi", "Mi 10").name == "xiaomi-10"
    assert profile_for_exif("Xiaomi", "Mi 9T") is None
    assert profile_for_exif("Apple", "RMX3370") is None  # the make must match too
    assert profile_for_exif(None, "RMX3370") is None and profile_for_exif("realme", None) is None


def test_scaled_to_keeps_the_optics():
    spec = load_profile("xiaomi-10").main
    binned = spec.scaled_to(spec.width_px // 2, spec.height_px // 2)  # 4-in-1 binning: 108 MP -> 27 MP
    assert binned.focal_mm == spec.focal_mm and binned.pixel_size_um == pytest.approx(2 * spec.pixel_size_um)
    assert binned.focal_px == pytest.approx(spec.focal_px / 2)
    assert binned.focal_35mm == pytest.approx(spec.focal_35mm)
    assert binned.cx_px == pytest.approx((spec.cx_px + 0.5) / 2 - 0.5) == (binned.width_px - 1) / 2


def _raw(name: str = "realme-gt-neo2") -> dict:
    return yaml.safe_load((profiles_dir() / f"{name}.yaml").read_text())


def _write(tmp_path, raw) -> str:
    path = tmp_path / "phone.yaml"
    path.write_text(yaml.safe_dump(raw) if not isinstance(raw, str) else raw)
    return str(path)


@pytest.mark.parametrize("field", ["name", "exif", "exif.make", "exif.models", "cameras", "cameras.main",
                                   "cameras.ultrawide", "cameras.main.focal_mm", "cameras.main.pixel_size_um",
                                   "cameras.ultrawide.resolution", "baseline_mm"])
def test_missing_field_names_file_and_field(tmp_path, field):
    raw = _raw()
    node = raw
    *parents, leaf = field.split(".")
    for key in parents:
        node = node[key]
    del node[leaf]
    path = _write(tmp_path, raw)
    with pytest.raises(UserError) as exc:
        load_profile(path)
    assert str(exc.value) == f"{path}: missing field '{field}'"


@pytest.mark.parametrize("edit,field", [
    (lambda r: r["cameras"]["main"].update(focal_mm="5.58mm"), "cameras.main.focal_mm"),
    (lambda r: r["cameras"]["ultrawide"].update(pixel_size_um=-1.12), "cameras.ultrawide.pixel_size_um"),
    (lambda r: r["cameras"]["main"].update(resolution=[6944]), "cameras.main.resolution"),
    (lambda r: r["cameras"]["main"].update(principal_point="centre"), "cameras.main.principal_point"),
    (lambda r: r["cameras"]["ultrawide"].update(distortion="none"), "cameras.ultrawide.distortion"),
    (lambda r: r.update(baseline_mm=[0, 0, 0]), "baseline_mm"),
    (lambda r: r.update(baseline_mm="12"), "baseline_mm"),
    (lambda r: r["exif"].update(models=[]), "exif.models"),
])
def test_bad_values_name_file_and_field(tmp_path, edit, field):
    raw = _raw()
    edit(raw)
    path = _write(tmp_path, raw)
    with pytest.raises(UserError) as exc:
        load_profile(path)
    msg = str(exc.value)
    assert msg.startswith(f"{path}: ") and f"'{field}'" in msg and "\n" not in msg


def test_not_a_profile(tmp_path):
    with pytest.raises(UserError, match="not valid YAML"):
        load_profile(_write(tmp_path, "name: [unclosed\n"))
    with pytest.raises(UserError, match="must be a YAML mapping"):
        load_profile(_write(tmp_path, "- just\n- a list\n"))
    with pytest.raises(UserError, match="unknown phone 'nokia-3310'.*realme-gt-neo2"):
        load_profile("nokia-3310")


def test_custom_principal_point_and_loading_by_path(tmp_path):
    raw = _raw("huawei-p30")
    raw["cameras"]["main"]["principal_point"] = [2740.0, 3650.5]
    raw["baseline_nominal"] = False
    p = load_profile(_write(tmp_path, raw))
    assert (p.main.cx_px, p.main.cy_px) == (2740.0, 3650.5) and not p.baseline_nominal
    assert p.source_path.endswith("phone.yaml")
    assert parse_profile(raw, "inline").source_path == "inline"
    assert isinstance(p.main, CameraSpec)

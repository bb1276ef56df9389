"""Phone profiles: the two cameras of a phone and where one sits relative to the other.

A profile is one YAML file in phone_profiles/ (or any path). Loading checks every field and names the
file and the field when something is missing or wrong, because a silently wrong focal length or baseline
turns into a silently wrong tree.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path

import yaml

from applepheno.errors import UserError

# Diagonal of a 36 x 24 mm frame: the reference of every "35 mm equivalent" focal length.
FULL_FRAME_DIAGONAL_MM = math.hypot(36.0, 24.0)


@dataclass(frozen=True)
class CameraSpec:
    """One camera of the phone at its native resolution."""

    focal_mm: float
    pixel_size_um: float
    width_px: int
    height_px: int
    cx_px: float
    cy_px: float
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)  # OpenCV order: k1 k2 p1 p2 k3

    @property
    def focal_px(self) -> float:
        return self.focal_mm * 1000.0 / self.pixel_size_um

    @property
    def sensor_diagonal_mm(self) -> float:
        return math.hypot(self.width_px, self.height_px) * self.pixel_size_um / 1000.0

    @property
    def focal_35mm(self) -> float:
        """35 mm equivalent focal length implied by the sensor geometry (no digital zoom)."""
        return self.focal_mm * FULL_FRAME_DIAGONAL_MM / self.sensor_diagonal_mm

    @property
    def aspect(self) -> float:
        return self.width_px / self.height_px

    def scaled_to(self, width_px: int, height_px: int) -> CameraSpec:
        """The same optics recorded at another resolution of the same aspect (binning, downscaled copy).

        The pixel size grows as the pixel count shrinks, so focal_mm stays and focal_px scales with width.
        """
        s = self.width_px / width_px
        return replace(
            self,
            pixel_size_um=self.pixel_size_um * s,
            width_px=width_px,
            height_px=height_px,
            cx_px=(self.cx_px + 0.5) / s - 0.5,
            cy_px=(self.cy_px + 0.5) / s - 0.5,
        )


@dataclass(frozen=True)
class PhoneProfile:
    name: str
    display_name: str
    make: str
    models: tuple[str, ...]
    main: CameraSpec
    ultrawide: CameraSpec
    baseline_mm: tuple[float, float, float]  # ultra-wide optical centre in the main camera frame
    baseline_nominal: bool
    source_path: str

    @property
    def vfsf(self) -> float:
        """Virtual focal scaling factor (paper Eq. 2): ultra-wide pixel focal -> main pixel focal."""
        return vfsf(self.main, self.ultrawide)

    @property
    def baseline_length_mm(self) -> float:
        return math.sqrt(sum(b * b for b in self.baseline_mm))


def vfsf(main: CameraSpec, ultrawide: CameraSpec) -> float:
    return main.focal_px / ultrawide.focal_px


def profiles_dir() -> Path:
    return Path(str(resources.files("applepheno.phone_profiles")))


def list_profiles() -> list[str]:
    return sorted(p.stem for p in profiles_dir().glob("*.yaml"))


def load_profile(name_or_path: str | Path) -> PhoneProfile:
    """Load a profile by name (a file in phone_profiles/) or by path to a YAML file."""
    path = Path(name_or_path)
    if path.suffix not in (".yaml", ".yml") or not path.exists():
        candidate = profiles_dir() / f"{name_or_path}.yaml"
        if not candidate.exists():
            known = ", ".join(list_profiles())
            raise UserError(f"unknown phone '{name_or_path}' (known profiles: {known}; or give a YAML path)")
        path = candidate
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise UserError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    return parse_profile(raw, str(path))


def profile_for_exif(make: str | None, model: str | None) -> PhoneProfile | None:
    """The profile whose EXIF Make/Model strings match a photo's, if any (case- and space-insensitive)."""
    if not make or not model:
        return None

    def norm(s: str) -> str:
        return " ".join(s.lower().split())

    for name in list_profiles():
        prof = load_profile(name)
        if norm(prof.make) == norm(make) and norm(model) in {norm(m) for m in prof.models}:
            return prof
    return None


def parse_profile(raw: object, source: str) -> PhoneProfile:
    """Validate a profile dict; every problem names the file and the field."""

    def need(node: object, key: str, where: str) -> object:
        if not isinstance(node, dict) or key not in node or node[key] is None:
            raise UserError(f"{source}: missing field '{where}{key}'")
        return node[key]

    def number(node: object, key: str, where: str, positive: bool = True) -> float:
        value = need(node, key, where)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise UserError(f"{source}: field '{where}{key}' must be a number, got {value!r}")
        if positive and value <= 0:
            raise UserError(f"{source}: field '{where}{key}' must be positive, got {value!r}")
        return float(value)

    def camera(key: str) -> CameraSpec:
        node = need(need(raw, "cameras", ""), key, "cameras.")
        where = f"cameras.{key}."
        res = need(node, "resolution", where)
        if not (isinstance(res, list) and len(res) == 2 and all(isinstance(v, int) and v > 0 for v in res)):
            raise UserError(f"{source}: field '{where}resolution' must be [width, height] in px, got {res!r}")
        width, height = res
        pp = node.get("principal_point") if isinstance(node, dict) else None
        if pp is None:
            cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
        elif isinstance(pp, list) and len(pp) == 2 and all(isinstance(v, (int, float)) for v in pp):
            cx, cy = float(pp[0]), float(pp[1])
        else:
            raise UserError(f"{source}: field '{where}principal_point' must be [cx, cy] in px or null")
        dist = node.get("distortion") or [0.0] * 5
        if not (isinstance(dist, list) and all(isinstance(v, (int, float)) for v in dist)):
            raise UserError(f"{source}: field '{where}distortion' must be a list of numbers")
        return CameraSpec(
            focal_mm=number(node, "focal_mm", where),
            pixel_size_um=number(node, "pixel_size_um", where),
            width_px=width,
            height_px=height,
            cx_px=cx,
            cy_px=cy,
            distortion=tuple(float(v) for v in dist),
        )

    if not isinstance(raw, dict):
        raise UserError(f"{source}: a profile must be a YAML mapping")
    name = need(raw, "name", "")
    exif = need(raw, "exif", "")
    make = need(exif, "make", "exif.")
    models = need(exif, "models", "exif.")
    if not isinstance(models, list) or not models:
        raise UserError(f"{source}: field 'exif.models' must be a non-empty list of EXIF Model strings")
    baseline = need(raw, "baseline_mm", "")
    if not (isinstance(baseline, list) and len(baseline) in (2, 3) and all(
            isinstance(v, (int, float)) for v in baseline)):
        raise UserError(f"{source}: field 'baseline_mm' must be [x, y] or [x, y, z] in mm")
    bx, by, *bz = (float(v) for v in baseline)
    if math.hypot(bx, by, *(bz or [0.0])) == 0:
        raise UserError(f"{source}: field 'baseline_mm' must not be zero")
    return PhoneProfile(
        name=str(name),
        display_name=str(raw.get("display_name", name)),
        make=str(make),
        models=tuple(str(m) for m in models),
        main=camera("main"),
        ultrawide=camera("ultrawide"),
        baseline_mm=(bx, by, bz[0] if bz else 0.0),
        baseline_nominal=bool(raw.get("baseline_nominal", True)),
        source_path=source,
    )

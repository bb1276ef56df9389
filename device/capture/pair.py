"""A recorded pair: two photos (main + ultra-wide) of one tree and the geometry that goes with them.

A pair is a folder holding main.jpg and ultrawide.jpg and optionally capture.json (the simulator also
writes truth.json there; the runtime never opens it), or two explicit photo paths.

Where the geometry comes from, most trusted first, per item:
- capture.json (Camera2 characteristics recorded by the capturing app): intrinsics, baseline, rotation,
  distortion, gravity;
- the phone profile: `phone=` (name or YAML path), else the one matching EXIF Make/Model;
- EXIF alone: pixel focal from FocalLengthIn35mmFilm and the image diagonal; the baseline must then
  come from the user.
An explicit `baseline_mm` beats all three.

Which photo is main is decided by EXIF focal length (the longer lens), not by the file names, because
a renamed or swapped pair must not silently become a wrong depth.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from applepheno.device.capture import camera2
from applepheno.device.capture.exif import FULL_FRAME_DIAGONAL_MM, ExifInfo, digital_zoom_warnings, read_exif
from applepheno.device.capture.images import check_complete, read_image
from applepheno.device.capture.orientation import Turn, photo_turn
from applepheno.device.capture.profiles import CameraSpec, PhoneProfile, load_profile, profile_for_exif
from applepheno.device.geometry import Intrinsics
from applepheno.errors import UserError

PHOTO_SUFFIXES = (".jpg", ".jpeg", ".png")
CAPTURE_NAME = "capture.json"
# Two resolutions have "the same aspect" when they differ by no more than rounding a downscaled copy.
ASPECT_TOLERANCE = 0.003


@dataclass(frozen=True)
class PairCamera:
    path: str
    role: str  # "main" | "ultrawide"
    width_px: int  # upright photo
    height_px: int
    intrinsics: Intrinsics  # at the upright photo's resolution
    focal_mm: float | None
    pixel_size_um: float | None
    distortion: tuple[float, ...] | None  # Android model, upright frame (capture.json); None = none known
    distortion_opencv: tuple[float, ...] | None  # OpenCV k1 k2 p1 p2 k3 for cv2 remaps; None = none known
    orientation: int | None
    exif: ExifInfo = field(repr=False)


@dataclass(frozen=True)
class RecordedPair:
    main: PairCamera
    ultrawide: PairCamera
    phone: str | None  # profile name, None in EXIF-only mode
    source: str  # "profile" | "capture.json" | "exif-only": where the intrinsics came from
    baseline_mm: tuple[float, float, float]  # ultra-wide optical centre in the main camera frame
    baseline_source: str  # "profile (nominal)" | "profile" | "capture.json" | "user"
    rotation_main_from_ultrawide: np.ndarray | None
    gravity_main: np.ndarray | None  # unit "down" in the main camera frame
    warnings: tuple[str, ...]
    notes: tuple[str, ...]  # what the reader decided that a user may want to know (not a problem)
    folder: str | None = None
    capture_path: str | None = None
    phone_display_name: str | None = None

    @property
    def vfsf(self) -> float:
        """Paper Eq. 2 at the photos' own resolutions: ultra-wide pixel focal -> main pixel focal."""
        return self.main.intrinsics.focal_px / self.ultrawide.intrinsics.focal_px

    @property
    def baseline_length_mm(self) -> float:
        return math.sqrt(sum(b * b for b in self.baseline_mm))


# --- locating pairs -----------------------------------------------------------------------------------

def _named_photo(folder: Path, stem: str) -> Path | None:
    for p in sorted(folder.iterdir()):
        if p.is_file() and p.stem.lower() == stem and p.suffix.lower() in PHOTO_SUFFIXES:
            return p
    return None


def is_pair_folder(folder: str | Path) -> bool:
    folder = Path(folder)
    return folder.is_dir() and _named_photo(folder, "main") is not None \
        and _named_photo(folder, "ultrawide") is not None


def find_pairs(root: str | Path) -> list[Path]:
    """`root` itself if it is a pair folder, else its pair sub-folders (sorted); [] when there are none."""
    root = Path(root)
    if not root.is_dir():
        return []
    if is_pair_folder(root):
        return [root]
    return [p for p in sorted(root.iterdir()) if is_pair_folder(p)]


def _resolve(path_or_paths: str | Path | tuple | list) -> tuple[Path, Path, Path | None, bool]:
    """(nominal main, nominal ultra-wide, pair folder or None, named-by-folder-convention)."""
    if isinstance(path_or_paths, (tuple, list)):
        if len(path_or_paths) != 2:
            raise UserError(f"{path_or_paths}: give a pair folder or exactly two photos")
        a, b = (Path(p) for p in path_or_paths)
        for p in (a, b):
            if not p.is_file():
                raise UserError(f"{p}: no such photo")
        return a, b, None, False
    folder = Path(path_or_paths)
    if not folder.exists():
        raise UserError(f"{folder}: no such file or folder")
    if not folder.is_dir():
        raise UserError(f"{folder}: give a pair folder (main.jpg + ultrawide.jpg) or two photos")
    main, uw = _named_photo(folder, "main"), _named_photo(folder, "ultrawide")
    if main is None or uw is None:
        missing = " and ".join(n for n, p in (("main.jpg", main), ("ultrawide.jpg", uw)) if p is None)
        raise UserError(f"{folder}: not a recorded pair (no {missing})")
    return main, uw, folder, True


# --- which photo is main ------------------------------------------------------------------------------

def _decide_roles(a: ExifInfo, b: ExifInfo, by_name: bool) -> tuple[ExifInfo, ExifInfo, list[str], list[str]]:
    """(main, ultra-wide, notes, warnings): the longer focal length is the main camera."""
    how = "the file names" if by_name else "the order given (first = main)"
    na, nb = Path(a.path).name, Path(b.path).name
    for key, label in (("focal_mm", "FocalLength"), ("focal_35mm", "FocalLengthIn35mmFilm")):
        fa, fb = getattr(a, key), getattr(b, key)
        if fa is None or fb is None:
            continue
        if abs(fa - fb) <= 0.02 * max(fa, fb):
            return a, b, [], [f"{na} and {nb} have the same {label} ({fa:g} mm): are they from two different "
                              f"cameras? Going by {how}"]
        warn = [] if key == "focal_mm" else [f"no FocalLength in both photos: main/ultra-wide decided by "
                                             f"FocalLengthIn35mmFilm ({na}: {fa:g} mm, {nb}: {fb:g} mm)"]
        if fa > fb:
            return a, b, [f"main = {na} (EXIF {label} {fa:g} mm > {fb:g} mm)"], warn
        return b, a, [f"swapped: {nb} is the main camera (EXIF {label} {fb:g} mm > {fa:g} mm), "
                      f"contrary to {how}"], warn
    lacking = [Path(i.path).name for i in (a, b) if i.focal_mm is None and i.focal_35mm is None]
    return a, b, [], [f"cannot tell main from ultra-wide by EXIF focal length (none in {', '.join(lacking)}): "
                      f"going by {how}"]


# --- per-camera geometry ------------------------------------------------------------------------------

def _same_aspect(w: int, h: int, ref_w: float, ref_h: float) -> bool:
    return abs(w / h - ref_w / ref_h) <= ASPECT_TOLERANCE * ref_w / ref_h


def _aspect_error(info: ExifInfo, ref_w: float, ref_h: float, what: str) -> UserError:
    w, h = info.upright_width_px, info.upright_height_px
    return UserError(f"{info.path}: {w} x {h} px has a different aspect ratio from {what} "
                     f"{ref_w:.0f} x {ref_h:.0f} (cropped, or EXIF Orientation {info.orientation} is wrong)")


def _is_centred(spec: CameraSpec) -> bool:
    return abs(spec.cx_px - (spec.width_px - 1) / 2) < 1e-6 and abs(spec.cy_px - (spec.height_px - 1) / 2) < 1e-6


def _from_profile(info: ExifInfo, spec: CameraSpec, role: str, warnings: list[str]) -> tuple[Intrinsics, CameraSpec]:
    w, h = info.upright_width_px, info.upright_height_px
    if (w, h) != (spec.width_px, spec.height_px):
        if not _same_aspect(w, h, spec.width_px, spec.height_px):
            raise _aspect_error(info, spec.width_px, spec.height_px, f"the profile's {role} camera")
        centred = _is_centred(spec)
        spec = spec.scaled_to(w, h)
        if centred:  # a rounded downscale keeps the centre at the centre
            spec = replace(spec, cx_px=(w - 1) / 2, cy_px=(h - 1) / 2)
        warnings.append(f"{Path(info.path).name}: {w} x {h} px, not the profile's {role} resolution (same aspect): "
                        f"same optics assumed (binned or downscaled), pixel size {spec.pixel_size_um:.3g} um")
    name = Path(info.path).name
    if info.focal_mm is not None and abs(info.focal_mm - spec.focal_mm) > 0.1 * spec.focal_mm:
        warnings.append(f"{name}: EXIF FocalLength {info.focal_mm:g} mm differs from the profile's {role} "
                        f"camera ({spec.focal_mm:g} mm): is this the right phone profile?")
    warnings.extend(digital_zoom_warnings(info, spec.focal_35mm))
    return Intrinsics(spec.focal_px, spec.cx_px, spec.cy_px, w, h), spec


def _from_exif_only(info: ExifInfo, warnings: list[str]) -> Intrinsics:
    w, h = info.upright_width_px, info.upright_height_px
    if info.focal_35mm is None:
        why = "is 0 (unknown)" if any("is 0" in n for n in info.notes) else "is missing"
        raise UserError(f"{info.path}: EXIF-only mode needs FocalLengthIn35mmFilm, which {why}; "
                        "give --phone NAME (a phone profile)")
    warnings.extend(digital_zoom_warnings(info))
    # The 35 mm value is defined by the diagonal field of view, so it fixes the pixel focal by the diagonal.
    focal_px = info.focal_35mm / FULL_FRAME_DIAGONAL_MM * math.hypot(w, h)
    return Intrinsics(focal_px, (w - 1) / 2, (h - 1) / 2, w, h)


def _from_capture(info: ExifInfo, cam: camera2.CaptureCamera, role: str, capture_path: str,
                  warnings: list[str], turn: Turn) -> tuple[Intrinsics, float | None]:
    """capture.json intrinsics at the photo's resolution, and the pixel size there (um) if recorded."""
    intr = turn.intrinsics(cam.intrinsics)
    w, h = info.upright_width_px, info.upright_height_px
    s = w / intr.width_px
    if (w, h) != (intr.width_px, intr.height_px):
        if not _same_aspect(w, h, intr.width_px, intr.height_px):
            raise _aspect_error(info, intr.width_px, intr.height_px, f"{capture_path} ({role} pixel array)")
        warnings.append(f"{Path(info.path).name}: {w} x {h} px, capture.json's {role} array is "
                        f"{intr.width_px} x {intr.height_px}: intrinsics scaled by {s:.4g}")
        intr = replace(intr.scaled(s), width_px=w, height_px=h)
    pixel_um = None
    if cam.physical_size_mm and cam.array_size:
        pixel_um = 1000.0 * cam.physical_size_mm[0] / cam.array_size[0] / s
    return intr, pixel_um


def _baseline_vector(baseline_mm: float | tuple | list) -> tuple[float, float, float]:
    """A bare number is the length along the image's y axis (+ = ultra-wide below main, as our phones)."""
    if isinstance(baseline_mm, (int, float)):
        b = (0.0, float(baseline_mm), 0.0)
    else:
        vals = [float(v) for v in baseline_mm]
        if len(vals) not in (2, 3):
            raise UserError(f"baseline {baseline_mm!r}: give B, (x, y) or (x, y, z) in mm")
        b = (vals[0], vals[1], vals[2] if len(vals) == 3 else 0.0)
    if math.hypot(*b) == 0 or not all(math.isfinite(v) for v in b):
        raise UserError(f"baseline {baseline_mm!r}: must be a finite, non-zero length in mm")
    return b


def _fmt_vec(b: tuple[float, ...]) -> str:
    return "(" + ", ".join(f"{round(v, 3) + 0.0:g}" for v in b) + ")"


def _pair_turn(main: ExifInfo, notes: list[str]) -> Turn:
    """How the phone was held, from the main photo."""
    turn = photo_turn(main.width_px, main.height_px, main.orientation, str(main.path))
    if not turn.identity:
        b = turn.vector((0.0, 1.0, 0.0))
        side = {(1, 0): "right of", (-1, 0): "left of", (0, -1): "above"}.get((round(b[0]), round(b[1])), "beside")
        notes.append(f"{turn.name} (EXIF Orientation {main.orientation}): the ultra-wide sits {side} the main "
                     "camera in the upright photo")
        if main.width_px > main.height_px and main.orientation in (None, 1):
            notes.append("a landscape photo stored upright with Orientation 1 does not say which way the phone "
                         "was turned: its top is assumed to the left (as the sensor stores it)")
    return turn


def _check_same_turn(turn: Turn, main: ExifInfo, uw: ExifInfo) -> None:
    turn_uw = photo_turn(uw.width_px, uw.height_px, uw.orientation, str(uw.path))
    if turn_uw.matrix != turn.matrix:
        raise UserError(f"{uw.path}: taken {turn_uw.name} (EXIF Orientation {uw.orientation}) but "
                        f"{Path(main.path).name} {turn.name} (Orientation {main.orientation}): not one capture "
                        "of the pair")


def read_pair(path_or_paths: str | Path | tuple | list, phone: str | None = None,
              baseline_mm: float | tuple | None = None) -> RecordedPair:
    """Read a recorded pair's EXIF and geometry (no pixels decoded except to check completeness)."""
    nominal_main, nominal_uw, folder, by_name = _resolve(path_or_paths)
    infos = []
    for p in (nominal_main, nominal_uw):
        info = read_exif(p)
        check_complete(p)
        infos.append(info)
    main_info, uw_info, notes, warnings = _decide_roles(infos[0], infos[1], by_name)
    turn = _pair_turn(main_info, notes)

    profile: PhoneProfile | None = None
    if phone:
        profile = load_profile(phone)
        notes.append(f"profile {profile.name} (--phone)")
    else:
        profile = profile_for_exif(main_info.make, main_info.model) or profile_for_exif(uw_info.make, uw_info.model)
        if profile:
            notes.append(f"profile {profile.name} (from EXIF {main_info.make} {main_info.model})")
    if (main_info.make, main_info.model) != (uw_info.make, uw_info.model) and main_info.has_exif \
            and uw_info.has_exif:
        warnings.append(f"the photos come from different phones by EXIF ({main_info.make} {main_info.model} vs "
                        f"{uw_info.make} {uw_info.model})")

    capture = None
    capture_path = folder / CAPTURE_NAME if folder else None
    if capture_path is not None and capture_path.is_file():
        capture = camera2.load_capture(capture_path)
    else:
        capture_path = None
    user_baseline = _baseline_vector(baseline_mm) if baseline_mm is not None else None

    if profile is None and not (capture and capture.main.intrinsics and capture.ultrawide.intrinsics):
        for info in (main_info, uw_info):
            if not info.has_exif:
                raise UserError(f"{info.path}: no EXIF metadata (no Make/Model, no focal length) and no "
                                "capture.json; give --phone NAME")
        if user_baseline is None and not (capture and capture.baseline_mm()):
            which = (f"EXIF Make/Model '{main_info.make}' / '{main_info.model}'" if main_info.make or main_info.model
                     else "a photo without EXIF Make/Model")
            raise UserError(f"{main_info.path}: no phone profile for {which}; give --phone NAME or --baseline-mm "
                            "(EXIF-only mode)")

    cams, sources = {}, {}
    for role, info in (("main", main_info), ("ultrawide", uw_info)):
        cap_cam = getattr(capture, role) if capture else None
        spec = getattr(profile, role) if profile else None
        pixel_um: float | None = None
        if cap_cam is not None and cap_cam.intrinsics is not None:
            try:
                intr, pixel_um = _from_capture(info, cap_cam, role, str(capture_path), warnings, turn)
            except UserError:
                _check_same_turn(turn, main_info, uw_info)  # a photo held the other way: say that instead
                raise
            sources[role] = "capture.json"
            if spec is not None:
                warnings.extend(digital_zoom_warnings(info, spec.focal_35mm))
            else:
                warnings.extend(digital_zoom_warnings(info))
        elif spec is not None:
            try:
                intr, spec = _from_profile(info, turn.spec(spec), role, warnings)
            except UserError:
                _check_same_turn(turn, main_info, uw_info)
                raise
            pixel_um = spec.pixel_size_um
            sources[role] = "profile"
        else:
            intr = _from_exif_only(info, warnings)
            sources[role] = "exif-only"
        focal_mm = info.focal_mm if info.focal_mm is not None else (spec.focal_mm if spec else None)
        if pixel_um is None and focal_mm is not None:
            pixel_um = focal_mm * 1000.0 / intr.focal_px
        kappa = cap_cam.distortion_android_upright if cap_cam is not None else None
        kappa = turn.android_distortion(kappa) if kappa is not None and any(kappa) else None
        if kappa is not None:
            dist_cv: tuple[float, ...] | None = camera2.opencv_from_android_distortion(kappa)[0]
        elif spec is not None and sources[role] == "capture.json" and any(spec.distortion):
            dist_cv = turn.opencv_distortion(spec.distortion)
        elif spec is not None and any(spec.distortion):
            dist_cv = tuple(spec.distortion)
        else:
            dist_cv = None
        # Missing or odd EXIF is harmless with a profile, but a user checking a capture wants to see it.
        warnings.extend(f"{Path(info.path).name}: {n}" for n in info.notes)
        cams[role] = PairCamera(str(info.path), role, intr.width_px, intr.height_px, intr, focal_mm, pixel_um,
                                kappa, dist_cv, info.orientation, info)
    # after the per-camera checks, which name a photo's own missing EXIF more precisely
    _check_same_turn(turn, main_info, uw_info)
    if "exif-only" in sources.values() and profile is None:
        source = "exif-only"
    elif set(sources.values()) == {"capture.json"}:
        source = "capture.json"
    else:
        source = "profile"
        if "capture.json" in sources.values():
            notes.append(f"intrinsics: {sources['main']} (main), {sources['ultrawide']} (ultra-wide)")

    cap_baseline = capture.baseline_mm() if capture else None
    if user_baseline is not None:
        baseline, baseline_source = user_baseline, "user"
        other = cap_baseline or (profile.baseline_mm if profile else None)
        if other is not None and np.linalg.norm(np.subtract(other, user_baseline)) > 0.5:
            notes.append(f"baseline {_fmt_vec(user_baseline)} mm from the user replaces {_fmt_vec(other)} mm")
    elif cap_baseline is not None:
        baseline, baseline_source = cap_baseline, "capture.json"
    elif profile is not None:
        baseline = profile.baseline_mm
        baseline_source = "profile (nominal)" if profile.baseline_nominal else "profile"
        if profile.baseline_nominal:
            warnings.append(f"baseline {_fmt_vec(baseline)} mm is the profile's nominal value (not calibrated)")
    else:
        raise UserError(f"{capture_path}: has no LENS_POSE_TRANSLATION for both cameras and there is no phone "
                        "profile; give --phone NAME or --baseline-mm")

    # Every source gives these in the phone's portrait frame; the rest of the pipeline works in the photo's.
    baseline = tuple(turn.vector(baseline))
    rotation = capture.rotation_main_from_ultrawide() if capture else None
    rotation = turn.rotation(rotation) if rotation is not None else None
    gravity = capture.gravity_main() if capture else None
    gravity = turn.vector(gravity) if gravity is not None else None
    return RecordedPair(
        main=cams["main"],
        ultrawide=cams["ultrawide"],
        phone=profile.name if profile else None,
        source=source,
        baseline_mm=tuple(float(v) for v in baseline),
        baseline_source=baseline_source,
        rotation_main_from_ultrawide=rotation,
        gravity_main=gravity,
        warnings=tuple(warnings),
        notes=tuple(notes),
        folder=str(folder) if folder else None,
        capture_path=str(capture_path) if capture_path else None,
        phone_display_name=profile.display_name if profile else None,
    )


def _decode(cam: PairCamera, reduce: int) -> tuple[np.ndarray, Intrinsics]:
    img, scale = read_image(cam.path, reduce, orientation=cam.orientation, check=False)
    h, w = img.shape[:2]
    # Reduced decode is ceil(W / r) wide while the scale is exactly 1/r; keep the real size.
    intr = replace(cam.intrinsics.scaled(scale), width_px=w, height_px=h)
    return img, intr


def decoded_intrinsics(cam: PairCamera, reduce: int) -> Intrinsics:
    """The intrinsics `_decode` will give for this reduction, known before decoding: libjpeg's DCT scaling
    makes the image ceil(W / r) x ceil(H / r), whatever the orientation."""
    intr = cam.intrinsics
    return replace(intr.scaled(1.0 / reduce), width_px=-(-intr.width_px // reduce),
                   height_px=-(-intr.height_px // reduce))


def load_images(pair: RecordedPair, main_reduce: int = 1, uw_reduce: int = 1, parallel: bool = False,
                then_ultrawide=None) -> tuple:
    """Decode both photos upright (optionally reduced) with the intrinsics of the decoded images.

    `then_ultrawide(uw_img, uw_intrinsics)`, when given, runs on the ultra-wide's thread right after its
    decode (parallel only), while the larger main photo is still decoding; its result comes back fifth."""
    if parallel:  # libjpeg releases the GIL: two decodes on two cores
        def ultrawide():
            img, intr = _decode(pair.ultrawide, uw_reduce)
            return img, intr, (then_ultrawide(img, intr) if then_ultrawide is not None else None)

        with ThreadPoolExecutor(2) as ex:
            fm = ex.submit(_decode, pair.main, main_reduce)
            fu = ex.submit(ultrawide)
            (main_img, main_intr), (uw_img, uw_intr, extra) = fm.result(), fu.result()
        if then_ultrawide is not None:
            return main_img, uw_img, main_intr, uw_intr, extra
    else:
        main_img, main_intr = _decode(pair.main, main_reduce)
        uw_img, uw_intr = _decode(pair.ultrawide, uw_reduce)
    return main_img, uw_img, main_intr, uw_intr

"""EXIF of a phone photo, read with Pillow: just what the measuring needs.

FocalLength and FocalLengthIn35mmFilm sit in the Exif sub-IFD (0x8769), not in IFD0 beside Make and
Model. Phones are sloppy here: some write FocalLengthIn35mmFilm = 0 or leave it out, some leave out the
focal length, and some fold digital zoom into the 35 mm value. Those cases come back as None plus a
note, never as a crash; the caller decides whether it can do without the value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from PIL import Image, UnidentifiedImageError

from applepheno.device.capture.images import bomb_error, check_pixel_count, open_photo
from applepheno.errors import UserError

EXIF_IFD = 0x8769
TAG_MAKE, TAG_MODEL, TAG_ORIENTATION = 0x010F, 0x0110, 0x0112
TAG_DATETIME_ORIGINAL, TAG_FOCAL_LENGTH, TAG_FOCAL_35MM, TAG_DIGITAL_ZOOM = 0x9003, 0x920A, 0xA405, 0xA404

# Orientations 5-8 store the picture turned by 90 degrees: its upright width is the stored height.
TRANSPOSING_ORIENTATIONS = (5, 6, 7, 8)

# Smallest sensor diagonal any phone camera has had (about a 1/5" type sensor). A 35 mm value implying a
# smaller sensor than this is almost certainly digital zoom rather than the lens.
MIN_PHONE_SENSOR_DIAGONAL_MM = 3.4
FULL_FRAME_DIAGONAL_MM = math.hypot(36.0, 24.0)


@dataclass(frozen=True)
class ExifInfo:
    path: str
    make: str | None
    model: str | None
    focal_mm: float | None
    focal_35mm: float | None  # None when missing or written as 0 ("unknown")
    width_px: int  # as stored in the JPEG frame
    height_px: int
    orientation: int | None  # EXIF Orientation 1..8, None when absent
    datetime_original: str | None  # "YYYY:MM:DD HH:MM:SS" as written
    upright_width_px: int
    upright_height_px: int
    digital_zoom_ratio: float | None = None
    has_exif: bool = False
    notes: tuple[str, ...] = ()  # what was missing or odd, one short sentence each

    @property
    def transposed(self) -> bool:
        return self.orientation in TRANSPOSING_ORIENTATIONS


def _text(value: object) -> str | None:
    if value is None:
        return None
    if isinstance(value, bytes):
        value = value.decode("ascii", "replace")
    s = str(value).replace("\x00", "").strip()
    return s or None


def _number(value: object) -> float | None:
    """A rational / int EXIF value as float; None for missing, 0/0 and other non-finite values."""
    if value is None:
        return None
    if isinstance(value, tuple):  # some writers store a one-element tuple
        if not value:
            return None
        value = value[0]
    try:
        x = float(value)
    except (TypeError, ValueError, ZeroDivisionError):
        return None
    return x if math.isfinite(x) else None


def read_exif(path: str | Path) -> ExifInfo:
    """Read the EXIF fields of one photo. Unreadable / non-image / truncated header -> UserError."""
    path = Path(path)
    try:
        with open_photo(path) as im:
            width, height = im.size
            exif = im.getexif()
            sub = exif.get_ifd(EXIF_IFD) if exif else {}
    except Image.DecompressionBombError as exc:
        raise bomb_error(path, exc) from None
    except FileNotFoundError:
        raise UserError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise UserError(f"{path}: is a folder, not a photo") from None
    except UnidentifiedImageError:
        raise UserError(f"{path}: not an image file (Pillow cannot identify it)") from None
    except (OSError, SyntaxError, ValueError) as exc:
        raise UserError(f"{path}: cannot read the image header ({exc})") from None

    check_pixel_count(path, width, height)
    notes: list[str] = []
    has_exif = bool(exif)
    if not has_exif:
        notes.append("no EXIF metadata")
    make, model = _text(exif.get(TAG_MAKE)), _text(exif.get(TAG_MODEL))

    focal_mm = _number(sub.get(TAG_FOCAL_LENGTH))
    if focal_mm is not None and focal_mm <= 0:
        focal_mm = None
    if has_exif and focal_mm is None:
        notes.append("no FocalLength in EXIF")

    raw35 = _number(sub.get(TAG_FOCAL_35MM))
    focal_35mm = raw35 if raw35 is not None and raw35 > 0 else None
    if has_exif and raw35 is not None and raw35 <= 0:
        notes.append("FocalLengthIn35mmFilm is 0 (unknown)")
    elif has_exif and raw35 is None:
        notes.append("no FocalLengthIn35mmFilm in EXIF")

    orientation_raw = exif.get(TAG_ORIENTATION)
    orientation = int(orientation_raw) if isinstance(orientation_raw, int) else None
    if orientation is not None and not 1 <= orientation <= 8:
        notes.append(f"invalid Orientation {orientation} ignored")
        orientation = None

    zoom = _number(sub.get(TAG_DIGITAL_ZOOM))
    zoom = zoom if zoom is not None and zoom > 0 else None
    transposed = orientation in TRANSPOSING_ORIENTATIONS
    return ExifInfo(
        path=str(path),
        make=make,
        model=model,
        focal_mm=focal_mm,
        focal_35mm=focal_35mm,
        width_px=width,
        height_px=height,
        orientation=orientation,
        datetime_original=_text(sub.get(TAG_DATETIME_ORIGINAL)),
        upright_width_px=height if transposed else width,
        upright_height_px=width if transposed else height,
        digital_zoom_ratio=zoom,
        has_exif=has_exif,
        notes=tuple(notes),
    )


def implied_sensor_diagonal_mm(info: ExifInfo) -> float | None:
    """Sensor diagonal that FocalLength and FocalLengthIn35mmFilm together imply (if both are there)."""
    if info.focal_mm is None or info.focal_35mm is None:
        return None
    return info.focal_mm * FULL_FRAME_DIAGONAL_MM / info.focal_35mm


def digital_zoom_warnings(info: ExifInfo, lens_focal_35mm: float | None = None) -> list[str]:
    """Warnings when FocalLengthIn35mmFilm describes a digital zoom rather than the lens.

    A digitally zoomed photo carries the lens's own FocalLength but a 35 mm value multiplied by the zoom
    (iPhone 6: 4.15 mm, "57 mm" at 1.97x). Taken at face value it reads as a longer lens. Evidence, in the
    order of trust: the DigitalZoomRatio tag, the lens's known 35 mm value (a profile), and a sensor size
    implied by the two focal lengths that no phone has.
    """
    if info.focal_35mm is None:
        return []
    name = Path(info.path).name
    zoom = info.digital_zoom_ratio
    if zoom is not None and zoom > 1.01:
        lens35 = info.focal_35mm / zoom
        return [f"{name}: 35 mm value includes digital zoom (DigitalZoomRatio {zoom:.2f}: "
                f"FocalLengthIn35mmFilm {info.focal_35mm:g} mm, the lens alone about {lens35:.0f} mm)"]
    if lens_focal_35mm is not None and info.focal_35mm > 1.1 * lens_focal_35mm:
        return [f"{name}: 35 mm value includes digital zoom (FocalLengthIn35mmFilm {info.focal_35mm:g} mm, "
                f"but the lens is {lens_focal_35mm:.0f} mm equivalent: about "
                f"{info.focal_35mm / lens_focal_35mm:.2f}x zoom)"]
    diag = implied_sensor_diagonal_mm(info)
    if lens_focal_35mm is None and diag is not None and diag < MIN_PHONE_SENSOR_DIAGONAL_MM:
        return [f"{name}: 35 mm value probably includes digital zoom (FocalLength {info.focal_mm:g} mm and "
                f"FocalLengthIn35mmFilm {info.focal_35mm:g} mm imply a {diag:.1f} mm sensor diagonal, "
                "smaller than any phone camera)"]
    return []


def write_exif_jpeg(path: str | Path, stored_bgr, *, make: str | None = None, model: str | None = None,
                    focal_mm: float | None = None, focal_35mm: float | None = None,
                    orientation: int | None = None, datetime_original: str | None = None,
                    digital_zoom_ratio: float | None = None, quality: int = 95) -> None:
    """Write a JPEG carrying the EXIF fields a phone would (for the simulator and tests).

    `stored_bgr` is written as stored; to save an upright picture the way phones do, turn it with
    images.stored_from_upright(img, orientation) first.
    """
    from fractions import Fraction

    from PIL import TiffImagePlugin

    def rational(x: float) -> TiffImagePlugin.IFDRational:
        f = Fraction(x).limit_denominator(10000)
        return TiffImagePlugin.IFDRational(f.numerator, f.denominator)

    exif = Image.Exif()
    for tag, value in ((TAG_MAKE, make), (TAG_MODEL, model), (TAG_ORIENTATION, orientation)):
        if value is not None:
            exif[tag] = value
    sub = exif.get_ifd(EXIF_IFD)
    if focal_mm is not None:
        sub[TAG_FOCAL_LENGTH] = rational(focal_mm)
    if focal_35mm is not None:
        sub[TAG_FOCAL_35MM] = int(round(focal_35mm))
    if datetime_original is not None:
        sub[TAG_DATETIME_ORIGINAL] = datetime_original
    if digital_zoom_ratio is not None:
        sub[TAG_DIGITAL_ZOOM] = rational(digital_zoom_ratio)
    rgb = stored_bgr[..., ::-1] if stored_bgr.ndim == 3 else stored_bgr
    Image.fromarray(rgb).save(path, "JPEG", quality=quality, exif=exif if len(exif) or sub else b"")

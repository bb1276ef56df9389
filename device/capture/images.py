"""Decoding photos: upright (EXIF orientation honoured), optionally reduced, and refusing broken files.

cv2.imread fills the missing part of a truncated JPEG with grey and says so only on stderr, which would
turn a half-copied photo into a silently wrong tree; so completeness is checked first.

Reduced decode uses libjpeg's DCT scaling (cv2.IMREAD_REDUCED_COLOR_2/4/8): a 64 MP photo decoded at 1/4
costs a fraction of the full decode and never exists at full size. Output pixel k covers source pixels
[k*r, (k+1)*r), so in the pixel-centre convention the scale is exactly 1/r (the size is ceil(W / r)).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from applepheno.errors import UserError

REDUCED_FLAGS = {1: cv2.IMREAD_COLOR, 2: cv2.IMREAD_REDUCED_COLOR_2, 4: cv2.IMREAD_REDUCED_COLOR_4,
                 8: cv2.IMREAD_REDUCED_COLOR_8}
JPEG_SOI, JPEG_EOI = b"\xff\xd8", b"\xff\xd9"
# The largest phone sensors on sale are 200 MP (16320 x 12240). Pillow's own guard (it refuses past 179 MP)
# would refuse their photos; ours admits them and still refuses a header that claims far more.
MAX_PHOTO_PIXELS = 250_000_000
Image.MAX_IMAGE_PIXELS = MAX_PHOTO_PIXELS  # Pillow warns past this and refuses past twice it


def check_pixel_count(path: str | Path, width_px: int, height_px: int) -> None:
    if width_px * height_px > MAX_PHOTO_PIXELS:
        raise UserError(f"{path}: {width_px} x {height_px} px ({width_px * height_px / 1e6:.0f} MP) is larger "
                        f"than any phone photo (limit {MAX_PHOTO_PIXELS / 1e6:.0f} MP)")


def open_photo(path: str | Path) -> Image.Image:
    """Image.open without Pillow's warning between our limit and twice it: check_pixel_count says it once."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", Image.DecompressionBombWarning)
        return Image.open(path)


def bomb_error(path: str | Path, exc: Exception) -> UserError:
    """Pillow's refusal of a header past twice the limit, as the one-line error of check_pixel_count."""
    return UserError(f"{path}: larger than any phone photo (limit {MAX_PHOTO_PIXELS / 1e6:.0f} MP; {exc})")


def is_jpeg(path: str | Path) -> bool:
    with open(path, "rb") as f:
        return f.read(2) == JPEG_SOI


def _ends_with_eoi(path: Path) -> bool:
    """True if the file's last non-padding bytes are the JPEG end-of-image marker."""
    with open(path, "rb") as f:
        f.seek(0, 2)
        size = f.tell()
        f.seek(max(0, size - 4096))
        tail = f.read().rstrip(b"\x00")  # some phones pad with zeros after EOI
    return tail.endswith(JPEG_EOI)


def check_complete(path: str | Path) -> None:
    """Raise UserError if the photo is truncated or cannot be decoded.

    Most JPEGs end with EOI, which is a cheap check. Some phones append data after it (Samsung's trailer),
    so when the end is not EOI the scan is decoded once by Pillow at 1/8 scale, which reads every byte
    and raises on a short file.
    """
    path = Path(path)
    try:
        if is_jpeg(path) and _ends_with_eoi(path):
            return
    except OSError as exc:
        raise UserError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        with open_photo(path) as im:
            check_pixel_count(path, *im.size)
            im.draft("RGB", (max(1, im.size[0] // 8), max(1, im.size[1] // 8)))
            im.load()
    except Image.DecompressionBombError as exc:
        raise bomb_error(path, exc) from None
    except OSError as exc:
        what = "truncated or corrupt image" if "truncat" in str(exc).lower() else "cannot decode image"
        raise UserError(f"{path}: {what} ({exc})") from None
    except (SyntaxError, ValueError) as exc:
        raise UserError(f"{path}: cannot decode image ({exc})") from None


def apply_orientation(img: np.ndarray, orientation: int | None) -> np.ndarray:
    """Turn an image as stored into the upright image that EXIF Orientation describes."""
    if orientation in (None, 1):
        return img
    if orientation == 2:
        return cv2.flip(img, 1)
    if orientation == 3:
        return cv2.rotate(img, cv2.ROTATE_180)
    if orientation == 4:
        return cv2.flip(img, 0)
    if orientation == 5:
        return cv2.transpose(img)
    if orientation == 6:
        return cv2.rotate(img, cv2.ROTATE_90_CLOCKWISE)
    if orientation == 7:
        return cv2.rotate(cv2.transpose(img), cv2.ROTATE_180)
    if orientation == 8:
        return cv2.rotate(img, cv2.ROTATE_90_COUNTERCLOCKWISE)
    raise ValueError(f"EXIF orientation must be 1..8, got {orientation}")


def stored_from_upright(img: np.ndarray, orientation: int | None) -> np.ndarray:
    """The inverse of apply_orientation: how a phone stores an upright picture under that tag."""
    inverse = {5: 5, 6: 8, 7: 7, 8: 6}
    return apply_orientation(img, inverse.get(orientation, orientation))


def read_image(path: str | Path, reduce: int = 1, orientation: int | None | str = "exif",
               check: bool = True) -> tuple[np.ndarray, float]:
    """Decode a photo upright as BGR uint8, optionally reduced by 2, 4 or 8.

    Returns (image, scale): decoded px = (photo px + 0.5) * scale - 0.5 for the upright photo.
    `orientation="exif"` reads the tag; pass an int (or None) when it is already known.
    """
    path = Path(path)
    if reduce not in REDUCED_FLAGS:
        raise ValueError(f"reduce must be 1, 2, 4 or 8, got {reduce}")
    if check:
        check_complete(path)
    if orientation == "exif":
        from applepheno.device.capture.exif import read_exif

        orientation = read_exif(path).orientation
    jpeg = is_jpeg(path)
    flags = (REDUCED_FLAGS[reduce] if jpeg else cv2.IMREAD_COLOR) | cv2.IMREAD_IGNORE_ORIENTATION
    img = cv2.imread(str(path), flags)
    if img is None:
        raise UserError(f"{path}: cannot decode image")
    scale = 1.0 / reduce
    if not jpeg and reduce > 1:
        # Given fx, cv2.resize maps with exactly that factor (pixel-centre convention).
        img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    return apply_orientation(img, orientation), scale

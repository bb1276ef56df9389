"""Procedural textures: periodic noise tiles sampled in surface coordinates.

Every tile is made once per process from a fixed seed (so textures cost nothing per scene and the
same scene seed still gives the same bytes); scenes pick offsets, scales and colours with their own seed.
Tiles are periodic (made in the Fourier domain), so sampling with cv2.BORDER_WRAP shows no seams.
"""

from __future__ import annotations

from functools import cache

import cv2
import numpy as np

TEXTURE_SEED = 20220624  # the day the paper's first orchard was photographed
TILE_PX = 1024


def periodic_noise(size: int, beta: float, seed: int, aspect: tuple[float, float] = (1.0, 1.0)) -> np.ndarray:
    """A size x size tile of 1/f^beta noise, zero mean, unit std, float32, periodic in both axes.

    `aspect` stretches the spectrum: (1, 8) makes streaks along x (bark fibres, grass blades).
    """
    rng = np.random.default_rng(seed)
    white = rng.standard_normal((size, size))
    fy = np.fft.fftfreq(size)[:, None] * aspect[0]
    fx = np.fft.rfftfreq(size)[None, :] * aspect[1]
    f = np.sqrt(fx * fx + fy * fy)
    f[0, 0] = 1.0
    spec = np.fft.rfft2(white) / f ** beta
    spec[0, 0] = 0.0
    tile = np.fft.irfft2(spec, s=(size, size))
    tile = (tile - tile.mean()) / (tile.std() + 1e-12)
    return tile.astype(np.float32)


# The held-out look's tiles (variant 1): other noise, and other spectra where a look shows it (coarser,
# longer bark fissures; finer, longer grass blades; rougher fruit and leaf mottling).
VARIANT_SPECS = {
    1: {
        "bark": (1.4, 101, (1.0, 10.0)),
        "bark_fine": (0.6, 102, (1.0, 2.0)),
        "grass": (1.1, 103, (1.0, 1.0)),
        "grass_blades": (0.4, 104, (7.0, 1.0)),
        "soil": (1.1, 105, (1.0, 1.0)),
        "clouds": (2.0, 106, (1.0, 4.0)),
        "speckle": (0.3, 107, (1.0, 1.0)),
        "foliage": (0.8, 108, (1.0, 1.0)),
        "hills": (1.6, 109, (1.0, 1.0)),
    },
    # The random look's tiles (sim/randomise.py draws one of 0, 2, 3, 4 per scene; never the held-out's 1):
    # other noise each, spectra spread either side of the default's, chosen without looking at variant 1.
    2: {
        "bark": (1.0, 201, (1.0, 4.0)),
        "bark_fine": (0.9, 202, (1.0, 1.5)),
        "grass": (0.8, 203, (1.0, 1.0)),
        "grass_blades": (0.6, 204, (3.0, 1.0)),
        "soil": (1.4, 205, (1.0, 1.0)),
        "clouds": (1.4, 206, (1.0, 1.5)),
        "speckle": (0.5, 207, (1.0, 1.0)),
        "foliage": (1.1, 208, (1.0, 1.0)),
        "hills": (1.9, 209, (1.0, 1.0)),
    },
    3: {
        "bark": (1.3, 301, (1.0, 8.0)),
        "bark_fine": (0.7, 302, (1.0, 1.0)),
        "grass": (1.0, 303, (1.0, 1.0)),
        "grass_blades": (0.45, 304, (5.0, 1.0)),
        "soil": (1.2, 305, (1.0, 1.0)),
        "clouds": (1.8, 306, (1.0, 3.0)),
        "speckle": (0.35, 307, (1.0, 1.0)),
        "foliage": (0.9, 308, (1.0, 1.0)),
        "hills": (1.7, 309, (1.0, 1.0)),
    },
    4: {
        "bark": (1.1, 401, (1.0, 3.0)),
        "bark_fine": (1.0, 402, (1.0, 1.0)),
        "grass": (0.95, 403, (1.0, 1.0)),
        "grass_blades": (0.55, 404, (2.5, 1.0)),
        "soil": (1.0, 405, (1.0, 1.0)),
        "clouds": (1.5, 406, (1.0, 2.0)),
        "speckle": (0.45, 407, (1.0, 1.0)),
        "foliage": (1.2, 408, (1.0, 1.0)),
        "hills": (1.8, 409, (1.0, 1.0)),
    },
}


@cache
def tile(name: str, variant: int = 0) -> np.ndarray:
    """Named noise tiles; values roughly in [-3, 3]. `variant` 0 is the default look's, others in VARIANT_SPECS."""
    specs = VARIANT_SPECS[variant] if variant else {
        "bark": (1.2, 1, (1.0, 6.0)),       # fissures run along tile y (the trunk height)
        "bark_fine": (0.8, 2, (1.0, 1.0)),
        "grass": (0.9, 3, (1.0, 1.0)),
        "grass_blades": (0.5, 4, (4.0, 1.0)),
        "soil": (1.3, 5, (1.0, 1.0)),
        "clouds": (1.6, 6, (1.0, 2.5)),
        "speckle": (0.4, 7, (1.0, 1.0)),
        "foliage": (1.0, 8, (1.0, 1.0)),
        "hills": (1.8, 9, (1.0, 1.0)),
    }
    beta, k, aspect = specs[name]
    t = periodic_noise(TILE_PX, beta, TEXTURE_SEED + k, aspect)
    t.setflags(write=False)
    return t


@cache
def stack(names: tuple[str, ...], variant: int = 0) -> np.ndarray:
    """Several tiles as the channels of one (up to 4): one remap samples them all at the same point."""
    t = np.ascontiguousarray(np.stack([tile(n, variant) for n in names], axis=-1))
    t.setflags(write=False)
    return t


def sample(name: str | tuple[str, ...], u: np.ndarray, v: np.ndarray, texel_mm: float,
           variant: int = 0) -> np.ndarray:
    """Sample tile `name` (or a stack of tiles) at surface coordinates u (tile x), v (tile y) in mm.

    The result has u's shape (plus a channel axis for a stack); the tile repeats for any coordinate.
    `variant` picks the look's set of tiles (Style.texture_variant).
    """
    t = stack(name, variant) if isinstance(name, tuple) else tile(name, variant)
    inv = np.float32(1.0 / texel_mm)
    shape = np.shape(u)
    mx = np.multiply(u, inv, dtype=np.float32)
    my = np.multiply(v, inv, dtype=np.float32)
    # Reduce into the tile: cv2.remap's fast path needs in-range coordinates (BORDER_WRAP covers the seam).
    for m in (mx, my):
        q = m * np.float32(1.0 / TILE_PX)
        np.floor(q, out=q)
        q *= np.float32(TILE_PX)
        m -= q
    if mx.ndim == 2 and mx.shape[1] < 32000:
        return cv2.remap(t, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    # Pixel lists: fold into rows of 1024 (cv2 maps must be 2-D and not too wide).
    flat_x, flat_y = mx.ravel(), my.ravel()
    size = flat_x.size
    rows = max(1, -(-size // 1024))
    px = np.zeros(rows * 1024, np.float32)
    py = np.zeros(rows * 1024, np.float32)
    px[:size], py[:size] = flat_x, flat_y
    out = cv2.remap(t, px.reshape(rows, 1024), py.reshape(rows, 1024), cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_WRAP)
    out = out.reshape(rows * 1024, -1)[:size]
    return out.reshape(shape + out.shape[1:]) if isinstance(name, tuple) else out.reshape(shape)

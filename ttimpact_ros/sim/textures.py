"""Surface textures of the simulated world: albedo (reflectance) maps in physical units.

Every texture is an :class:`AlbedoMap`: a 2D array of diffuse reflectances in [0, 1] on a grid
of ``texel_mm`` millimetres, row 0 at the bottom (``v = 0``) so rows grow upwards on a
vertical surface. Textures from photographs come from the images scikit-image ships inside
its wheel (``skimage/data/*.png``; read from the package directory, never downloaded).

The paper's target (3.4, Fig. 5): a photograph of tree bark "converted to monochrome",
"printed at a physical size of 287 mm x 400 mm" and glued around a 90 mm PVC pipe, three
prints stacked with "simple mirroring of the texture" so the edges align. No bark photograph
ships with scikit-image; its ``gravel`` texture (fractal, chunky, about the same grain as bark
at the print scale) stands in for it and is mirrored exactly as the paper mirrored its prints.

The backgrounds were "common fabric", "nearly structureless except ripples and local luminance
changes" (3.4): :func:`fabric_albedo` makes a uniform reflectance with faint vertical folds,
slow blotches and a weave grain, all under 3 % of the mean.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cv2
import numpy as np

__all__ = [
    "AlbedoMap", "PHOTOS", "bark_skin", "fabric_albedo", "mirror_tile", "photo",
    "print_reflectance", "srgb_to_linear", "uniform_albedo",
]

#: Photographs used, all shipped in the scikit-image wheel (no download, no internet).
PHOTOS: tuple[str, ...] = ("gravel", "grass", "brick", "moon", "camera")

#: Reflectance of unprinted areas / full ink on matte paper (typical office laser print):
#: the paper's printed bark skin spans this range.
PRINT_WHITE: float = 0.80
PRINT_BLACK: float = 0.04

#: The paper's tree-skin print (3.4, Fig. 5): width x height in millimetres.
BARK_PRINT_MM: tuple[float, float] = (287.0, 400.0)


@dataclass(frozen=True, eq=False)
class AlbedoMap:
    """Diffuse reflectance on a regular grid.

    Parameters
    ----------
    data : ndarray, shape (rows, cols), float32
        Reflectance in [0, 1]; row 0 at ``v = 0`` (the bottom of a vertical surface), column 0
        at ``u = 0``.
    texel_mm : float
        Grid spacing (mm) along ``u`` (and ``v`` unless ``texel_v_mm`` is given).
    texel_v_mm : float, optional
        Grid spacing along ``v`` (mm) when it differs.

    Notes
    -----
    The renderer stretches a map over its primitive's physical extent, so these spacings
    only document the map's intended scale (and size the light maps' sampling).
    """

    data: np.ndarray
    texel_mm: float
    texel_v_mm: float | None = None

    def __post_init__(self) -> None:
        d = np.array(self.data, dtype=np.float32, order="C")    # own copy, read-only:
        # maps are shared between scenes (cached textures)
        if d.ndim != 2 or min(d.shape) < 1:
            raise ValueError(f"albedo map must be a non-empty 2D array, got shape {d.shape}")
        if not np.all(np.isfinite(d)) or d.min() < 0.0 or d.max() > 1.0:
            raise ValueError("albedo map values must be finite reflectances in [0, 1]")
        if not self.texel_mm > 0 or not (self.texel_v_mm is None or self.texel_v_mm > 0):
            raise ValueError(f"texel sizes must be > 0, got {self.texel_mm}, {self.texel_v_mm}")
        d.setflags(write=False)
        object.__setattr__(self, "data", d)

    @property
    def size_mm(self) -> tuple[float, float]:
        """Extent ``(width_u, height_v)`` in millimetres."""
        tv = self.texel_mm if self.texel_v_mm is None else self.texel_v_mm
        return (self.data.shape[1] * self.texel_mm, self.data.shape[0] * tv)

    def mean(self) -> float:
        return float(self.data.mean())


def srgb_to_linear(g: np.ndarray) -> np.ndarray:
    """Decode 8-bit-style sRGB values in [0, 1] to linear values (IEC 61966-2-1).

    Photographs store gamma-encoded grey levels; a printer lays ink so that printed
    reflectance follows the decoded (linear) value, which is what a linear camera then sees.
    """
    g = np.asarray(g, dtype=np.float64)
    return np.where(g <= 0.04045, g / 12.92, ((g + 0.055) / 1.055) ** 2.4)


def print_reflectance(grey: np.ndarray, *, white: float = PRINT_WHITE,
                      black: float = PRINT_BLACK) -> np.ndarray:
    """Reflectance of a grey image printed on paper: linearised grey mapped to [black, white]."""
    return black + (white - black) * srgb_to_linear(grey)


def _skimage_data_dir() -> Path:
    import skimage  # lazy: start-up time (scikit-image's data module)

    return Path(skimage.__file__).resolve().parent / "data"


@lru_cache(maxsize=8)
def photo(name: str) -> np.ndarray:
    """A scikit-image bundled photograph as grey float32 in [0, 1] (still sRGB-encoded).

    Parameters
    ----------
    name : str
        One of :data:`PHOTOS`.

    Raises
    ------
    ValueError
        Unknown name. ``OSError`` if the file is missing from the installed wheel.
    """
    if name not in PHOTOS:
        raise ValueError(f"unknown photograph {name!r}; available: {', '.join(PHOTOS)}")
    path = _skimage_data_dir() / f"{name}.png"
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise OSError(f"cannot read scikit-image's bundled image {path}")
    if img.ndim == 3:  # BT.601 luma, the paper's eq. (13) (OpenCV loads BGR)
        img = img[..., 2] * 0.2989 + img[..., 1] * 0.5870 + img[..., 0] * 0.1140
    out = (np.asarray(img, dtype=np.float32) / 255.0)
    out.setflags(write=False)
    return out


def mirror_tile(img: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Tile ``img`` to ``shape`` with every other copy mirrored, so all seams are continuous.

    This is the paper's "simple mirroring of the texture" that aligned the edges of the
    stacked bark prints (3.4); it applies along both axes.
    """
    rows, cols = int(shape[0]), int(shape[1])
    h, w = img.shape
    ri = np.arange(rows) % (2 * h)
    ri = np.where(ri < h, ri, 2 * h - 1 - ri)
    ci = np.arange(cols) % (2 * w)
    ci = np.where(ci < w, ci, 2 * w - 1 - ci)
    return img[np.ix_(ri, ci)]


def _resample_to_print(img: np.ndarray, print_mm: tuple[float, float],
                       texel_mm: float) -> np.ndarray:
    """Resample one photograph to a print of ``print_mm`` (width, height) at ``texel_mm``."""
    cols = max(1, round(print_mm[0] / texel_mm))
    rows = max(1, round(print_mm[1] / texel_mm))
    # INTER_AREA when shrinking (averages, no aliasing), cubic when enlarging.
    interp = cv2.INTER_AREA if cols < img.shape[1] else cv2.INTER_CUBIC
    out = cv2.resize(np.asarray(img, np.float32), (cols, rows), interpolation=interp)
    return np.clip(out, 0.0, 1.0)


@lru_cache(maxsize=32)
def bark_skin(*, circumference_mm: float = 90.0 * np.pi, height_mm: float = 1200.0,
              texel_mm: float = 0.5, photo_name: str = "gravel",
              print_mm: tuple[float, float] = BARK_PRINT_MM) -> AlbedoMap:
    """The paper's tree skin wrapped around its pipe (3.4, Fig. 5).

    A grey photograph printed at ``print_mm`` (287 x 400 mm), stacked vertically with mirroring
    to ``height_mm``. Around the pipe only ``circumference_mm`` of the 287 mm print width shows
    (the rest overlaps under the glued seam), so the map is ``circumference_mm`` wide and its
    ``u`` seam is a real discontinuity, as on the real target. Row 0 is the floor end.

    Parameters
    ----------
    circumference_mm : float
        Pipe circumference (mm); 90 mm pipe -> 282.7 mm.
    height_mm : float
        Pipe length (mm), 1200 in the paper.
    texel_mm : float
        Grid spacing of the map (mm).
    photo_name : str
        Bundled photograph to print (:data:`PHOTOS`).
    print_mm : (float, float)
        Printed size (width, height) of one skin in mm.
    """
    one = _resample_to_print(photo(photo_name), print_mm, texel_mm)[::-1]  # row 0 = bottom
    cols = max(1, round(circumference_mm / texel_mm))
    rows = max(1, round(height_mm / texel_mm))
    if cols > one.shape[1]:  # a pipe wider than the print: mirror around as well
        grey = mirror_tile(one, (rows, cols))
    else:
        grey = mirror_tile(one[:, :cols], (rows, cols))
    # Spacing adjusted so the map closes exactly around the circumference and spans the height.
    return AlbedoMap(print_reflectance(grey).astype(np.float32), circumference_mm / cols,
                     height_mm / rows)


@lru_cache(maxsize=32)
def photo_albedo(photo_name: str, *, size_mm: tuple[float, float], tile_mm: tuple[float, float],
                 texel_mm: float, reflectance: tuple[float, float] = (0.05, 0.6),
                 offset_px: tuple[int, int] = (0, 0)) -> AlbedoMap:
    """A photograph mirror-tiled over a surface (walls, floor, posters).

    Parameters
    ----------
    photo_name : str
        Bundled photograph (:data:`PHOTOS`).
    size_mm : (float, float)
        Surface extent (width, height) in mm.
    tile_mm : (float, float)
        Physical size of one copy of the photograph (width, height) in mm.
    texel_mm : float
        Grid spacing (mm).
    reflectance : (float, float)
        Reflectance of black and of white in the photograph (after sRGB decoding).
    offset_px : (int, int)
        Shift of the tiling (rows, cols) in texels, so that walls sharing a photograph differ.
    """
    one = _resample_to_print(photo(photo_name), tile_mm, texel_mm)[::-1]
    rows = max(1, round(size_mm[1] / texel_mm))
    cols = max(1, round(size_mm[0] / texel_mm))
    big = mirror_tile(one, (rows + offset_px[0], cols + offset_px[1]))[offset_px[0]:,
                                                                       offset_px[1]:]
    lo, hi = reflectance
    return AlbedoMap((lo + (hi - lo) * srgb_to_linear(big)).astype(np.float32), texel_mm)


def uniform_albedo(reflectance: float, *, size_mm: tuple[float, float],
                   texel_mm: float) -> AlbedoMap:
    """A structureless surface of one reflectance (used by tests to measure geometry)."""
    rows = max(1, round(size_mm[1] / texel_mm))
    cols = max(1, round(size_mm[0] / texel_mm))
    return AlbedoMap(np.full((rows, cols), reflectance, np.float32), texel_mm)


def fabric_albedo(reflectance: float, rng: np.random.Generator, *,
                  size_mm: tuple[float, float] = (3000.0, 2000.0), texel_mm: float = 4.0,
                  fold_depth: float = 0.02, blotch_depth: float = 0.015,
                  grain_depth: float = 0.005) -> AlbedoMap:
    """A hanging fabric: ``reflectance`` times ``1 + ripples`` (paper 3.4, Table 2).

    Three components, all relative to the mean and deterministic for a given ``rng``:

    * folds -- a hanging cloth drapes in vertical folds: a sum of six vertical sinusoids with
      random wavelengths (80-400 mm) and phases, slowly varying in strength with height,
      peak amplitude about ``fold_depth``;
    * blotches -- "local luminance changes": smooth 2D noise (150 mm correlation length),
      standard deviation ``blotch_depth``;
    * grain -- the weave: white noise per texel, standard deviation ``grain_depth`` (it
      averages out within one 2 deg pixel; it stops the surface being perfectly flat).

    Parameters
    ----------
    reflectance : float
        Mean diffuse reflectance in [0, 1].
    rng : numpy.random.Generator
        Source of the random folds and noise.
    size_mm : (float, float)
        Width and height of the fabric (mm).
    texel_mm : float
        Grid spacing (mm).
    """
    if not 0.0 <= reflectance <= 1.0:
        raise ValueError(f"fabric reflectance {reflectance} must be in [0, 1]")
    rows = max(1, round(size_mm[1] / texel_mm))
    cols = max(1, round(size_mm[0] / texel_mm))
    x = (np.arange(cols) + 0.5) * texel_mm
    z = (np.arange(rows) + 0.5) * texel_mm
    folds = np.zeros((rows, cols))
    n_folds = 6
    for _ in range(n_folds):
        lam = rng.uniform(80.0, 400.0)
        phase = rng.uniform(0.0, 2.0 * np.pi)
        zlam = rng.uniform(600.0, 2500.0)
        zphase = rng.uniform(0.0, 2.0 * np.pi)
        strength = 0.6 + 0.4 * np.sin(2.0 * np.pi * z / zlam + zphase)
        folds += strength[:, None] * np.sin(2.0 * np.pi * x / lam + phase)[None, :]
    folds *= fold_depth / n_folds * 2.0
    sigma_px = 150.0 / texel_mm
    blot = cv2.GaussianBlur(rng.standard_normal((rows, cols)).astype(np.float32), (0, 0),
                            sigma_px, borderType=cv2.BORDER_REFLECT)
    std = float(blot.std())
    blot = blot / std * blotch_depth if std > 0 else blot
    grain = rng.standard_normal((rows, cols)) * grain_depth
    data = reflectance * (1.0 + folds + blot + grain)
    return AlbedoMap(np.clip(data, 0.0, 1.0).astype(np.float32), texel_mm)

"""Synthetic panoramic stimuli for tests, the demo and the benchmark (pure numpy).

A texture drifts horizontally around the panorama at a constant speed by exact Fourier
(sub-pixel) shifts of a horizontally periodic image, so the only thing that changes between
frames is the image motion -- the controlled stimulus the contrast-invariance claim is tested
with. Intensities are ``mean * (1 + contrast * t)`` with ``t`` the texture scaled to
``max |t| = 1``, so ``contrast`` is the Michelson contrast of the texture's extremes.
"""
from __future__ import annotations

from typing import Iterator

import numpy as np

from .geometry import N_COLS, N_ROWS


def periodic_texture(image: np.ndarray, shape: tuple[int, int] = (N_ROWS, N_COLS)) -> np.ndarray:
    """Grey image -> zero-mean, ``max|t| = 1`` texture of ``shape`` that tiles horizontally.

    The image is mirrored left-right onto itself (like the paper's mirrored bark print) so the
    panorama's 360 deg seam is continuous, then box-averaged to ``shape``.
    """
    img = np.asarray(image, dtype=np.float64)
    if img.ndim == 3:
        img = img.mean(axis=2)
    img = np.concatenate([img, img[:, ::-1]], axis=1)
    rows, cols = shape
    r_idx = (np.arange(img.shape[0]) * rows) // img.shape[0]
    c_idx = (np.arange(img.shape[1]) * cols) // img.shape[1]
    sums = np.zeros(shape)
    np.add.at(sums, (r_idx[:, None], c_idx[None, :]), img)
    counts = np.zeros(shape)
    np.add.at(counts, (r_idx[:, None], c_idx[None, :]), 1.0)
    t = sums / counts
    t -= t.mean()
    peak = np.abs(t).max()
    if peak == 0:
        raise ValueError("texture image is uniform")
    return t / peak


def grating(shape: tuple[int, int] = (N_ROWS, N_COLS), cycles: int = 12) -> np.ndarray:
    """Vertical sine grating with an integer number of cycles around the panorama."""
    cols = np.arange(shape[1])
    row = np.sin(2 * np.pi * cycles * cols / shape[1])
    return np.broadcast_to(row, shape).copy()


def drift(texture: np.ndarray, speed_px_per_frame: float, n_frames: int, *,
          contrast: float = 0.5, mean: float = 0.5, start: float = 0.0) -> Iterator[np.ndarray]:
    """Yield ``n_frames`` float32 frames of ``texture`` shifted by ``speed`` px per frame.

    Positive speed moves the pattern towards increasing column index. Frames are clipped to
    [0, 1] (they only clip when ``mean * (1 + contrast) > 1``).
    """
    if not (0.0 <= contrast and 0.0 <= mean <= 1.0):
        raise ValueError(f"need contrast >= 0 and mean in [0, 1], got {contrast}, {mean}")
    spectrum = np.fft.rfft(np.asarray(texture, dtype=np.float64), axis=-1)
    n_cols = texture.shape[-1]
    k = np.arange(spectrum.shape[-1])
    for i in range(n_frames):
        shift = start + speed_px_per_frame * i
        phase = np.exp(-2j * np.pi * k * shift / n_cols)
        t = np.fft.irfft(spectrum * phase, n=n_cols, axis=-1)
        yield np.clip(mean * (1.0 + contrast * t), 0.0, 1.0).astype(np.float32)


def natural_texture(name: str = "gravel", shape: tuple[int, int] = (N_ROWS, N_COLS)) -> np.ndarray:
    """A periodic texture from one of scikit-image's bundled photographs (``gravel``,
    ``grass``, ``brick``, ...). Imports scikit-image lazily: it is optional for the core."""
    import skimage.data  # lazy: optional dependency (the core itself needs only numpy/OpenCV)

    loader = getattr(skimage.data, name, None)
    if loader is None:
        raise ValueError(f"scikit-image has no bundled image named {name!r}")
    return periodic_texture(loader(), shape)

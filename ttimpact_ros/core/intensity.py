"""Native pixel values -> linear [0, 1] intensities: the one scaling rule of the project.

The pipeline consumes linear float32 intensities in [0, 1]. Cameras, recordings, bags and the
simulator deliver native pixels: ``uint16`` holding ``bit_depth`` significant bits (the
project's sensor: 12-bit values 0..4095 in 16-bit containers, paper 3.1), ``uint8``, or
``float32`` that is already in [0, 1]. The mapping is linear::

    x = (raw - black_level) * scale,    scale = 1 / (2**bit_depth - 1 - black_level)

applied in float32 as ``float32(raw) * float32(scale)``: :func:`intensity_scale` returns the
factor (a Python float), and every consumer multiplies by ``np.float32(scale)`` in float32 --
:func:`to_float01`, the optics front end (``Unwrapper(..., scale=)``), the processor node and
the offline evaluation. Calibrations are fitted offline on ``uint16 * float32(1 / 4095)`` and
apply to the live node exactly because both compute that same float32 product; keep the
factor rounded to float32 *before* the multiplication (a float64 product rounded afterwards
differs in the last bit for some values).

**No clip by default.** Values beyond ``bit_depth`` (e.g. 16-bit data read as 12-bit) are
invalid data: they map above 1 and stay visible, so a wrong bit depth is noticed (the
processor counts and reports them before it clips). ``clip=True`` is for a sensor model
whose output is known to be in range (the simulator's ``to_linear``), where the clip only
removes the black-level undershoot.

Encoding names are the ROS ones (``mono8``, ``mono16``, ``32FC1``); this module is pure
numpy (core is the lowest layer, so optics, sim, io and processing can all use it).
"""
from __future__ import annotations

from typing import Union

import numpy as np

__all__ = ["DEFAULT_MONO16_BITS", "ENCODING_DTYPES", "default_bit_depth", "intensity_scale",
           "pixel_dtype", "to_float01"]

#: Significant bits assumed for mono16 data that does not say (ROS images, raw dumps): the
#: project's sensor packs 12-bit pixels in 16-bit containers (paper 3.1).
DEFAULT_MONO16_BITS: int = 12

#: Pixel encoding (ROS name) -> numpy dtype (native byte order).
ENCODING_DTYPES: dict[str, np.dtype] = {
    "mono8": np.dtype(np.uint8),
    "mono16": np.dtype(np.uint16),
    "32FC1": np.dtype(np.float32),
}

DTypeLike = Union[str, np.dtype, type]


def pixel_dtype(encoding_or_dtype: DTypeLike) -> np.dtype:
    """numpy dtype of an encoding name (``"mono16"``) or of anything ``np.dtype`` accepts."""
    if isinstance(encoding_or_dtype, str) and encoding_or_dtype in ENCODING_DTYPES:
        return ENCODING_DTYPES[encoding_or_dtype]
    return np.dtype(encoding_or_dtype)


def default_bit_depth(encoding_or_dtype: DTypeLike, *,
                      mono16_bits: int = DEFAULT_MONO16_BITS) -> int:
    """Significant bits of data that does not say: ``mono16_bits`` for 16-bit containers
    (default 12), the container width for other integers (8 for mono8), 32 for float."""
    dt = pixel_dtype(encoding_or_dtype)
    if dt.kind == "f":
        return 32
    return int(mono16_bits) if dt.itemsize == 2 else dt.itemsize * 8


def intensity_scale(encoding_or_dtype: DTypeLike, bit_depth: int | None = None, *,
                    mono16_bits: int = DEFAULT_MONO16_BITS, black_level: int = 0) -> float:
    """Factor from native pixel values to linear [0, 1] intensities.

    Parameters
    ----------
    encoding_or_dtype : str, numpy dtype or type
        ``"mono8"``, ``"mono16"``, ``"32FC1"``, or an unsigned integer / float dtype (any
        byte order).
    bit_depth : int, optional
        Significant bits of the data. Default :func:`default_bit_depth`: ``mono16_bits`` for
        16-bit containers, 8 for uint8.
    mono16_bits : int
        Bits assumed for 16-bit data when ``bit_depth`` is not given (ROS images do not
        carry it; the processor's ``mono16_bits`` parameter).
    black_level : int
        Sensor offset (DN) subtracted before scaling; full scale is then
        ``2**bit_depth - 1 - black_level``.

    Returns
    -------
    float
        ``1 / (2**bit_depth - 1 - black_level)`` for integers (1/4095 for 12 bits, 1/255 for
        mono8), 1.0 for floats. Apply it as ``np.float32(scale)`` in a float32 product (module
        docstring).

    Raises
    ------
    ValueError
        Signed integer dtype, a bit depth that does not fit the container, or a black level
        outside ``[0, 2**bit_depth - 1)``.
    """
    dt = pixel_dtype(encoding_or_dtype)
    if dt.kind == "f":
        if black_level:
            raise ValueError(f"black_level {black_level} applies to integer data, not {dt}")
        return 1.0
    if dt.kind != "u":
        raise ValueError(f"no intensity scale for dtype {dt}")
    bits = bit_depth if bit_depth is not None else default_bit_depth(dt, mono16_bits=mono16_bits)
    if not 1 <= int(bits) <= dt.itemsize * 8:
        raise ValueError(f"bit_depth {bits} does not fit dtype {dt}")
    full = (1 << int(bits)) - 1
    if not 0 <= int(black_level) < full:
        raise ValueError(f"black_level {black_level} must be in [0, {full})")
    return 1.0 / float(full - int(black_level))


def to_float01(frame: np.ndarray, bit_depth: int | None = None, *, clip: bool = False,
               black_level: int = 0, mono16_bits: int = DEFAULT_MONO16_BITS,
               out: np.ndarray | None = None) -> np.ndarray:
    """Native frame -> linear float32 intensities (nominally [0, 1]).

    Parameters
    ----------
    frame : ndarray
        uint8 / uint16 (any byte order) or float pixels, any shape.
    bit_depth, mono16_bits, black_level :
        As for :func:`intensity_scale` (12-bit data in 16-bit containers is divided by 4095,
        uint8 by 255).
    clip : bool
        Clip the result to [0, 1]. Off by default: values beyond ``bit_depth`` are invalid
        data and stay > 1 rather than being hidden (module docstring).
    out : ndarray, optional
        float32 buffer of the frame's shape.

    Returns
    -------
    ndarray, float32
        ``float32(frame - black_level) * float32(scale)``. A float32 frame without ``out``
        or ``clip`` is returned as is (no copy).
    """
    frame = np.asarray(frame)
    if frame.dtype == np.float32 and out is None and not clip and not black_level:
        return frame
    scale = np.float32(intensity_scale(frame.dtype, bit_depth, mono16_bits=mono16_bits,
                                       black_level=black_level))
    if black_level:
        # Subtract in float32 (exact for integers below 2**24), then scale: the sensor
        # model's order of operations.
        res = np.subtract(frame, black_level, out=out, dtype=np.float32, casting="unsafe")
        res *= scale
    else:
        res = np.multiply(frame, scale, out=out, dtype=np.float32, casting="unsafe")
    if clip:
        np.clip(res, 0.0, 1.0, out=res)
    return res

"""sensor_msgs/Image <-> numpy, in pure numpy (no rclpy, no cv_bridge).

Duck-typed on the message fields (``height``, ``width``, ``encoding``, ``is_bigendian``,
``step``, ``data``), so the same code serves rosbags messages (``data`` a numpy uint8 array)
and rclpy messages (``data`` an ``array.array('B')``, bytes or a list).

Supported encodings: ``mono8`` (uint8), ``mono16`` (uint16) and ``32FC1`` (float32). Any other
encoding raises :class:`UnsupportedEncoding` naming it (and the topic, when given): no alias
is guessed (image_pipeline's rule). ``step`` (row padding) and ``is_bigendian`` are honoured.
"""
from __future__ import annotations

import array
import sys
from typing import Any

import numpy as np

# encoding -> numpy dtype (native byte order): one table, shared with the intensity scaling.
from ttimpact_ros.core.intensity import ENCODING_DTYPES

#: numpy dtype -> encoding, for arrays written without an explicit encoding.
DTYPE_ENCODINGS: dict[np.dtype, str] = {v: k for k, v in ENCODING_DTYPES.items()}

_LITTLE = sys.byteorder == "little"


class UnsupportedEncoding(ValueError):
    """The image encoding is none of mono8, mono16, 32FC1."""

    def __init__(self, encoding: str, topic: str | None = None) -> None:
        self.encoding = encoding
        self.topic = topic
        where = f"topic '{topic}' has " if topic else ""
        super().__init__(f"{where}unsupported image encoding '{encoding}' "
                         f"(supported: {', '.join(ENCODING_DTYPES)})")


def encoding_dtype(encoding: str, topic: str | None = None) -> np.dtype:
    """numpy dtype of a supported encoding; :class:`UnsupportedEncoding` otherwise."""
    try:
        return ENCODING_DTYPES[encoding]
    except (KeyError, TypeError):
        raise UnsupportedEncoding(str(encoding), topic) from None


def _as_bytes_array(data: Any) -> np.ndarray:
    """A 1-D uint8 view (no copy where the buffer protocol allows) of a message's data."""
    if isinstance(data, np.ndarray):
        return data.reshape(-1).view(np.uint8) if data.dtype.itemsize == 1 else \
            np.frombuffer(data.tobytes(), np.uint8)
    if isinstance(data, (bytes, bytearray, memoryview, array.array)):
        return np.frombuffer(data, dtype=np.uint8)
    return np.asarray(data, dtype=np.uint8).reshape(-1)


def image_to_array(msg: Any, *, topic: str | None = None, copy: bool = False) -> np.ndarray:
    """Pixels of a sensor_msgs/Image as a 2-D numpy array in the encoding's native dtype.

    Parameters
    ----------
    msg : sensor_msgs/Image-like
        Anything with ``height``, ``width``, ``encoding``, ``is_bigendian``, ``step`` and
        ``data``.
    topic : str, optional
        Named in error messages.
    copy : bool
        Always return a fresh, writable, C-contiguous array. Otherwise the result may be a
        read-only view of the message's buffer (no padding, native byte order).

    Returns
    -------
    ndarray, shape (height, width)
        uint8 (mono8), uint16 (mono16) or float32 (32FC1), native byte order.

    Raises
    ------
    UnsupportedEncoding
        Encoding other than mono8 / mono16 / 32FC1.
    ValueError
        ``step`` smaller than a row, or ``data`` too short for ``height`` rows.
    """
    where = f"topic '{topic}': " if topic else ""
    dtype = encoding_dtype(msg.encoding, topic)
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h < 0 or w < 0:
        raise ValueError(f"{where}image has negative size {w} x {h}")
    row_bytes = w * dtype.itemsize
    if step < row_bytes:
        raise ValueError(f"{where}image step {step} is smaller than one row of {w} "
                         f"{msg.encoding} pixels ({row_bytes} bytes)")
    buf = _as_bytes_array(msg.data)
    need = (h - 1) * step + row_bytes if h > 0 else 0
    if buf.size < need:
        raise ValueError(f"{where}image data holds {buf.size} bytes, {w} x {h} "
                         f"{msg.encoding} with step {step} needs {need}")
    if h == 0 or w == 0:
        return np.zeros((h, w), dtype)
    big = bool(msg.is_bigendian)
    wire = dtype.newbyteorder(">" if big else "<") if dtype.itemsize > 1 else dtype
    if step % dtype.itemsize == 0 and buf.size >= h * step:
        # Zero-copy: rows of `step` bytes, the first `w` pixels of each.
        rows = buf[:h * step].view(wire).reshape(h, step // dtype.itemsize)
        img = rows[:, :w]
    else:
        # Odd step (not a multiple of the pixel size) or a short last row: copy row by row
        # into place -- rare, so clarity over speed.
        img = np.empty((h, w), wire)
        flat = img.view(np.uint8).reshape(h, row_bytes)
        for r in range(h):
            flat[r] = buf[r * step:r * step + row_bytes]
    if img.dtype != dtype:            # wire byte order differs from native
        return img.astype(dtype)
    if copy:
        return img.copy()
    return np.ascontiguousarray(img)   # copies only when rows were padded


def array_to_image_fields(arr: np.ndarray, encoding: str | None = None, *,
                          data_type: str = "numpy") -> dict[str, Any]:
    """Fields of a sensor_msgs/Image holding ``arr`` (little-endian, unpadded rows).

    Parameters
    ----------
    arr : ndarray, shape (height, width)
        uint8, uint16 or float32 pixels.
    encoding : str, optional
        ``mono8``, ``mono16`` or ``32FC1``; inferred from the dtype when omitted. It must
        match the dtype: no silent conversion.
    data_type : {"numpy", "array", "bytes"}
        Type of ``data``: a 1-D uint8 numpy array (rosbags messages), an
        ``array.array('B')`` (fast to assign to rclpy messages) or ``bytes``.

    Returns
    -------
    dict
        ``height``, ``width``, ``encoding``, ``is_bigendian`` (False), ``step``, ``data``.
        The header is the caller's (stamp and frame_id).
    """
    arr = np.asarray(arr)
    if arr.ndim != 2:
        raise ValueError(f"image array must be 2-D (single channel), got shape {arr.shape}")
    if encoding is None:
        enc = DTYPE_ENCODINGS.get(arr.dtype.newbyteorder("="))
        if enc is None:
            raise ValueError(f"no image encoding for dtype {arr.dtype} (use uint8, uint16 or "
                             f"float32)")
        encoding = enc
    dtype = encoding_dtype(encoding)
    if arr.dtype.newbyteorder("=") != dtype:
        raise ValueError(f"array dtype {arr.dtype} does not match encoding '{encoding}' "
                         f"({dtype}); convert explicitly")
    le = np.ascontiguousarray(arr, dtype=dtype.newbyteorder("<"))
    raw = le.reshape(-1).view(np.uint8)
    if data_type == "numpy":
        # Never alias the caller's array: it is often a reused frame buffer.
        data: Any = raw.copy() if np.shares_memory(le, arr) else raw
    elif data_type == "array":
        data = array.array("B", raw.tobytes())
    elif data_type == "bytes":
        data = raw.tobytes()
    else:
        raise ValueError(f"data_type={data_type!r} is not one of numpy, array, bytes")
    h, w = arr.shape
    return {"height": int(h), "width": int(w), "encoding": encoding, "is_bigendian": False,
            "step": int(w * dtype.itemsize), "data": data}

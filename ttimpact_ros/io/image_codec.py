"""sensor_msgs/Image and CompressedImage -> numpy, and numpy -> Image fields (no rclpy, no
cv_bridge).

Duck-typed on the message fields (``height``, ``width``, ``encoding``, ``is_bigendian``,
``step``, ``data``; ``format`` and ``data`` of a CompressedImage), so the same code serves
rosbags messages (``data`` a numpy uint8 array) and rclpy messages (``data`` an
``array.array('B')``, bytes or a list).

:func:`image_to_array` reads the native encodings ``mono8`` (uint8), ``mono16`` (uint16) and
``32FC1`` (float32) as they are. :func:`image_to_luminance` also reads the colour, YUV and
Bayer encodings of ``sensor_msgs/image_encodings`` (:data:`LUMINANCE_ENCODINGS`) and converts
them with OpenCV to one luminance channel in the container's depth: uint8 for the 8-bit
encodings, uint16 for the 16-bit ones, so that the one intensity rule
(:mod:`ttimpact_ros.core.intensity`: uint8 / 255, uint16 / (2**mono16_bits - 1)) applies to
every input unchanged. :func:`compressed_to_luminance` decodes image_transport's
``compressed`` payloads (JPEG, PNG) the same way.

Luma weights: ITU-R BT.601, Y = 0.299 R + 0.587 G + 0.114 B, applied to the values as they
arrive (gamma-encoded, as mono8 from a camera is). They are what ``cv2.cvtColor`` (and so
cv_bridge and image_proc's ``image_mono``) computes for RGB and for Bayer mosaics, and the
luma that a UVC camera's YUV 4:2:2 stream carries in its Y samples: a camera gives the same
luminance whichever of these encodings it is set to, and the same as image_proc would
publish.

Any other encoding raises :class:`UnsupportedEncoding` naming it (and the topic, when
given): no alias is guessed (image_pipeline's rule; ``8UC3`` has no channel order, so it is
not read as ``bgr8``). ``step`` (row padding) and ``is_bigendian`` are honoured.
"""
from __future__ import annotations

import array
import sys
from typing import Any, Iterable

import cv2
import numpy as np

# encoding -> numpy dtype (native byte order): one table, shared with the intensity scaling.
from ttimpact_ros.core.intensity import ENCODING_DTYPES

#: numpy dtype -> encoding, for arrays written without an explicit encoding.
DTYPE_ENCODINGS: dict[np.dtype, str] = {v: k for k, v in ENCODING_DTYPES.items()}

_LITTLE = sys.byteorder == "little"
_U8, _U16 = np.dtype(np.uint8), np.dtype(np.uint16)


def _colour_encodings() -> dict[str, tuple[np.dtype, int, int]]:
    """encoding -> (container dtype, values per pixel, ``cv2.cvtColor`` code to gray)."""
    table: dict[str, tuple[np.dtype, int, int]] = {}
    for bits, dtype in ((8, _U8), (16, _U16)):
        for order, code3, code4 in (("rgb", cv2.COLOR_RGB2GRAY, cv2.COLOR_RGBA2GRAY),
                                    ("bgr", cv2.COLOR_BGR2GRAY, cv2.COLOR_BGRA2GRAY)):
            table[f"{order}{bits}"] = (dtype, 3, code3)
            table[f"{order}a{bits}"] = (dtype, 4, code4)
        # OpenCV names a mosaic by the second and third pixels of its second row, ROS by the
        # first 2 x 2 block: ROS' RGGB is OpenCV's BG (cv_bridge's table; tested).
        for ros, cv in (("rggb", cv2.COLOR_BayerBG2GRAY), ("bggr", cv2.COLOR_BayerRG2GRAY),
                        ("gbrg", cv2.COLOR_BayerGR2GRAY), ("grbg", cv2.COLOR_BayerGB2GRAY)):
            table[f"bayer_{ros}{bits}"] = (dtype, 1, cv)
    # YUV 4:2:2, 8 bit: "uyvy" / "yuyv" and their older names "yuv422" / "yuv422_yuy2"
    for name in ("uyvy", "yuv422"):
        table[name] = (_U8, 2, cv2.COLOR_YUV2GRAY_UYVY)
    for name in ("yuyv", "yuv422_yuy2"):
        table[name] = (_U8, 2, cv2.COLOR_YUV2GRAY_YUY2)
    return table


#: Colour, YUV 4:2:2 and Bayer encodings :func:`image_to_luminance` converts.
COLOUR_ENCODINGS: dict[str, tuple[np.dtype, int, int]] = _colour_encodings()

#: Every encoding :func:`image_to_luminance` reads (the native ones first).
LUMINANCE_ENCODINGS: tuple[str, ...] = (*ENCODING_DTYPES, *COLOUR_ENCODINGS)

#: Codecs of image_transport's ``compressed`` transport that :func:`compressed_to_luminance`
#: decodes.
COMPRESSED_CODECS: tuple[str, ...] = ("jpeg", "png")

#: ``cv2.imdecode`` flags per codec, without EXIF rotation. A JPEG is decoded straight to
#: its Y plane, the BT.601 luma its encoder computed: no chroma to upsample (a textured
#: 1936 x 1216 frame: 29 ms against 45 ms to decode colour and convert, both 1.13 counts
#: RMS from the original's luma). A PNG is decoded as it is (depth kept) and its colour
#: converted by ``cv2.cvtColor`` as raw bgr8 / bgr16 is (libpng's own gray conversion
#: rounds differently).
_DECODE_FLAGS = {"jpeg": cv2.IMREAD_GRAYSCALE | cv2.IMREAD_IGNORE_ORIENTATION,
                 "png": cv2.IMREAD_UNCHANGED}

_MAGIC = {"jpeg": b"\xff\xd8\xff", "png": b"\x89PNG\r\n\x1a\n"}


class UnsupportedEncoding(ValueError):
    """The image encoding (or compressed format) is not one the reader accepts."""

    def __init__(self, encoding: str, topic: str | None = None,
                 supported: Iterable[str] = tuple(ENCODING_DTYPES)) -> None:
        self.encoding = encoding
        self.topic = topic
        where = f"topic '{topic}' has " if topic else ""
        super().__init__(f"{where}unsupported image encoding '{encoding}' "
                         f"(supported: {', '.join(supported)})")


class CorruptImage(ValueError):
    """A compressed payload that does not decode."""


def encoding_dtype(encoding: str, topic: str | None = None) -> np.dtype:
    """numpy dtype of a native encoding; :class:`UnsupportedEncoding` otherwise."""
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
    dtype = encoding_dtype(msg.encoding, topic)
    img = _read_rows(msg, dtype, int(msg.width), topic)
    return img.copy() if copy else img


def image_to_luminance(msg: Any, *, topic: str | None = None) -> np.ndarray:
    """One luminance channel of a sensor_msgs/Image in any of :data:`LUMINANCE_ENCODINGS`.

    Parameters
    ----------
    msg : sensor_msgs/Image-like
        As for :func:`image_to_array`.
    topic : str, optional
        Named in error messages.

    Returns
    -------
    ndarray, shape (height, width)
        The native encodings as :func:`image_to_array` reads them (possibly a read-only
        view); the others converted by ``cv2.cvtColor`` with BT.601 weights (module
        docstring) into uint8 (8-bit encodings) or uint16 (``*16``), a new array. The
        alpha channel is ignored; Bayer mosaics are interpolated (OpenCV's bilinear
        demosaicing) before the weights apply.

    Raises
    ------
    UnsupportedEncoding
        An encoding not in :data:`LUMINANCE_ENCODINGS`.
    ValueError
        ``step`` smaller than a row, ``data`` too short, an odd width for YUV 4:2:2 (two
        pixels share one U and V) or a Bayer mosaic under 2 x 2 pixels.
    """
    encoding = msg.encoding
    if encoding in ENCODING_DTYPES:
        return image_to_array(msg, topic=topic)
    try:
        dtype, channels, code = COLOUR_ENCODINGS[encoding]
    except (KeyError, TypeError):
        raise UnsupportedEncoding(str(encoding), topic, LUMINANCE_ENCODINGS) from None
    where = f"topic '{topic}': " if topic else ""
    h, w = int(msg.height), int(msg.width)
    if channels == 2 and w % 2:
        raise ValueError(f"{where}{encoding} image width {w} is odd (YUV 4:2:2 pixels come "
                         "in pairs)")
    if channels == 1 and h * w and (h < 2 or w < 2):
        raise ValueError(f"{where}{encoding} mosaic {w} x {h} is smaller than one 2 x 2 "
                         "Bayer block")
    rows = _read_rows(msg, dtype, w * channels, topic)
    if rows.size == 0:
        return np.zeros((h, w), dtype)
    pixels = rows.reshape(h, w, channels) if channels > 1 else rows
    return cv2.cvtColor(np.ascontiguousarray(pixels), code)


def compressed_codec(fmt: str) -> str:
    """The codec a CompressedImage ``format`` names: ``jpeg``, ``png``, another one, or ''.

    image_transport's ``compressed`` plugin writes ``"<encoding>; <codec> compressed
    <target>"`` (``"bgr8; jpeg compressed bgr8"``, ``"mono16; png compressed mono16"``), older
    publishers only ``"jpeg"``; ``compressedDepth`` (``"16UC1; compressedDepth png"``) is a
    transport of its own and is returned as such.
    """
    words = fmt.replace(";", " ").lower().split()
    if "compresseddepth" in words:
        return "compressedDepth"
    for i, word in enumerate(words):
        if word in ("jpeg", "jpg"):
            return "jpeg"
        if word == "png" or (0 < i < len(words) - 1 and words[i + 1] == "compressed"):
            return word   # the word before "compressed", after the source encoding
    return ""


def compressed_to_luminance(msg: Any, *, topic: str | None = None) -> np.ndarray:
    """One luminance channel of a sensor_msgs/CompressedImage (JPEG or PNG).

    Parameters
    ----------
    msg : sensor_msgs/CompressedImage-like
        Anything with ``format`` and ``data``.
    topic : str, optional
        Named in error messages.

    Returns
    -------
    ndarray, shape (height, width)
        ``cv2.imdecode`` of the payload (no EXIF rotation): a JPEG's Y plane, a PNG's
        pixels with colour (BGR, as image_transport compresses it) converted by the BT.601
        weights. uint8 for JPEG and 8-bit PNG, uint16 for 16-bit PNG.

    Raises
    ------
    UnsupportedEncoding
        ``format`` names a codec other than JPEG or PNG (``compressedDepth``, ``tiff``, ...).
    CorruptImage
        The payload is not a JPEG / PNG stream, or does not decode.
    """
    where = f"topic '{topic}': " if topic else ""
    fmt = str(msg.format)
    codec = compressed_codec(fmt)
    if codec not in ("", *COMPRESSED_CODECS):
        raise UnsupportedEncoding(fmt, topic, COMPRESSED_CODECS)
    buf = _as_bytes_array(msg.data)
    found = payload_codec(buf)
    if found is None or (codec and found != codec):
        raise CorruptImage(f"{where}compressed payload of {buf.size} bytes (format '{fmt}') "
                           f"is not a {codec or 'JPEG or PNG'} stream")
    img = cv2.imdecode(buf, _DECODE_FLAGS[found])
    if img is None or img.size == 0:
        raise CorruptImage(f"{where}{found} payload of {buf.size} bytes (format '{fmt}') does "
                           "not decode")
    if img.ndim == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else
                           cv2.COLOR_BGR2GRAY)
    return img


def payload_codec(data: Any) -> str | None:
    """``jpeg`` or ``png`` from the first bytes of a compressed payload; ``None`` for
    anything else."""
    head = _as_bytes_array(data)[:8].tobytes()
    return next((c for c, magic in _MAGIC.items() if head.startswith(magic)), None)


def _read_rows(msg: Any, dtype: np.dtype, per_row: int, topic: str | None) -> np.ndarray:
    """The first ``per_row`` values of each of ``height`` rows of ``step`` bytes, shape
    (height, per_row), native byte order; a view of the message's buffer where the rows are
    unpadded, aligned and native."""
    where = f"topic '{topic}': " if topic else ""
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    if h < 0 or w < 0:
        raise ValueError(f"{where}image has negative size {w} x {h}")
    row_bytes = per_row * dtype.itemsize
    if step < row_bytes:
        raise ValueError(f"{where}image step {step} is smaller than one row of {w} "
                         f"{msg.encoding} pixels ({row_bytes} bytes)")
    buf = _as_bytes_array(msg.data)
    need = (h - 1) * step + row_bytes if h > 0 else 0
    if buf.size < need:
        raise ValueError(f"{where}image data holds {buf.size} bytes, {w} x {h} "
                         f"{msg.encoding} with step {step} needs {need}")
    if h == 0 or per_row == 0:
        return np.zeros((h, per_row), dtype)
    big = bool(msg.is_bigendian)
    wire = dtype.newbyteorder(">" if big else "<") if dtype.itemsize > 1 else dtype
    if step % dtype.itemsize == 0 and buf.size >= h * step:
        # Zero-copy: rows of `step` bytes, the first `per_row` values of each.
        rows = buf[:h * step].view(wire).reshape(h, step // dtype.itemsize)
        img = rows[:, :per_row]
    else:
        # Odd step (not a multiple of the value size) or a short last row: copy row by row
        # into place -- rare, so clarity over speed.
        img = np.empty((h, per_row), wire)
        flat = img.view(np.uint8).reshape(h, row_bytes)
        for r in range(h):
            flat[r] = buf[r * step:r * step + row_bytes]
    if img.dtype != dtype:            # wire byte order differs from native
        return img.astype(dtype)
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

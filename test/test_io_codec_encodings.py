"""Camera encodings -> luminance (io/image_codec.py): every colour, YUV 4:2:2 and Bayer layout
of sensor_msgs/image_encodings, 8 and 16 bit, and image_transport's compressed JPEG / PNG.

A known image is written in each layout by hand (the byte order each encoding defines) and
must decode to the luminance Y = 0.299 R + 0.587 G + 0.114 B (BT.601) within a stated
tolerance, in the container's depth (uint8 / uint16), so that the processor's one intensity
rule (uint8 / 255, uint16 / (2**mono16_bits - 1)) scales it as it scales mono8 / mono16.
"""
from __future__ import annotations

from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from ttimpact_ros.io.image_codec import (COLOUR_ENCODINGS, LUMINANCE_ENCODINGS, CorruptImage,
                                         UnsupportedEncoding, compressed_codec,
                                         compressed_to_luminance, image_to_luminance)
from ttimpact_ros.processing.frame_processor import FrameProcessor, FrameRejected

H, W = 24, 40
WEIGHTS = np.array([0.299, 0.587, 0.114])          # BT.601, R G B
BAYER = ("rggb", "bggr", "gbrg", "grbg")


def smooth_rgb(full: int) -> np.ndarray:
    """A smooth colour image (H, W, 3) in 0..full whose three channels differ everywhere."""
    y, x = np.mgrid[0:H, 0:W].astype(float)
    r = 0.55 + 0.35 * np.sin(x / 9.0)
    g = 0.45 + 0.3 * np.cos(y / 7.0 + x / 13.0)
    b = 0.3 + 0.2 * np.sin((x + y) / 11.0)
    return np.round(np.stack([r, g, b], axis=2) * full)


def luma(rgb: np.ndarray) -> np.ndarray:
    return rgb @ WEIGHTS


def msg(data: np.ndarray, encoding: str, width: int = W, *, step: int | None = None,
        big: bool = False) -> SimpleNamespace:
    """An Image-like message of ``data`` (rows first; little-endian unless ``big``)."""
    data = np.ascontiguousarray(data)
    wire = data.astype(data.dtype.newbyteorder(">" if big else "<"))
    row = data[0].nbytes
    raw = wire.reshape(data.shape[0], row)  if data.itemsize == 1 else \
        wire.view(np.uint8).reshape(data.shape[0], row)
    step = row if step is None else step
    padded = np.zeros((data.shape[0], step), np.uint8)
    padded[:, :row] = raw
    return SimpleNamespace(height=data.shape[0], width=width, encoding=encoding,
                           is_bigendian=big, step=step, data=padded.reshape(-1))


def layout(rgb: np.ndarray, encoding: str, dtype: np.dtype) -> np.ndarray:
    """``rgb`` (H, W, 3) written in the byte layout of a colour / Bayer ``encoding``."""
    rgb = rgb.astype(dtype)
    order = encoding.rstrip("0123456789")
    if order.startswith("bayer_"):
        pattern = order[len("bayer_"):]
        mosaic = np.empty(rgb.shape[:2], dtype)
        for k, colour in enumerate(pattern):       # the 2 x 2 block from the top left
            dy, dx = divmod(k, 2)
            mosaic[dy::2, dx::2] = rgb[dy::2, dx::2, "rgb".index(colour)]
        return mosaic
    channels = [rgb[:, :, "rgb".index(c)] for c in order.replace("a", "")]
    if order.endswith("a"):                         # alpha: noise, to be ignored
        channels.append(np.random.default_rng(0).integers(0, 200, rgb.shape[:2]).astype(dtype))
    return np.stack(channels, axis=2)


COLOUR = [e for e in COLOUR_ENCODINGS if not e.startswith(("bayer", "yuv", "uyvy", "yuyv"))]
BAYERS = [e for e in COLOUR_ENCODINGS if e.startswith("bayer")]


def test_the_tables_name_every_encoding_of_the_brief():
    assert sorted(COLOUR) == sorted(f"{o}{bits}" for o in ("rgb", "bgr", "rgba", "bgra")
                                    for bits in (8, 16))
    assert sorted(BAYERS) == sorted(f"bayer_{p}{bits}" for p in BAYER for bits in (8, 16))
    assert {"uyvy", "yuv422", "yuyv", "yuv422_yuy2", "mono8", "mono16", "32FC1"} <= \
        set(LUMINANCE_ENCODINGS)


@pytest.mark.parametrize("encoding", COLOUR)
def test_colour_encodings_decode_to_bt601_luminance(encoding):
    bits = 16 if encoding.endswith("16") else 8
    dtype = np.dtype(np.uint16 if bits == 16 else np.uint8)
    full = 4095 if bits == 16 else 255             # 16 bit: 12-bit data, as mono16
    rgb = smooth_rgb(full)
    out = image_to_luminance(msg(layout(rgb, encoding, dtype), encoding))
    assert out.dtype == dtype and out.shape == (H, W)
    # OpenCV's fixed-point weights round once: within one count of the exact BT.601 value
    assert np.max(np.abs(out - luma(rgb))) <= 1.0
    # the channel order matters: read as the other order it is many counts off
    swapped = luma(rgb[:, :, ::-1])
    assert np.max(np.abs(out - swapped)) > 0.05 * full


@pytest.mark.parametrize("encoding", ["rgb8", "bgr16", "bgra16"])
def test_gray_in_colour_is_the_same_gray_padded_and_big_endian(encoding):
    """R = G = B: the luminance is the gray value exactly; row padding and big-endian 16-bit
    data read as mono16 reads them."""
    dtype = np.dtype(np.uint16 if encoding.endswith("16") else np.uint8)
    gray = smooth_rgb(4095 if dtype.itemsize == 2 else 255)[:, :, 1]
    data = layout(np.repeat(gray[:, :, None], 3, axis=2), encoding, dtype)
    padded = msg(data, encoding, step=data[0].nbytes + 6, big=dtype.itemsize == 2)
    np.testing.assert_array_equal(image_to_luminance(padded), gray.astype(dtype))


@pytest.mark.parametrize("encoding", ["uyvy", "yuv422", "yuyv", "yuv422_yuy2"])
def test_yuv422_luminance_is_its_y_samples(encoding):
    """U and V (random) do not leak into the luminance; Y is taken exactly, from the second
    byte of each pixel for UYVY (yuv422), the first for YUYV (yuv422_yuy2)."""
    rng = np.random.default_rng(3)
    y = np.round(luma(smooth_rgb(255))).astype(np.uint8)
    chroma = rng.integers(0, 256, (H, W), dtype=np.uint8)   # U at even x, V at odd x
    first_y = encoding in ("yuyv", "yuv422_yuy2")
    data = np.stack([y, chroma] if first_y else [chroma, y], axis=2)
    out = image_to_luminance(msg(data, encoding))
    assert out.dtype == np.uint8
    np.testing.assert_array_equal(out, y)


def test_yuv422_with_an_odd_width_is_malformed():
    data = np.zeros((H, W - 1, 2), np.uint8)
    with pytest.raises(ValueError, match="odd"):
        image_to_luminance(msg(data, "yuyv", width=W - 1))


@pytest.mark.parametrize("encoding", BAYERS)
def test_bayer_flat_colour_decodes_to_its_luminance(encoding):
    """A flat colour (R, G, B all different) mosaicked in each pattern: the demosaiced
    luminance is that colour's BT.601 value within one count, everywhere. Read as any other
    pattern it is off by more than 8 % of full scale on average: the names are mapped right."""
    bits = 16 if encoding.endswith("16") else 8
    dtype = np.dtype(np.uint16 if bits == 16 else np.uint8)
    full = 4095 if bits == 16 else 255
    colour = np.array([0.8, 0.4, 0.08]) * full
    rgb = np.broadcast_to(np.round(colour), (H, W, 3))
    data = layout(rgb, encoding, dtype)
    out = image_to_luminance(msg(data, encoding))
    assert out.dtype == dtype
    want = luma(np.round(colour))
    assert np.max(np.abs(out.astype(float) - want)) <= 1.0, (out.min(), out.max(), want)
    for other in BAYER:
        wrong = f"bayer_{other}{bits}"
        if wrong != encoding:
            misread = image_to_luminance(msg(data, wrong))
            assert np.mean(np.abs(misread - want)) > 0.08 * full, wrong


@pytest.mark.parametrize("encoding", ["bayer_rggb8", "bayer_gbrg16"])
def test_bayer_smooth_gray_decodes_to_the_gray(encoding):
    """A smooth gray image (R = G = B) mosaicked: interpolation error only, under 1 % of full
    scale inside the 2-pixel border (bilinear demosaicing of a smooth surface)."""
    dtype = np.dtype(np.uint16 if encoding.endswith("16") else np.uint8)
    full = 4095 if dtype.itemsize == 2 else 255
    gray = smooth_rgb(full)[:, :, 0]
    out = image_to_luminance(msg(layout(np.repeat(gray[:, :, None], 3, axis=2), encoding,
                                        dtype), encoding))
    err = np.abs(out.astype(float) - gray)[2:-2, 2:-2]
    assert err.max() <= 0.01 * full, err.max()


def test_bayer_smaller_than_one_block_is_malformed():
    with pytest.raises(ValueError, match="2 x 2"):
        image_to_luminance(msg(np.zeros((1, W), np.uint8), "bayer_rggb8"))


@pytest.mark.parametrize("encoding", ["8UC3", "nv24", "mono12", "16UC1", "RGB8", ""])
def test_other_encodings_are_named_and_the_accepted_ones_listed(encoding):
    with pytest.raises(UnsupportedEncoding) as ei:
        image_to_luminance(msg(np.zeros((H, W), np.uint8), encoding), topic="/cam")
    text = str(ei.value)
    assert f"'{encoding}'" in text and "'/cam'" in text and "bayer_grbg16" in text \
        and "yuv422_yuy2" in text


def test_short_data_is_malformed():
    m = msg(np.zeros((H, W, 3), np.uint8), "rgb8")
    m.data = m.data[:-1]
    with pytest.raises(ValueError, match="needs"):
        image_to_luminance(m)


# -- compressed ---------------------------------------------------------------------------
def compressed(img: np.ndarray, ext: str, fmt: str, params: tuple[int, ...] = ()
               ) -> SimpleNamespace:
    ok, buf = cv2.imencode(ext, img, list(params))
    assert ok
    return SimpleNamespace(format=fmt, data=buf.reshape(-1))


def test_compressed_format_strings_name_their_codec():
    assert [compressed_codec(f) for f in (
        "bgr8; jpeg compressed bgr8", "mono8; jpeg compressed mono8", "rgb8; png compressed bgr8",
        "mono16; png compressed mono16", "jpeg", "png", "JPG", "",
        "16UC1; compressedDepth png", "bgr8; tiff compressed bgr8", "rgb8; compressed bgr8")] == \
        ["jpeg", "jpeg", "png", "png", "jpeg", "png", "jpeg", "",
         "compressedDepth", "tiff", ""]


@pytest.mark.parametrize("case", ["mono8_png", "bgr8_png", "mono16_png", "bgr16_png",
                                  "mono8_jpeg", "bgr8_jpeg"])
def test_compressed_decodes_to_the_luminance(case):
    """PNG is lossless: the luminance exactly (colour: OpenCV's BT.601 of the BGR pixels
    image_transport compressed, within one count of the exact weights); JPEG (quality 95, a
    smooth image) within 2 % of full scale; 16-bit PNG stays uint16 (mono16_bits scaling)."""
    enc, codec = case.split("_")
    bits = 16 if enc.endswith("16") else 8
    dtype = np.dtype(np.uint16 if bits == 16 else np.uint8)
    full = 4095 if bits == 16 else 255
    rgb = smooth_rgb(full)
    want = luma(rgb)
    img = rgb[:, :, ::-1].astype(dtype) if enc.startswith("bgr") else \
        np.round(want).astype(dtype)
    ext = ".png" if codec == "png" else ".jpg"
    m = compressed(img, ext, f"{enc}; {codec} compressed {enc}",
                   (cv2.IMWRITE_JPEG_QUALITY, 95) if codec == "jpeg" else ())
    out = compressed_to_luminance(m)
    assert out.dtype == dtype and out.shape == (H, W)
    tol = 1.0 if codec == "png" else 0.02 * full
    assert np.max(np.abs(out - want)) <= tol, np.max(np.abs(out - want))


@pytest.mark.parametrize("fmt", ["16UC1; compressedDepth png", "bgr8; tiff compressed bgr8"])
def test_other_compressed_formats_are_unsupported(fmt):
    m = compressed(np.zeros((H, W), np.uint8), ".png", fmt)
    with pytest.raises(UnsupportedEncoding, match="supported: jpeg, png"):
        compressed_to_luminance(m, topic="/cam/compressed")


@pytest.mark.parametrize("damage", ["garbage", "truncated_png", "png_named_jpeg",
                                    "jpeg_header_only"])
def test_corrupt_compressed_payloads_raise(damage):
    good = compressed(np.full((H, W), 77, np.uint8), ".png", "mono8; png compressed mono8")
    jpeg = compressed(np.full((H, W), 77, np.uint8), ".jpg", "mono8; jpeg compressed mono8")
    m = {"garbage": SimpleNamespace(format="jpeg", data=np.frombuffer(b"\0garbage" * 9,
                                                                      np.uint8)),
         "truncated_png": SimpleNamespace(format=good.format, data=good.data[:60]),
         "png_named_jpeg": SimpleNamespace(format="bgr8; jpeg compressed bgr8",
                                           data=good.data),
         "jpeg_header_only": SimpleNamespace(format=jpeg.format, data=jpeg.data[:20])}[damage]
    with pytest.raises(CorruptImage):
        compressed_to_luminance(m)


def test_frame_processor_rejects_by_reason():
    """The processor's decoding: each failure is a FrameRejected with its counter key."""
    cases = [
        (lambda: FrameProcessor.decode(msg(np.zeros((H, W, 3), np.uint8), "8UC3"), topic="/c"),
         "unsupported_encoding"),
        (lambda: FrameProcessor.decode(msg(np.zeros((H, W - 1, 2), np.uint8), "uyvy",
                                           width=W - 1)), "malformed"),
        (lambda: FrameProcessor.decode_compressed(SimpleNamespace(
            format="jpeg", data=np.zeros(50, np.uint8))), "corrupt"),
        (lambda: FrameProcessor.decode_compressed(SimpleNamespace(
            format="16UC1; compressedDepth png", data=np.ones(50, np.uint8))),
         "unsupported_encoding"),
        (lambda: FrameProcessor.decode_compressed(SimpleNamespace(format="jpeg", data=b"")),
         "empty"),
    ]
    for call, reason in cases:
        with pytest.raises(FrameRejected) as ei:
            call()
        assert ei.value.reason == reason, (reason, ei.value.detail)
    with pytest.raises(FrameRejected, match="accepted: mono8, mono16, 32FC1, rgb8"):
        FrameProcessor.decode(msg(np.zeros((H, W, 3), np.uint8), "8UC3"))

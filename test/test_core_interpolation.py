"""The interpolation readout (core/interpolation.py): image speed by gradient interpolation,
seconds from the geometry. Known motions of a synthetic texture give known rates; a still,
noisy texture gives none; contrast does not matter; an expansion gives its rate."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from ttimpact_ros.core.derotation import shift_columns
from ttimpact_ros.core.interpolation import (LOG_FLOOR, MATCHED, GradientFlow,
                                             InterpolationSettings,
                                             displacement_from_gradient_ratio, log_intensity,
                                             rate_to_tti, translation_sign)
from ttimpact_ros.core.receptive_field import parse_receptive_fields

FPS = 100.0
RING = ["left:90:0:6:12", "left45:45:0:6:12", "left135:135:0:6:12", "right:-90:0:6:12"]


def _texture(seed: int = 0, contrast: float = 0.3) -> np.ndarray:
    """36 x 180 smooth random texture about 0.5 (correlated over ~2 px)."""
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((36, 180))
    k = np.exp(-0.5 * (np.arange(-4, 5) / 1.5) ** 2)
    k /= k.sum()
    x = np.apply_along_axis(lambda r: np.convolve(np.r_[r[-4:], r, r[:4]], k, "valid"), 1, x)
    x = (x - x.mean()) / x.std()
    return (0.5 + contrast * 0.5 * x / 3.0).astype(np.float32)


def _run(frames: list[np.ndarray], fields: list[str], dt: float = 1 / FPS,
         settings: InterpolationSettings | None = None) -> np.ndarray:
    flow = GradientFlow(parse_receptive_fields(fields), settings or MATCHED)
    return np.array([flow.step(f, dt)[0] for f in frames])


def test_a_drifting_texture_gives_its_speed_divided_by_the_sine_of_the_azimuth() -> None:
    tex = _texture()
    u = 0.2                                     # columns per frame, towards decreasing columns
    frames = [shift_columns(tex, k * u) for k in range(120)]
    rate = _run(frames, RING)[-20:].mean(0)
    omega = u * (2 * math.pi / 180) * FPS       # rad/s
    # the pattern moves to decreasing columns: towards the tail on the LEFT half (an
    # approach), towards the heading on the RIGHT half (receding: a negative rate, +inf s)
    for j, az in enumerate((90.0, 45.0, 135.0)):
        expect = omega / math.sin(math.radians(az))
        assert rate[j] / expect == pytest.approx(1.0, abs=0.05), (az, rate[j] / expect)
    assert -rate[3] / omega == pytest.approx(1.0, abs=0.05)
    assert rate_to_tti(rate[0]) == pytest.approx(1 / omega, rel=0.05)
    assert rate_to_tti(rate[3]) == math.inf
    # the rate is proportional to the speed
    slow = _run([shift_columns(tex, k * u / 4) for k in range(120)], RING[:1])[-20:, 0].mean()
    assert slow / rate[0] == pytest.approx(0.25, rel=0.04)


def test_the_central_difference_overstates_the_speed_of_fine_texture() -> None:
    """The estimator before the matched filters: on this texture (correlated over 1.5 px) it
    reads 10-20 % fast; either fix alone leaves part of it."""
    tex = _texture()
    u = 0.2
    frames = [shift_columns(tex, k * u) for k in range(120)]
    expect = u * (2 * math.pi / 180) * FPS
    ratios = {}
    for derivative in ("central", "matched"):
        for corr in (False, True):
            s = InterpolationSettings(derivative=derivative, displacement_correction=corr)
            ratios[derivative, corr] = _run(frames, RING[:1], settings=s)[-20:, 0].mean() / expect
    assert 1.10 <= ratios["central", False] <= 1.20, ratios
    assert ratios["central", True] > 1.05 and ratios["matched", False] > 1.02, ratios
    assert ratios["matched", True] == pytest.approx(1.0, abs=0.02), ratios
    with pytest.raises(ValueError, match="derivative"):
        InterpolationSettings(derivative="sobel")


def test_the_displacement_correction_inverts_the_two_frame_ratio_of_a_grating() -> None:
    for k in (0.3, 1.0, 2.0):
        for d in (0.1, 0.5, 1.2):
            u = 2.0 * math.tan(k * d / 2) / k            # difference / derivative of the mean
            got = displacement_from_gradient_ratio(np.array([u, -u]), np.array([k * k] * 2))
            assert got == pytest.approx([d, -d], rel=1e-9)
    assert displacement_from_gradient_ratio(np.array([0.7]), np.array([0.0]))[0] == 0.7
    # a grating through the readout: the exact speed up to 1 px per gap
    cols = np.arange(180)
    for cycles in (10, 30):
        tex = np.broadcast_to(0.5 + 0.2 * np.sin(2 * math.pi * cycles * cols / 180),
                              (36, 180)).astype(np.float32)
        u = 0.2                                  # 1 px over the 5-frame gap
        rate = _run([shift_columns(tex, k * u) for k in range(60)], RING[:1])[-10:, 0].mean()
        assert rate / (u * (2 * math.pi / 180) * FPS) == pytest.approx(1.0, abs=0.02), cycles


def test_the_rate_does_not_depend_on_contrast_or_on_uneven_frame_intervals() -> None:
    speed = 10.0                                  # columns per second
    rates = []
    for contrast, uneven in ((0.3, False), (0.03, False), (0.3, True)):
        tex = _texture(contrast=contrast)
        dts = [0.008 if (k % 2 and uneven) else (0.012 if uneven else 0.01) for k in range(80)]
        t = np.cumsum(dts)
        flow = GradientFlow(parse_receptive_fields(RING[:1]))
        out = [flow.step(shift_columns(tex, speed * tk), dt)[0][0] for tk, dt in zip(t, dts)]
        rates.append(float(np.mean(out[-10:])))
    assert rates[1] == pytest.approx(rates[0], rel=0.02)      # 10x less contrast
    assert rates[2] == pytest.approx(rates[0], rel=0.02)      # the same speed, jittered stamps


def test_a_still_noisy_texture_reads_no_motion() -> None:
    tex = _texture(contrast=0.02)
    rng = np.random.default_rng(1)
    frames = [tex + rng.normal(0, 0.01, tex.shape).astype(np.float32) for _ in range(400)]
    rate = _run(frames, RING)[100:]
    clear = np.mean(rate == 0.0, axis=0)    # 0 = +inf seconds
    assert np.all(clear >= 0.99), clear
    # without the t-statistic gate the noise reads as motion (< 10 s) now and then
    raw = _run(frames, RING, settings=dataclasses.replace(MATCHED, min_t=0.0))[100:]
    assert np.mean(raw > 0.1) > 0.05, np.mean(raw > 0.1)


def test_sub_windows_read_the_nearest_surface_of_a_mixed_window() -> None:
    """A window whose columns see a near surface (fast) and the background behind it
    (slow): the whole window reads less than either would alone -- the boundary's gradient
    does not move -- and a part clear of the boundary reads the near surface; a still, noisy
    camera still reads nothing with the parts."""
    near, far = _texture(seed=3), _texture(seed=4)
    near_cols = np.arange(180) < 90                 # the left field covers columns 87-92
    fast, slow = 0.2, 0.05
    frames = [np.where(near_cols, shift_columns(near, k * fast), shift_columns(far, k * slow))
              for k in range(120)]
    per_col = (2 * math.pi / 180) * FPS             # rad/s per column a frame, at 90 deg

    def speed(parts: int) -> float:
        settings = dataclasses.replace(MATCHED, subwindows=parts)
        return float(_run(frames, RING[:1], settings=settings)[-10:, 0].mean() / per_col)

    whole, halves, thirds = speed(1), speed(2), speed(3)
    assert whole < 0.5 * fast, whole
    # halves of 3 columns: the blur and the 5-tap derivative carry the boundary into both
    assert whole * 1.3 < halves < fast, (whole, halves)
    # thirds of 2 columns: columns 87-88 are clear of it
    assert thirds == pytest.approx(fast, rel=0.1), thirds
    tex = _texture(contrast=0.02)
    rng = np.random.default_rng(1)
    noise = [tex + rng.normal(0, 0.01, tex.shape).astype(np.float32) for _ in range(400)]
    rate = _run(noise, RING, settings=dataclasses.replace(MATCHED, subwindows=2))[100:]
    assert np.all(np.mean(rate == 0.0, axis=0) >= 0.97), np.mean(rate == 0.0, axis=0)
    with pytest.raises(ValueError, match="subwindows"):
        InterpolationSettings(subwindows=0)
    # a stricter gate for the parts (part_t_factor) lets fewer noise excursions through
    # (a gate of 0.5 lets the noise through now and then)
    strict = _run(noise, RING, settings=dataclasses.replace(MATCHED, subwindows=3, min_t=0.5,
                                                           part_t_factor=2.0))[100:]
    lax = _run(noise, RING, settings=dataclasses.replace(MATCHED, subwindows=3,
                                                        min_t=0.5))[100:]
    assert np.mean(strict != 0.0) < np.mean(lax != 0.0), (np.mean(strict != 0.0),
                                                          np.mean(lax != 0.0))
    whole_only = dataclasses.replace(MATCHED, min_t=2.0)
    assert np.allclose(_run(frames, RING[:1], settings=dataclasses.replace(
        whole_only, subwindows=3, part_t_factor=10.0))[10:],
        _run(frames, RING[:1], settings=whole_only)[10:],
        equal_nan=True)                     # no part passes a gate of 20: the whole window
    with pytest.raises(ValueError, match="part_t_factor"):
        InterpolationSettings(part_t_factor=0.5)
    # more parts than a window has columns: one part per column, none empty
    narrow = ["left:90:0:2:8"]
    np.testing.assert_array_equal(
        _run(frames, narrow, settings=dataclasses.replace(MATCHED, subwindows=5)),
        _run(frames, narrow, settings=dataclasses.replace(MATCHED, subwindows=2)))


def _translation_frames(u0: float, n: int, seed: int = 5) -> list[np.ndarray]:
    """Frames of forward translation past a cylinder of one range: a point at column ``c``
    moves ``u0 |sin theta(c)|`` columns a frame towards the tail, so every field's true rate
    is the same, ``omega0 = u0 (2 pi / 180) FPS``. The image is a periodic texture
    ``f(row, xi)`` of the points' starting columns ``xi``, each found by running the flow
    back from the pixel for ``k`` frames (the texture stretches where the flow varies,
    exactly as the points move)."""
    rng = np.random.default_rng(seed)
    freqs = rng.integers(6, 30, 8)                       # cycles per 360 deg
    amps = rng.uniform(0.5, 1.0, 8) / freqs
    phases = rng.uniform(0, 2 * math.pi, (36, 8))
    cols = np.arange(180, dtype=float)
    sign = translation_sign(180).astype(float)

    def u(c: np.ndarray) -> np.ndarray:
        # the column flow at a (fractional) column, towards the tail on either side
        az = np.radians((134.5 - c) * 2.0)
        return u0 * np.interp(c % 180, cols, sign, period=180) * np.abs(np.sin(az))

    frames = []
    xi = cols.copy()
    for k in range(n):
        if k:
            # one frame further back for every pixel: the classical Runge-Kutta step of
            # dc/dk = -u(c) from where the previous frame's pixel started
            a = -u(xi)
            b = -u(xi + 0.5 * a)
            c = -u(xi + 0.5 * b)
            xi = xi + (a + 2 * b + 2 * c - u(xi + c)) / 6.0
        arg = 2 * math.pi * freqs[None, :] * xi[:, None] / 180.0          # (cols, 8)
        f = (amps[None, None, :] * np.sin(arg[None, :, :] + phases[:, None, :])).sum(-1)
        frames.append((0.5 + 0.15 * f / np.abs(f).max()).astype(np.float32))
    return frames


def test_a_part_of_a_window_reads_the_geometry_of_its_own_azimuths() -> None:
    """With translation's flow ``|sin theta|`` times one rate, every window and every part of
    it reads that rate: a part turns its speed into seconds with the mean ``|sin|`` of its own
    columns. With the field's centre instead, the outer half of the 22.5 deg field read 10 %
    fast (its seconds short) and the field, the fastest of its parts, with it."""
    u0 = 0.1
    fields = ["left22:22.5:0:6:12", "right22:-22.5:0:6:12", "left45:45:0:6:12",
              "right45:-45:0:6:12", "left:90:0:6:12"]
    frames = _translation_frames(u0, 80)
    omega0 = u0 * (2 * math.pi / 180) * FPS
    for parts in (1, 2, 3):
        settings = dataclasses.replace(MATCHED, subwindows=parts)
        rate = _run(frames, fields, settings=settings)[-20:].mean(0)
        np.testing.assert_allclose(rate / omega0, 1.0, atol=0.04, err_msg=f"{parts} parts")
    flow = GradientFlow(parse_receptive_fields(fields[:1]),
                        dataclasses.replace(MATCHED, subwindows=2))
    flow.step(frames[0], 1 / FPS)
    # left22's columns 121-126 lie at 27 ... 17 deg, its halves at 25 and 19: the plain
    # means of their |sin| where a window has no gradient, the I_x^2-weighted ones else
    plain = [np.mean(np.abs(np.sin(np.radians(a)))) for a in
             ([27, 25, 23, 21, 19, 17], [27, 25, 23], [21, 19, 17])]
    np.testing.assert_allclose(flow._sin, plain, rtol=1e-12)
    ixx = np.zeros((36, 180), np.float32)
    ixx[:, 121] = 1.0                                    # all the gradient at 27 deg
    maps = np.stack([ixx, ixx, ixx, ixx, ixx * flow._column_geometry(0.0, 180)[1]])
    sines = flow._window_sines(flow._window_means(maps))
    np.testing.assert_allclose(sines, [math.sin(math.radians(27))] * 2 + plain[2:],
                               rtol=1e-6)


def _turning_translation_frames(u0: float, turn: float, n: int, seed: int = 6
                                ) -> list[np.ndarray]:
    """World-fixed frames (what the pipeline hands the readout when it derotates) of a camera
    that translates as in :func:`_translation_frames` and turns by ``turn`` columns a frame:
    frame ``k``'s column ``c`` is the camera's column ``c + k turn``, and a point there moves
    at the translation's flow of that camera azimuth; each pixel's starting column is the
    flow run back over the ``k`` frames (classical Runge-Kutta, the flow changing with the
    turn)."""
    rng = np.random.default_rng(seed)
    freqs = rng.integers(6, 30, 8)
    amps = rng.uniform(0.5, 1.0, 8) / freqs
    phases = rng.uniform(0, 2 * math.pi, (36, 8))
    cols = np.arange(180, dtype=float)
    sign = translation_sign(180).astype(float)

    def u(c: np.ndarray, time: float) -> np.ndarray:
        cam = c + turn * time
        return u0 * np.interp(cam % 180, cols, sign, period=180) * \
            np.abs(np.sin(np.radians((134.5 - cam) * 2.0)))

    frames = []
    for k in range(n):
        xi = cols.copy()
        for j in range(k, 0, -1):                # back from frame j to j - 1
            a = -u(xi, j)
            b = -u(xi + 0.5 * a, j - 0.5)
            c = -u(xi + 0.5 * b, j - 0.5)
            xi = xi + (a + 2 * b + 2 * c - u(xi + c, j - 1)) / 6.0
        arg = 2 * math.pi * freqs[None, :] * xi[:, None] / 180.0
        f = (amps[None, None, :] * np.sin(arg[None, :, :] + phases[:, None, :])).sum(-1)
        frames.append((0.5 + 0.15 * f / np.abs(f).max()).astype(np.float32))
    return frames


def test_a_turning_camera_reads_the_geometry_of_the_azimuths_its_pixels_had() -> None:
    """The readout low-passes its products per world-fixed pixel, and a turn carries those
    pixels across the camera's azimuths: 0.2 s into a 1 rad/s turn the pixels of a 22.5 deg
    field were at 11 or 34 deg, where translation moved them half or 1.5 times as fast.
    Each product's geometry is weighed in at the azimuth the pixel had when it was taken
    (the last product, ``I_x^2 |sin|``), so a translating camera that turns reads its rate
    in every field, on the side the turn sweeps towards the heading and on the other."""
    u0 = 0.1
    turn = math.degrees(1.0) / 2.0 / FPS                 # 1 rad/s in 2 deg columns a frame
    fields = ["left22:22.5:0:6:12", "right22:-22.5:0:6:12", "left45:45:0:6:12",
              "right45:-45:0:6:12", "left:90:0:6:12", "right:-90:0:6:12"]
    omega0 = u0 * (2 * math.pi / 180) * FPS
    frames = _turning_translation_frames(u0, turn, 70)
    for parts in (1, 2):
        flow = GradientFlow(parse_receptive_fields(fields),
                            dataclasses.replace(MATCHED, subwindows=parts))
        rates = []
        for k, frame in enumerate(frames):
            shift = k * turn
            rates.append(flow.step(frame, 1 / FPS, shift_cols=shift,
                                   to_camera=lambda m, s=shift: shift_columns(m, -s))[0])
        rate = np.array(rates)[-20:].mean(0)
        np.testing.assert_allclose(rate / omega0, 1.0, atol=0.05, err_msg=f"{parts} parts")


def test_a_turning_field_reads_what_is_in_its_window_now() -> None:
    """The low-pass runs per pixel of the world-fixed image: after a turn the field reports
    the surfaces now in its window at once, not a decaying mix of what swept through it."""
    still, moving = _texture(seed=1), _texture(seed=2)
    band = np.zeros(180, bool)
    band[60:120] = True                           # an approaching surface; the rest static
    u = 0.2
    world = [np.where(band, shift_columns(moving, k * u), still) for k in range(160)]
    shift = {"cols": 0.0}
    flow = GradientFlow(parse_receptive_fields(RING[:1]), MATCHED)   # left: columns 87-92
    rates = []
    for k, frame in enumerate(world):
        # the camera turns by 80 deg between frames 59 and 60, and back between 99 and 100
        shift["cols"] = 40.0 if 60 <= k < 100 else 0.0
        rates.append(flow.step(frame, 1 / FPS,
                               to_camera=lambda m: shift_columns(m, -shift["cols"]))[0][0])
    rates = np.array(rates)
    expect = u * (2 * math.pi / 180) * FPS        # the band at 90 deg: omega / sin 90
    assert rates[40:60].mean() / expect == pytest.approx(1.0, abs=0.05)
    assert np.all(rates[60:100] == 0.0), rates[60:70]     # a static wall: nothing approaching
    # turned back: the band's own recent past, with no second warm-up
    assert rates[100] / expect == pytest.approx(1.0, abs=0.1), rates[100:105] / expect


def _sinking_edge_frames(n: int, slope_px: float, speed_px: float, seed: int = 3
                         ) -> list[np.ndarray]:
    """A base line on the floor seen off the heading: a near-horizontal edge (rising
    ``slope_px`` rows per column) between a bright wall above and a dark floor below, sinking
    ``speed_px`` rows a frame, over a faint still texture and sensor-like noise. Nothing in
    it moves horizontally; the edge's crossing of each row moves ``speed_px / slope_px``
    columns a frame."""
    rng = np.random.default_rng(seed)
    rows, cols = np.mgrid[0:36, 0:180].astype(np.float64)
    still = 0.01 * (_texture(seed=seed + 1) - 0.5)
    frames = []
    for k in range(n):
        line = 24.0 + k * speed_px - slope_px * (cols - 90.0)
        edge = 0.5 * (1.0 + np.tanh((line - rows) / 1.2))          # 1 above the line
        img = 0.25 + 0.35 * edge + still + 0.002 * rng.standard_normal((36, 180))
        frames.append(img.astype(np.float32))
    return frames


def test_skipping_horizontal_edges_does_not_read_a_sinking_edge_as_an_approach() -> None:
    """The aperture problem of a horizontal-only model: a wall's base line sinking through
    a window reads as a fast horizontal motion (here ``0.02 / 0.06`` = a third of a column a
    frame), unless the pixels whose gradient is near the vertical are left out."""
    frames = _sinking_edge_frames(80, slope_px=0.06, speed_px=0.02)
    fields = ["left22:22.5:0:6:12"]
    counted = _run(frames, fields, settings=dataclasses.replace(
        MATCHED, skip_horizontal_edges=False))[-30:, 0]
    skipped = _run(frames, fields, settings=dataclasses.replace(
        MATCHED, skip_horizontal_edges=True))[-30:, 0]
    omega_edge = (0.02 / 0.06) * (2 * math.pi / 180) * FPS        # rad/s, the crossing's
    # counted: the crossing's speed, read as a rate of several per second (< 1 s)
    assert np.median(np.abs(counted)) > 0.3 * omega_edge / math.sin(math.radians(22.5))
    # skipped: what is left is the still texture and the noise, which pass no t gate
    assert np.median(np.abs(skipped)) < 0.1 * np.median(np.abs(counted))


def test_skipping_horizontal_edges_keeps_the_speed_of_a_translating_texture() -> None:
    tex = _texture(seed=4)
    u = 0.2
    frames = [shift_columns(tex, k * u) for k in range(120)]
    counted = _run(frames, RING, settings=dataclasses.replace(
        MATCHED, skip_horizontal_edges=False))[-20:].mean(0)
    skipped = _run(frames, RING, settings=dataclasses.replace(
        MATCHED, skip_horizontal_edges=True))[-20:].mean(0)
    np.testing.assert_allclose(skipped, counted, rtol=0.03)


def test_the_t_statistic_counts_only_the_pixels_that_counted() -> None:
    """A window whose pixels are mostly left out has fewer independent measurements: its
    standard error is that of the pixels kept, not of the whole window."""
    rng = np.random.default_rng(8)
    tex = _texture(seed=9)
    # the top half of every window: horizontal stripes (gradients vertical, all left out)
    stripes = (0.5 + 0.2 * np.sin(np.arange(36) * 1.3))[:, None] * np.ones((1, 180))
    base = np.where(np.arange(36)[:, None] < 26, stripes, tex).astype(np.float32)
    frames = [(shift_columns(base, 0.05 * k) + 0.003 * rng.standard_normal((36, 180))
               ).astype(np.float32) for k in range(60)]
    flow = GradientFlow(parse_receptive_fields(["left:90:0:6:12"]), dataclasses.replace(
        MATCHED, skip_horizontal_edges=True))
    for f in frames:
        rate, t = flow.step(f, 1 / FPS)
    kept = flow._avg[flow._kept_index()]
    share = float(kept[20:32, 86:92].mean())
    assert 0.2 < share < 0.8                       # the stripes' rows are left out
    lp = flow._avg.copy()
    lp[0] *= flow._sign
    avg = flow._window_means(lp)
    mxt, mxx, mtt = avg[0, :3]
    u = -mxt / mxx
    res = mtt - mxt * mxt / mxx
    npx = flow._npx[0]
    assert flow._solve(avg, flow._window_sines(avg), 180, 5 / FPS)[1][0] == pytest.approx(
        abs(u) / math.sqrt(res / (mxx * npx * avg[0, flow._kept_index()])), rel=1e-9)


def test_a_looming_field_is_not_read() -> None:
    tex = _texture()
    frames = [shift_columns(tex, 0.1 * k) for k in range(20)]
    rate = _run(frames, ["looming/ahead:0:0:16:8", "left:90:0:6:12"])
    assert np.isnan(rate[:, 0]).all() and np.isfinite(rate[-1, 1])


def test_reset_and_the_first_frames_give_nan_and_bad_settings_are_refused() -> None:
    flow = GradientFlow(parse_receptive_fields(RING[:1]), InterpolationSettings(gap_frames=3))
    tex = _texture()
    out = [flow.step(shift_columns(tex, 0.1 * k), 0.01)[0][0] for k in range(5)]
    assert np.isnan(out[:3]).all() and np.isfinite(out[3:]).all()
    flow.reset()
    assert np.isnan(flow.step(tex, 0.01)[0][0])
    with pytest.raises(ValueError, match="gap_frames"):
        InterpolationSettings(gap_frames=0)
    with pytest.raises(ValueError, match="tau_s"):
        InterpolationSettings(tau_s=-1.0)
    with pytest.raises(ValueError, match="one"):
        flow.step(np.zeros((2, 36, 180), np.float32), 0.01)


def test_rate_to_tti_and_the_translation_sign() -> None:
    assert rate_to_tti(0.5) == 2.0 and rate_to_tti(0.0) == math.inf
    assert rate_to_tti(-1.0) == math.inf and math.isnan(rate_to_tti(math.nan))
    assert rate_to_tti(0.05, max_tti_s=10.0) == math.inf
    s = translation_sign(180)
    assert s[90] == -1.0 and s[0] == 1.0       # LEFT: to decreasing columns; RIGHT: increasing


# -- the processor with readout 'interpolation' ---------------------------------------------
def _native(img: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(img * 4095), 0, 4095).astype(np.uint16)


@pytest.mark.parametrize("derivative", ["central", "matched"])
def test_the_processor_reads_seconds_from_the_geometry_and_switches_readout_live(
        derivative: str) -> None:
    from ttimpact_ros.processing import FrameProcessor, processor_values
    from ttimpact_ros.processing.estimation import LEVEL_UNKNOWN

    fields = ["left:90:0:6:12", "right:-90:0:6:12", "front:0:0:6:12"]
    assert processor_values()["readout"] == "interpolation"          # #5's default
    assert processor_values()["interp_derivative"] == "matched"
    assert processor_values()["interp_subwindows"] == 2
    assert processor_values()["interp_signal"] == "log_intensity"
    assert dataclasses.asdict(InterpolationSettings()) == dataclasses.asdict(
        dataclasses.replace(MATCHED, subwindows=2, blur_px=0.5, release_tau_s=0.05)
    )                                                     # the core's defaults are the node's
    assert {k.removeprefix("interp_"): v for k, v in processor_values().items()
            if k.startswith("interp_") and k != "interp_signal"} == {
        k: v for k, v in dataclasses.asdict(InterpolationSettings()).items()
        if k != "displacement_correction"}
    assert processor_values(algorithm=4)["readout"] == "energy"      # the paper's readout
    proc = FrameProcessor(processor_values({"receptive_fields": fields, "readout": "energy",
                                            "interp_derivative": derivative}))
    assert proc.readout.name == "energy" and proc.calibration.geometry == ()
    tex = _texture(contrast=0.4)
    u = 0.1                                 # columns per frame: left approaches, right recedes
    for k in range(50):
        proc.process(k / FPS, _native(shift_columns(tex, k * u)))
    proc.commit(proc.prepare({"readout": "interpolation"}, warm=False))
    assert proc.calibration.geometry == ("left", "right") and not proc.calibration.mismatch
    assert proc.calibration.no_flow == ("front",)
    assert "2 ring fields from the geometry" in proc.calibration.describe()
    out = []
    for k in range(50, 400):
        out.append(proc.process(k / FPS, _native(shift_columns(tex, k * u))).estimates)
    # a new readout starts empty: its first frames are NaN / UNKNOWN
    assert math.isnan(out[0][0]["time_to_impact_s"]) and out[0][0]["level"] == LEVEL_UNKNOWN
    left = [e[0]["time_to_impact_s"] for e in out[-50:]]
    expect = 1.0 / (u * (2 * math.pi / 180) * FPS)          # 2.86 s
    if derivative == "matched":
        assert np.median(left) == pytest.approx(expect, rel=0.05)
    else:     # the central difference overstates this fine texture's speed: it errs early
        assert 0.85 * expect <= np.median(left) <= 0.97 * expect
    assert out[-1][0]["motion_energy"] == pytest.approx(1 / left[-1])     # the rate, 1/s
    assert out[-1][0]["confidence"] == pytest.approx(1.0)
    assert all(e[1]["time_to_impact_s"] == math.inf for e in out[-50:])    # receding
    assert all(math.isnan(e[2]["time_to_impact_s"]) for e in out[-50:])    # heading: no flow
    # and back: the calibrated energy again
    proc.commit(proc.prepare({"readout": "energy"}, warm=False))
    assert proc.readout.name == "energy" and proc.calibration.geometry == ()


def test_the_log_intensity_turns_a_gain_into_nothing() -> None:
    tex = _texture(contrast=0.4)
    lg = log_intensity(tex)
    assert lg.dtype == np.float32 and lg.shape == tex.shape
    assert abs(float(lg.mean(dtype=np.float64))) < 1e-6
    # the order of the pixels is kept, and half the light is the same image up to the floor
    assert np.array_equal(np.argsort(lg.ravel(), kind="stable"),
                          np.argsort(tex.ravel(), kind="stable"))
    half = log_intensity(0.5 * tex)
    assert np.max(np.abs(half - lg)) < 2 * LOG_FLOOR / float(tex.min())
    assert not np.allclose(half, lg, atol=0, rtol=0)          # ... not exactly: the floor
    # black (and the ringing of a derotated edge below it) stays finite
    dark = log_intensity(np.array([[0.0, -1e-4, 1.0]], np.float32))
    assert np.all(np.isfinite(dark)) and dark[0, 0] == dark[0, 1]
    assert dark[0, 2] - dark[0, 0] == pytest.approx(math.log((1 + LOG_FLOOR) / LOG_FLOOR),
                                                    rel=1e-5)


def _moved_then_still(signal: str, gain_at: int | None = None) -> np.ndarray:
    """Which ring fields report a finite time, per frame 1.1-3 s into a run in which the
    texture drifts for 0.5 s (0.3 column a frame, the image of a turn at 0.9 rad/s) from 0.5 s
    and then stands still (and its light halves at frame ``gain_at``); default readout."""
    from ttimpact_ros.processing import FrameProcessor, processor_values

    fields = ["left:90:0:6:12", "left45:45:0:6:12", "left135:135:0:6:12", "right:-90:0:6:12",
              "right45:-45:0:6:12"]
    proc = FrameProcessor(processor_values({"receptive_fields": fields, "interp_signal": signal}))
    tex, pos, finite = _texture(seed=0, contrast=0.4), 0.0, []
    for k in range(300):
        pos += 0.3 if 50 <= k < 100 else 0.0
        img = shift_columns(tex, pos) * (0.5 if gain_at is not None and k >= gain_at else 1.0)
        r = proc.process(k / FPS, _native(img))
        if k >= 160:         # 0.6 s after the stop: three of the products' time constants
            finite.append([math.isfinite(e["time_to_impact_s"]) for e in r.estimates])
    return np.array(finite)


def test_a_texture_that_moved_and_stopped_reads_still_on_the_log_intensity() -> None:
    """The photoreceptor's adaptation leaves the texture's transient decaying in place after
    it stopped, and its derivative ratio reads as a speed (core/interpolation.py,
    :func:`log_intensity`); the log of the input does not change once the image stands."""
    assert not _moved_then_still("log_intensity").any()
    adapted = _moved_then_still("photoreceptor")
    assert adapted.any(axis=1).mean() > 0.5, adapted.mean(axis=0)
    # a change of illumination while it stands is an offset that the mean takes out
    assert not _moved_then_still("log_intensity", gain_at=200).any()


def test_readout_and_its_parameters_are_validated() -> None:
    from ttimpact_ros.processing import processor_values

    with pytest.raises(ValueError, match="readout"):
        processor_values({"readout": "optical_flow"})
    with pytest.raises(ValueError, match="interp_gap_frames"):
        processor_values({"interp_gap_frames": 0})
    with pytest.raises(ValueError, match="interp_min_t"):
        processor_values({"interp_min_t": -1.0})
    for bad in (0, 17, 2.5):
        with pytest.raises(ValueError, match="interp_subwindows"):
            processor_values({"interp_subwindows": bad})
    with pytest.raises(ValueError, match="interp_part_t_factor"):
        processor_values({"interp_part_t_factor": 0.9})
    with pytest.raises(ValueError, match="interp_signal"):
        processor_values({"interp_signal": "lamina"})


def test_the_readout_benchmark_prints_both_readouts() -> None:
    """``ttimpact bench --suite processor``: figures for both readouts (a smoke test; the
    figures themselves are never asserted)."""
    from ttimpact_ros.processing.readout_bench import readout_fps

    r = readout_fps(seconds=0.05)
    assert r["default_readout"] == "interpolation" and set(r["fps"]) == {"interpolation",
                                                                         "energy"}
    assert all(v > 0 for v in r["fps"].values()) and r["ratio_interpolation_to_energy_time"] > 0


def test_the_column_filters_are_the_correlations_they_claim() -> None:
    from scipy.ndimage import correlate1d

    from ttimpact_ros.core.interpolation import DERIVATIVES, _columns

    x = _texture(3)
    for prefilter, deriv1, deriv2 in DERIVATIVES.values():
        taps = [t for t in (prefilter, deriv1, deriv2) if t is not None]
        for t in taps:           # _columns reads a zero centre as antisymmetric
            c = len(t) // 2
            assert np.array_equal(t[:c], -t[:c:-1] if t[c] == 0 else t[:c:-1])
        for got, t in zip(_columns(x, *taps), taps):
            assert np.allclose(got, correlate1d(x, t, axis=-1, mode="wrap"), atol=1e-6)
    p, d1, _ = DERIVATIVES["matched"]
    ramp = np.tile(np.arange(180, dtype=np.float32), (2, 1))
    assert _columns(ramp, d1)[0][0, 90] == pytest.approx(1.0, abs=0.005)   # d/dx of x
    assert float(p.sum()) == pytest.approx(1.0, abs=1e-4)


def test_the_matched_derivative_is_k_times_its_prefilter() -> None:
    from ttimpact_ros.core.interpolation import DERIVATIVES

    p, d1, d2 = DERIVATIVES["matched"]
    n = np.arange(-2, 3)
    for k, tol in ((0.5, 0.004), (1.0, 0.004), (2.0, 0.035)):
        pk = float(np.sum(p * np.cos(k * n)))
        assert float(np.sum(d1 * np.sin(k * n))) / (k * pk) == pytest.approx(1.0, abs=tol)
        assert -float(np.sum(d2 * np.cos(k * n))) / (k * k * pk) == pytest.approx(1.0, abs=0.07)
    # the central difference's response is sin(k), not k: 16 % short at 1 rad/px
    c = DERIVATIVES["central"][1]
    assert float(np.sum(c * np.sin(1.0 * np.arange(-1, 2)))) == pytest.approx(math.sin(1.0))


@pytest.mark.parametrize("settings", [
    InterpolationSettings(derivative="central", displacement_correction=False, subwindows=1),
    MATCHED, dataclasses.replace(MATCHED, subwindows=2, tau_s=0.0),
    dataclasses.replace(MATCHED, skip_horizontal_edges=True)])
def test_the_fused_products_are_the_numpy_ones(settings: InterpolationSettings,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """The numba pass of the per-pixel products and the low-pass (when numba is installed)
    gives the numpy path's rates to float32 rounding."""
    from ttimpact_ros.core import _kernels
    if not _kernels.AVAILABLE:
        pytest.skip("numba is not installed: the numpy path is the only one")
    tex = _texture(seed=5)
    frames = [shift_columns(tex, 0.15 * k) + 0.002 * np.sin(k) for k in range(40)]
    fused = _run(frames, RING, settings=settings)
    monkeypatch.setattr(_kernels, "AVAILABLE", False)
    plain = _run(frames, RING, settings=settings)
    assert np.isnan(fused[:5]).all() and np.isfinite(fused[5:]).all()
    np.testing.assert_allclose(fused[5:], plain[5:], rtol=1e-4, atol=1e-6)


def test_the_pipeline_hands_the_readout_its_world_fixed_input() -> None:
    """``PipelineOutput.intensity``: the frame the photoreceptor took, at the world-fixed
    azimuths when a yaw is given (what :func:`log_intensity` reads), ``None`` for a batch."""
    from ttimpact_ros.core.derotation import yaw_columns
    from ttimpact_ros.core.pipeline import Pipeline

    tex = _texture(contrast=0.4)
    out = Pipeline(algorithm=5).step(tex, 1 / FPS)
    assert out.intensity is not None and np.array_equal(out.intensity, tex)
    yaw = 0.3
    turned = Pipeline(algorithm=5).step(tex, 1 / FPS, yaw_rad=yaw)
    want = np.clip(shift_columns(tex, yaw_columns(yaw, tex.shape[1])), 0.0, 1.0)
    assert turned.shift_cols == pytest.approx(yaw_columns(yaw, tex.shape[1]))
    np.testing.assert_allclose(turned.intensity, want, atol=1e-6)
    assert Pipeline(algorithm=5).step(np.stack([tex, tex]), 1 / FPS).intensity is None


@pytest.mark.parametrize("settings", [InterpolationSettings(), MATCHED,
                                      dataclasses.replace(MATCHED, derivative="central",
                                                          displacement_correction=False,
                                                          subwindows=3)])
def test_the_fused_solve_and_pick_are_the_numpy_ones(settings: InterpolationSettings,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """The two numba passes that turn the windows' mean products into each field's rate and
    t statistic compute the numpy path's expressions: equal to float64 rounding on real
    products, and on the edge cases (no gradient, NaN, a window on the line of travel)."""
    from ttimpact_ros.core import _kernels
    if not _kernels.AVAILABLE:
        pytest.skip("numba is not installed: the numpy path is the only one")
    fields = RING + ["front:0:0:6:12"]
    flow = GradientFlow(parse_receptive_fields(fields), settings)
    tex = _texture(seed=2)
    for k in range(8):
        flow.step(shift_columns(tex, 0.2 * k), 1 / FPS)
    lp = flow._avg.copy()
    lp[0] *= flow._sign
    avg = flow._window_means(lp)
    rng = np.random.default_rng(0)
    cases = [avg, avg * rng.uniform(0.5, 2.0, avg.shape)]
    edge = avg.copy()
    edge[0, 1] = 0.0                         # no gradient
    edge[1, 2] = np.nan                      # a NaN residual
    edge[-1, 0] = -edge[-1, 0]               # a part reading the other way
    cases.append(edge)
    rang = avg.copy()
    rang[0, 1] = -abs(rang[0, 1])            # a mean I_x^2 that a shift rang below 0
    cases.append(rang)
    assert flow._window_sines(avg)[len(RING)] < 0.1   # the front field straddles 0 deg
    fused = [flow._read_windows(a.copy(), 180, 5 / FPS) for a in cases]
    monkeypatch.setattr(_kernels, "AVAILABLE", False)
    plain = [flow._read_windows(a.copy(), 180, 5 / FPS) for a in cases]
    for got, want in zip(fused, plain):
        for f, p in zip(got, want):
            np.testing.assert_allclose(f, p, rtol=1e-12, atol=0.0)
    r, ts = fused[-2]                                        # the edge cases, fused
    assert np.all(np.isfinite(ts)) and np.isfinite(r[1:len(RING)]).all()
    # a negative mean gradient: that window reads nothing (its field may still read a part)
    r, ts = flow._solve(rang, flow._window_sines(rang), 180, 5 / FPS)
    assert np.isnan(r[0]) and ts[0] == 0.0 and np.isfinite(r[1])


def _bar_through_plain_wall(n: int = 120) -> list[np.ndarray]:
    """A faint texture (0.3 % noise, drifting 0.02 columns a frame) with a dark bar sweeping
    through the ``left`` field's window at 1.5 columns a frame in frames 20-40: a near post
    passing in front of a plain wall."""
    rng = np.random.default_rng(1)
    faint = (0.5 + 0.003 * rng.standard_normal((36, 180))).astype(np.float32)
    cols = np.arange(180)
    frames = []
    for k in range(n):
        img = shift_columns(faint, 0.02 * k).copy()
        if 20 <= k <= 40:
            img += (-0.4 * np.exp(-0.5 * ((cols - (100 - 1.5 * (k - 20))) / 1.5) ** 2)
                    ).astype(np.float32)[None, :]
        frames.append(img.astype(np.float32))
    return frames


def test_the_release_forgets_a_gradient_that_left_the_window() -> None:
    """``release_tau_s``: once the bar has left, the window's low-passed ``I_x^2`` (the
    weights of its least squares) falls back towards the plain wall's own within a few tenths
    of a second; without it the bar outweighs the wall by 70x and more for over half a second, since its
    gradients are 1000x the wall's and decay with ``tau_s`` alone."""
    rf = parse_receptive_fields(["left:90:0:6:12"])
    rows, cols = rf[0].window(36, 180)

    def weights(release_tau_s: float) -> np.ndarray:
        flow = GradientFlow(rf, dataclasses.replace(InterpolationSettings(),
                                                    release_tau_s=release_tau_s))
        out = []
        for f in _bar_through_plain_wall():
            flow.step(f, 1 / FPS)
            out.append(np.nan if flow._avg is None else
                       float(flow._avg[1][rows][:, cols].mean()))
        w = np.array(out)
        return w / np.nanmedian(w[8:18])           # in units of the wall's own

    default = InterpolationSettings().release_tau_s
    assert default == 0.05                                      # the processor's default
    plain, released = weights(0.0), weights(default)
    np.testing.assert_array_equal(plain[:21], released[:21])   # nothing left yet: the same
    assert plain[34] > 500 and released[34] > 500               # the bar in the low-pass
    assert plain[30 + 20] > 400 and plain[30 + 60] > 50        # 0.6 s after: still ~70x
    assert released[30 + 20] < 100 and released[30 + 60] < 10
    faster = weights(0.02)                                      # a shorter release: sooner
    assert faster[30 + 20] < 30 and faster[30 + 60] < 6
    assert np.all(released[30:] <= plain[30:] * 1.0001)        # a release only shortens


def test_the_release_keeps_a_drifting_texture_at_its_speed() -> None:
    """A texture with crests every few columns always has one within the release's reach,
    so a drifting texture reads its speed with the release as without it (within 2 %)."""
    tex = _texture()
    frames = [shift_columns(tex, k * 0.2) for k in range(120)]
    plain = _run(frames, RING, settings=dataclasses.replace(
        InterpolationSettings(), release_tau_s=0.0))[-20:].mean(0)
    released = _run(frames, RING, settings=dataclasses.replace(
        InterpolationSettings(), release_tau_s=0.02))[-20:].mean(0)
    np.testing.assert_allclose(released, plain, rtol=0.02)


def test_the_fused_release_is_the_numpy_one(monkeypatch: pytest.MonkeyPatch) -> None:
    """The numba pass's release (each pixel's own low-pass step) gives the numpy path's
    rates on the bar that triggers it."""
    from ttimpact_ros.core import _kernels
    if not _kernels.AVAILABLE:
        pytest.skip("numba is not installed: the numpy path is the only one")
    settings = dataclasses.replace(InterpolationSettings(), release_tau_s=0.02)
    frames = _bar_through_plain_wall()
    fields = ["left:90:0:6:12", "left67:67.5:0:6:12"]
    flow = GradientFlow(parse_receptive_fields(fields), settings)
    fused = []
    for f in frames:
        fused.append(flow.step(f, 1 / FPS)[0])
    lp = flow._avg.copy()
    monkeypatch.setattr(_kernels, "AVAILABLE", False)
    flow = GradientFlow(parse_receptive_fields(fields), settings)
    plain = [flow.step(f, 1 / FPS)[0] for f in frames]
    np.testing.assert_allclose(np.array(fused)[5:], np.array(plain)[5:], rtol=1e-4, atol=1e-6)
    # both released (a pixel's float32 rounding may tip one of its tests the other way: each
    # map agrees on average to a thousandth of its largest value)
    unreleased = GradientFlow(parse_receptive_fields(fields), dataclasses.replace(
        InterpolationSettings(), release_tau_s=0.0))
    for f in frames:
        unreleased.step(f, 1 / FPS)
    scale = np.abs(lp).max(axis=(1, 2), keepdims=True)
    assert np.all(np.abs(lp - flow._avg).mean(axis=(1, 2)) < 1e-3 * scale.ravel())
    assert np.abs(unreleased._avg[1] - lp[1]).max() > 0.01 * scale[1].max()


@pytest.mark.parametrize("bad", [dict(release_tau_s=-0.1), dict(release_ratio=-1.0),
                                 dict(release_tau_s=math.inf), dict(release_ratio=1.5)])
def test_the_release_settings_are_checked(bad: dict) -> None:
    name = next(iter(bad))
    with pytest.raises(ValueError, match=name):
        InterpolationSettings(**bad)

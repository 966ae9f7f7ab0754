"""Head-on and oblique drives at one wall, to judge the frontal field (``ttimpact frontal``).

A drive: a room as the benchmark's (:mod:`ttimpact_ros.sim.courses`: photographed walls, a
photographed floor, ceiling fixtures on a grid) with one 4 m wide panel crossing the heading
:data:`WALL_MM` ahead, square to it (0 deg) or turned by 45 deg, of one texture family of the
benchmark (``bark``, ``photo``, ``fabric``, ``uniform``), at an overall brightness of the
benchmark's range (:data:`BRIGHTNESS`: its lowest, middle and highest draw). The robot stands
:data:`STILL_S` (a still camera, the first frames after the start included), then drives
straight at :data:`CRUISE_M_S` until its :data:`BODY_MM` body touches the wall; the truth is
``L / v`` along the heading at the camera's height. Per frame the frontal field's seconds
and level are recorded, through the whole :class:`FrameProcessor` (so what is judged is what
the processor publishes).

Scores per drive (:func:`score`): the frames moving with truth in [0.5, 4] s and their share
within 25 %; the false alarms (WARNING or ALERT while the truth is over twice
``level_warning_s``); the still frames' CLEAR share; whether a WARNING came before the truth
fell under 1 s.

The same for what a robot's controller reads (``considered_*``, when the drive recorded every
field): the fields within the example controller's field of regard
(:data:`CONSIDERED_DEG`), each judged on its own truth (the range along its ray over the
speed; ``ahead``: along the heading). A drive is *warned in time* when one of them read
WARNING or above, with its own truth at most twice ``level_warning_s`` (a warning of this
wall, not of the room), before the truth along the heading fell under 1 s; its false alarms
are its field-frames at WARNING or above whose own truth is over twice ``level_warning_s``.
"""
from __future__ import annotations

import math
import types
from typing import Any, Callable, Iterable, Mapping

import numpy as np
from scipy.ndimage import gaussian_filter

from ttimpact_ros.core.geometry import N_COLS, N_ROWS
from ttimpact_ros.core.pipeline import Pipeline
from ttimpact_ros.core.receptive_field import parse_receptive_fields
from ttimpact_ros.evaluate.closed_loop.episode import Renderer
from ttimpact_ros.evaluate.closed_loop.robot import Unicycle
from ttimpact_ros.processing.avoidance import AvoidanceConfig
from ttimpact_ros.processing.estimation import LEVEL_CLEAR, LEVEL_WARNING
from ttimpact_ros.processing.frame_processor import FrameProcessor
from ttimpact_ros.processing.processor_schema import processor_values
from ttimpact_ros.sim.camera import PanoramicCamera
from ttimpact_ros.sim.clearance import clearance_mm
from ttimpact_ros.sim.courses import (TEXTURE_FAMILIES, AvoidWorld, _room, _surface_texture,
                                      even_lights)
from ttimpact_ros.sim.motion import Pose2D
from ttimpact_ros.sim.scene import Panel, Scene

__all__ = ["ANGLES_DEG", "BRIGHTNESS", "CONSIDERED_DEG", "brightness_constancy", "drive",
           "render_drive", "run_grid", "score", "summarise", "wall_world"]

FPS, STILL_S, CRUISE_M_S, BODY_MM = 100.0, 2.0, 0.25, 150.0
#: Distance (mm) from the start to the wall along the heading: 12 s at the cruise speed.
WALL_MM: float = 3000.0
#: Wall angles (deg between the wall's normal and the heading).
ANGLES_DEG: tuple[float, ...] = (0.0, 45.0)
#: Overall brightness (the benchmark draws 0.5-1.4 of its reference irradiance).
BRIGHTNESS: tuple[float, ...] = (0.5, 1.0, 1.4)
#: Truth range (s) of the accuracy score, and the true time a warning must come before.
SCORED_S: tuple[float, float] = (0.5, 4.0)
WARN_BEFORE_S: float = 1.0
#: The still frames scored from this time on (s): the frontal readout has no baseline before
#: its longest (0.4 s) has passed, and reads UNKNOWN there.
STILL_SCORED_FROM_S: float = 1.0
#: The fields a controller considers (deg either side of the heading): the example
#: controller's ``field_of_regard_deg`` (processing/avoidance.py AvoidanceConfig).
CONSIDERED_DEG: float = AvoidanceConfig().field_of_regard_deg


def wall_world(texture: str, angle_deg: float, brightness: float, seed: int,
               index: int = 0) -> AvoidWorld:
    """The drive's world (module docstring); ``seed``/``index`` draw the textures (the
    wall's, the room's) from ``default_rng([seed, index, 24])``."""
    if texture not in TEXTURE_FAMILIES:
        raise ValueError(f"unknown texture {texture!r} (known: {', '.join(TEXTURE_FAMILIES)})")
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, int(index), 24])
    room = _room(rng, -1500.0, WALL_MM + 3000.0, -3000.0, 3000.0, 3500.0)
    a = math.radians(float(angle_deg))
    half = 2000.0
    # the wall's line through (WALL_MM, 0), its normal turned by the angle from -x
    dx, dy = math.sin(a), math.cos(a)
    height = 2200.0
    tex = _surface_texture(texture, rng, (2.0 * half, height), wrap=False)
    wall = Panel(WALL_MM - half * dx, -half * dy, WALL_MM + half * dx, half * dy, 0.0, height,
                 tex, name="wall")
    lights, ref = even_lights(room, (-1500.0, 1500.0), WALL_MM / 2.0)
    scene = Scene(room=room, panels=(wall,), lights=lights, ambient=0.2,
                  irradiance_scale=float(brightness) / ref, shadows=False,
                  lightmap_mm={"cylinder": 20.0, "panel": 20.0, "wall": 250.0, "floor": 100.0},
                  name=f"frontal-{texture}-{angle_deg:g}deg-b{brightness:g}(seed={seed})")
    return AvoidWorld(int(seed), int(index), "frontal", scene, Pose2D(0.0, 0.0, 0.0),
                      (WALL_MM, 0.0), (texture,),
                      {"brightness": float(brightness), "angle_deg": float(angle_deg)})


def render_drive(world: AvoidWorld, oversample: tuple[int, int] | None = None
                 ) -> types.SimpleNamespace:
    """The raw frames (uint16), times, yaws and truths of the drive in ``world``;
    ``oversample``: the camera's supersampling (:class:`PanoramicCamera`; None: its
    default, the benchmark's). ``truth_s`` is along the heading; ``ray_truth_s`` (frames x
    rays) along each ray of ``ray_azimuth_deg`` (the default fields' azimuths)."""
    height = float(PanoramicCamera().height_mm)
    ren = Renderer(world)
    if oversample is not None:
        ren.camera = PanoramicCamera(oversample=oversample)
    rays = sorted({float(rf.azimuth_deg) for rf in
                   parse_receptive_fields(processor_values()["receptive_fields"])})
    rob = Unicycle(0.0, 0.0, 0.0, max_accel_m_s2=1.0)
    frames, t_s, truth, ray_truth = [], [], [], []
    k = 0
    while float(clearance_mm(world.scene, rob.x_mm, rob.y_mm)) >= BODY_MM:
        t = k / FPS
        frames.append(ren.capture(rob.pose, t, k))
        v = rob.v_m_s * 1000.0
        head = math.degrees(rob.heading_rad)
        L = world.scene.range_at(rob.x_mm, rob.y_mm, head, height)
        t_s.append(t)
        truth.append(L / v if v > 0 else math.inf)
        ray_truth.append([world.scene.range_at(rob.x_mm, rob.y_mm, head + a, height) / v
                          if v > 0 else math.inf for a in rays])
        rob.step(CRUISE_M_S if t >= STILL_S else 0.0, 0.0, 1.0 / FPS)
        k += 1
    return types.SimpleNamespace(frames=np.array(frames), t_s=np.array(t_s),
                                 truth_s=np.array(truth), yaw_rad=np.zeros(len(t_s)),
                                 ray_azimuth_deg=np.array(rays),
                                 ray_truth_s=np.array(ray_truth).reshape(len(t_s), len(rays)))


def drive(recorded: types.SimpleNamespace, params: Mapping[str, Any], field: str = "ahead"
          ) -> types.SimpleNamespace:
    """Field ``field``'s seconds and levels over a rendered drive, through a
    :class:`FrameProcessor` of processor parameters ``params`` (over the defaults); with
    ``considered_level`` / ``considered_truth_s`` (frames x fields) the levels and own truths
    of the fields within :data:`CONSIDERED_DEG` when the drive has its rays' truths (a
    looming field's truth is the heading's; a field whose azimuth has no ray is left out)."""
    proc = FrameProcessor(processor_values(dict(params)))
    rays = getattr(recorded, "ray_azimuth_deg", None)
    cols: dict[str, int | None] = {}
    if rays is not None:
        for rf in proc.receptive_fields:
            if abs(rf.azimuth_deg) > CONSIDERED_DEG:
                continue
            ray = np.flatnonzero(np.isclose(rays, rf.azimuth_deg))
            if not rf.needs_translational_flow:
                cols[rf.name] = None                    # looming: along the heading
            elif ray.size:
                cols[rf.name] = int(ray[0])
    tti, level, conf, levels = [], [], [], []
    for t, raw, yaw in zip(recorded.t_s, recorded.frames, recorded.yaw_rad):
        res = proc.process(float(t), raw, yaw_rad=float(yaw))
        by_name = {e["receptive_field"]: e for e in res.estimates}
        est = by_name[field]
        tti.append(est["time_to_impact_s"])
        level.append(est["level"])
        conf.append(est["confidence"])
        levels.append([by_name[n]["level"] for n in cols])
    out = types.SimpleNamespace(t_s=recorded.t_s, truth_s=recorded.truth_s,
                                tti_s=np.array(tti), level=np.array(level),
                                confidence=np.array(conf))
    if cols:
        out.considered = list(cols)
        out.considered_level = np.array(levels).reshape(len(recorded.t_s), len(cols))
        out.considered_truth_s = np.stack(
            [recorded.truth_s if c is None else recorded.ray_truth_s[:, c]
             for c in cols.values()], axis=1)
    return out


def score(run: types.SimpleNamespace, level_warning_s: float = 2.0) -> dict[str, Any]:
    """The drive's scores (module docstring)."""
    moving = run.t_s >= STILL_S
    T, E, lv = run.truth_s, run.tti_s, run.level
    inside = moving & (T >= SCORED_S[0]) & (T <= SCORED_S[1])
    within = np.abs(E[inside] - T[inside]) <= 0.25 * T[inside]
    far = T > 2.0 * level_warning_s                   # the still frames' truth is +inf
    alarms = lv[far] >= LEVEL_WARNING
    warned = moving & (lv >= LEVEL_WARNING) & (T >= WARN_BEFORE_S)
    still = ~moving & (run.t_s >= STILL_SCORED_FROM_S)
    out = {"frames_scored": int(inside.sum()),
           "within_25pct": float(within.mean()) if within.size else math.nan,
           "finite": float(np.isfinite(E[inside]).mean()) if inside.any() else math.nan,
           "unknown": float(np.isnan(E[inside]).mean()) if inside.any() else math.nan,
           "frames_far": int(far.sum()), "false_alarms": int(alarms.sum()),
           "false_alarm_rate": float(alarms.mean()) if alarms.size else math.nan,
           "still_frames": int(still.sum()),
           "still_clear": float(np.mean(lv[still] == LEVEL_CLEAR)) if still.any() else math.nan,
           "still_no_warning": float(np.mean(lv[still] < LEVEL_WARNING)) if still.any()
           else math.nan,
           "warned_before_1s": bool(warned.any()),
           "first_warning_truth_s": float(T[warned][0]) if warned.any() else math.nan}
    if getattr(run, "considered_level", None) is not None:
        cl, ct = run.considered_level, run.considered_truth_s
        warning = cl >= LEVEL_WARNING
        own_far = ct > 2.0 * level_warning_s            # NaN-free: the truths are ranges / v
        true_warning = (warning & ~own_far).any(axis=1) & moving & (T >= WARN_BEFORE_S)
        out.update({
            "considered_fields": list(run.considered),
            "considered_frames_far": int(own_far.sum()),
            "considered_false_alarms": int((warning & own_far).sum()),
            "considered_false_alarm_rate": float((warning & own_far).sum() / own_far.sum())
            if own_far.any() else math.nan,
            "considered_warned_before_1s": bool(true_warning.any()),
            "considered_first_warning_truth_s": float(T[true_warning][0])
            if true_warning.any() else math.nan})
    return out


def summarise(rows: Iterable[Mapping[str, Any]], key: Callable[[Mapping[str, Any]], str]
              ) -> dict[str, dict[str, Any]]:
    """Pooled scores per group ``key(row)``: frame-weighted shares and the drives warned."""
    groups: dict[str, list[Mapping[str, Any]]] = {}
    for r in rows:
        groups.setdefault(key(r), []).append(r)
    out = {}
    for name, rs in groups.items():
        n_in = sum(r["frames_scored"] for r in rs)
        n_far = sum(r["frames_far"] for r in rs)
        n_still = sum(r["still_frames"] for r in rs)
        out[name] = {
            "drives": len(rs), "frames_scored": n_in,
            "within_25pct": _pooled(rs, "within_25pct", "frames_scored"),
            "unknown": _pooled(rs, "unknown", "frames_scored"),
            "false_alarm_rate": sum(r["false_alarms"] for r in rs) / n_far if n_far else math.nan,
            "still_clear": _pooled(rs, "still_clear", "still_frames") if n_still else math.nan,
            "still_no_warning": _pooled(rs, "still_no_warning", "still_frames")
            if n_still and all("still_no_warning" in r for r in rs) else math.nan,
            "warned_before_1s": sum(bool(r["warned_before_1s"]) for r in rs)}
        if all("considered_warned_before_1s" in r for r in rs):
            n_cfar = sum(r["considered_frames_far"] for r in rs)
            out[name].update({
                "considered_false_alarm_rate":
                    sum(r["considered_false_alarms"] for r in rs) / n_cfar if n_cfar
                    else math.nan,
                "considered_warned_before_1s":
                    sum(bool(r["considered_warned_before_1s"]) for r in rs)})
    return out


def _pooled(rows: list[Mapping[str, Any]], share: str, weight: str) -> float:
    w = sum(r[weight] for r in rows if not math.isnan(r[share]))
    return sum(r[share] * r[weight] for r in rows if not math.isnan(r[share])) / w \
        if w else math.nan


def run_grid(seeds: Iterable[int], methods: Mapping[str, Mapping[str, Any]], *,
             cameras: Mapping[str, tuple[int, int] | None] | None = None,
             textures: Iterable[str] = TEXTURE_FAMILIES, angles_deg: Iterable[float] = ANGLES_DEG,
             brightness: Iterable[float] = BRIGHTNESS,
             log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Every drive of the grid (textures x angles x brightness x seeds), rendered once per
    camera (name -> its supersampling, None: the benchmark's; default that one alone) and
    read by each method (``"name"`` -> processor parameters over the defaults; a method named
    ``"name@camera"`` runs on that camera only, a plain name on every camera): the
    per-drive scores and their summaries per method (``"name@camera"``) and texture, angle
    or brightness."""
    cameras = {"default": None} if cameras is None else dict(cameras)
    runs = [(f"{m.split('@')[0]}@{cam}", params, cam) for m, params in methods.items()
            for cam in cameras if "@" not in m or m.split("@")[1] == cam]
    rows = []
    for seed in seeds:
        for tex in textures:
            for ang in angles_deg:
                for b in brightness:
                    recs = {cam: render_drive(wall_world(tex, ang, b, seed), os)
                            for cam, os in cameras.items()}
                    for name, params, cam in runs:
                        sc = score(drive(recs[cam], params))
                        rows.append({"method": name, "texture": tex, "angle_deg": ang,
                                     "brightness": b, "seed": seed, **sc})
                        if log is not None:
                            log(f"{name} {tex} {ang:g} deg b{b:g} s{seed}: within "
                                f"{sc['within_25pct']:.2f} false {sc['false_alarm_rate']:.3f} "
                                f"still {sc['still_clear']:.2f} considered warned "
                                f"{sc.get('considered_warned_before_1s')} false "
                                f"{sc.get('considered_false_alarm_rate', math.nan):.3f}")
    out: dict[str, Any] = {"drives": rows, "summary": {}}
    for name, _, _ in runs:
        mine = [r for r in rows if r["method"] == name]
        out["summary"][name] = {
            "texture": summarise(mine, lambda r: r["texture"]),
            "texture_angle": summarise(mine, lambda r: f"{r['texture']} {r['angle_deg']:g}"),
            "brightness": summarise(mine, lambda r: f"{r['brightness']:g}"),
            "all": summarise(mine, lambda r: "all")["all"]}
    return out


# -- brightness constancy, stage by stage ------------------------------------------------------
#: Stage outputs tested by :func:`brightness_constancy` (the input as a log intensity).
CONSTANCY_STAGES: tuple[str, ...] = ("input_log", "photoreceptor", "lamina")


def _constancy_frame(tex: np.ndarray, shift_px: float, gain: float) -> np.ndarray:
    """A 36 x 180 working image sampled from the 8x wider texture ``tex`` shifted by
    ``shift_px`` working pixels, times ``gain``."""
    width = tex.shape[1]
    x = (np.arange(N_COLS) + shift_px) * (width / N_COLS)
    out = np.stack([np.interp(x, np.arange(width), row, period=width) for row in tex])
    return (gain * out).astype(np.float32)


def _constancy_run(tex: np.ndarray, shifts: np.ndarray, gains: np.ndarray, dt: float
                   ) -> list[dict[str, np.ndarray]]:
    pipe = Pipeline(5, {})
    outs = []
    for s, g in zip(shifts, gains):
        frame = _constancy_frame(tex, float(s), float(g))
        st = pipe.step(frame, dt, stages=True).stages
        out = {k: np.array(st[k], np.float64) for k in CONSTANCY_STAGES if k in st}
        out["input_log"] = np.log(frame.astype(np.float64))
        outs.append(out)
    return outs


def _shifted(img: np.ndarray, d: float) -> np.ndarray:
    x = np.arange(img.shape[1]) + d
    return np.stack([np.interp(x, np.arange(img.shape[1]), r, period=img.shape[1]) for r in img])


def brightness_constancy(seed: int = 3) -> dict[str, dict[str, float]]:
    """Does each stage's output obey ``I(x + u, t + D) = I(x, t)``? #5's pipeline at 100 Hz on
    a random texture (log contrast about 0.14), two tests (docs/results/closed_loop.md, "The frontal cone"):

    * a still camera whose brightness steps by x1.5 after 2 s: the output's change 0.1 s and
      0.5 s after the step over its spatial std (the input's log: its mean removed, the gain
      being an offset there);
    * a translation of 0.1 px a frame for 2 s, then 0.2 px: the residual of the constancy
      over 10 frames over the change the motion makes, steady and after the speed change,
      and the output's contrast after over before.
    """
    rng = np.random.default_rng(seed)
    tex = gaussian_filter(rng.random((N_ROWS, 8 * N_COLS)), (1.0, 8.0), mode="wrap")
    tex = 0.2 + 0.4 * (tex - tex.min()) / (tex.max() - tex.min())
    n, step, dt, lag = 300, 200, 0.01, 10
    still = _constancy_run(tex, np.zeros(n), np.r_[np.ones(step), np.full(n - step, 1.5)], dt)
    shifts = np.r_[np.arange(step) * 0.1, step * 0.1 + np.arange(1, n - step + 1) * 0.2]
    moving = _constancy_run(tex, shifts, np.ones(n), dt)
    out = {}
    for k in CONSTANCY_STAGES:
        ref = still[step - 1][k]
        sd = float(ref.std())

        def change(i: int) -> float:
            d = still[i][k] - ref
            d = d - d.mean() if k == "input_log" else d
            return float(np.sqrt(np.mean(d ** 2)) / sd)

        def residual(i: int, u: float) -> float:
            new, old = moving[i + lag][k], moving[i][k]
            return float(np.sqrt(np.mean((new - _shifted(old, u)) ** 2))
                         / np.sqrt(np.mean((new - old) ** 2)))

        out[k] = {"spatial_std": sd, "still_step_0.1s": change(step + 10),
                  "still_step_0.5s": change(step + 50),
                  "translation_steady": residual(150, lag * 0.1),
                  "translation_after_speed_change": residual(260, lag * 0.2),
                  "contrast_2x_over_1x": float(moving[290][k].std() / moving[190][k].std())}
    return out

"""Scene families: small rail-recording grids that differ from the paper's in what matters
for generalisation, and their per-family evaluation.

A *family* is the paper's rail experiment (:class:`ttimpact_ros.sim.experiment.RailRecording`:
the same geometry, rail profile, clip, ground truth ``t_I = L / v`` and three Table 2
backgrounds per configuration) with one thing changed:

=============  ===================================================================  ========
family         what differs from the paper's recordings                             split
=============  ===================================================================  ========
``grass``      the target's print is scikit-image's ``grass`` photograph            tune
``pink``       a 1/f ("pink") random texture on the target                          tune
``dim3``       0.3x the light (sensor exposure 0.3)                                 tune
``near200``    every time to impact at L = 200 mm (Table 3's 200 mm row)            tune
``brick``      the target's print is the ``brick`` photograph                       held out
``ridges``     vertical sinusoidal ridges, 40.4 mm period (7 around the pipe):      held out
               5.8 deg at 400 mm ... 2.3 deg at 1000 mm, at the 2 deg sampling's
               Nyquist period (4 deg) and beyond: aliasing
``coarse``     smooth blobs (Gaussian-filtered noise, sigma 25 mm): little energy   held out
               at the receptive field's scale
``dim10``      0.1x the light (exposure 0.1): 10x less than the paper's             held out
``noise2x``    twice the sensor noise at the same mean signal                       held out
``far800``     L = 800 mm (Table 3's 800 mm row: 3.1-9.4 s)                         held out
``short3s``    the clip starts 3 s before the target enters the receptive field     held out
               (from a cold start, mid-motion): 3 s of motion before the target
               instead of the paper's 6 s of adaptation
=============  ===================================================================  ========

Every synthetic texture has the *same mean and RMS grey level* as the bark stand-in (the
``gravel`` photograph the paper-grid target carries), printed through the same ink model
(:func:`ttimpact_ros.sim.textures.print_reflectance`), so a family changes the texture's
spectrum, not its contrast. The families with the bark target, the fabric and a Table 3
configuration share the paper grid's lit scene; only ``exposure`` and ``noise`` change the
sensor (:func:`family_sensor`: ``noise`` k keeps the mean digital value and multiplies shot
and read noise by k, as ``test_processing_still_camera`` does).

Unless a family says otherwise its configurations are the quick grid's (one Table 3 entry
per time to impact, L = 400-1000 mm, the shortest recording), each against black, middle
grey and white: 21 recordings, ~34,000 frames. ``quick=True`` keeps every other TTI group
plus the longest, on black and white (6-8 recordings; the same recordings, so the same
cache entries).

Built from the simulator's public primitives without changing :mod:`ttimpact_ros.sim`
(whose source digest keys the paper grid's frame cache). :class:`FamilyRecording` is a
:class:`RailRecording` with the family's fields, so its ``repr`` -- the frame cache key of
:func:`ttimpact_ros.evaluate.frames.recording_key` -- covers the texture, exposure and
noise; it also carries :func:`texture_version`, a digest of the source of the code that
makes the frames (textures, scene, sensor), so a change there never serves stale frames.

Per family (:func:`evaluate_family`): the paper's statistics (Gadj, Spearman rho, overlap,
separation; :func:`ttimpact_ros.evaluate.fitness.statistics`), whether the median target
response falls monotonically with TTI, the stationary CLEAR rate (the last 50 frames of
each recording -- the camera has stood still 0.5 s -- through the processor's estimator
with the calibration chosen, ``auto`` = the one shipped for the algorithm), and per-frame
accuracy where the ground truth is defined: the frames in which the target covers the whole
receptive field (truth ``L / v``), estimate within +/-25 %, and the estimate at the target
peak (what the calibration is fitted to).
"""
from __future__ import annotations

import dataclasses
import hashlib
import inspect
import math
import os
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from ttimpact_ros.core import statistics as st
from ttimpact_ros.core.calibration import LogisticCalibration, fit_logistic
from ttimpact_ros.core.interpolation import rate_to_tti
from ttimpact_ros.core.receptive_field import (BaseReceptiveField, ReceptiveField,
                                               paper_receptive_field, parse_receptive_fields)
from ttimpact_ros.core.responses import segment_response
from ttimpact_ros.processing.estimation import (LEVEL_CLEAR, Estimator, level_of,
                                                level_thresholds, resolve_calibration)
from ttimpact_ros.processing.processor_schema import processor_values
from ttimpact_ros.processing.readouts import InterpolationReadout, readout_class
from ttimpact_ros.sim.experiment import (TABLE3, Background, RailRecording,
                                         background_by_name, quick_grid)
from ttimpact_ros.sim.scene import Scene
from ttimpact_ros.sim.sensor import SensorModel
from ttimpact_ros.sim.textures import AlbedoMap, bark_skin, photo, print_reflectance
from ttimpact_ros.sim.worlds import PAPER_GEOMETRY, paper_scene

from .fitness import GridEvaluation, Responses, fixed_for_groups, statistics
from .frames import SEGMENTS

__all__ = [
    "FAMILIES", "FAMILY_BACKGROUNDS", "HELD_OUT", "TOLERANCE", "TUNED_ON",
    "Family", "FamilyRecording", "calibration_for", "evaluate_families", "evaluate_family",
    "family_by_name", "family_evaluation", "family_sensor", "family_scene", "fit_calibration",
    "seconds_metrics",
    "target_skin", "texture_version",
]

#: Backgrounds of every family (Table 2's darkest, a middle and the brightest), as the quick
#: grid's: three per configuration, so Spearman's rho is defined.
FAMILY_BACKGROUNDS: tuple[str, ...] = ("black", "middle grey", "white")
QUICK_BACKGROUNDS: tuple[str, ...] = ("black", "white")
#: Per-frame accuracy tolerance (relative), as ``ttimpact accuracy``'s ``within_25pct``.
TOLERANCE: float = 0.25


#: The target's skin: circumference of the paper's 90 mm pipe and its 1200 mm height.
_CIRC_MM: float = 2.0 * math.pi * PAPER_GEOMETRY["target_radius_mm"]
_HEIGHT_MM: float = PAPER_GEOMETRY["target_height_mm"]
#: Texel of the synthetic skins (mm): 1 mm resolves the 40 mm ridges 40x.
_SYNTH_TEXEL_MM: float = 1.0


# ============================================================================ textures
@lru_cache(maxsize=1)
def _bark_grey_stats() -> tuple[float, float]:
    """Mean and standard deviation of the bark stand-in's grey (sRGB) levels: the
    ``gravel`` photograph the paper-grid target is printed with."""
    g = np.asarray(photo("gravel"), np.float64)
    return float(g.mean()), float(g.std())


def _spectral_noise(rows: int, cols: int, rng: np.random.Generator, transfer) -> np.ndarray:
    """White noise shaped by ``transfer(f)`` (f: radial spatial frequency, cycles/texel) on a
    periodic grid: the texture wraps around the pipe without a seam."""
    white = rng.standard_normal((rows, cols))
    fy = np.fft.fftfreq(rows)[:, None]
    fx = np.fft.rfftfreq(cols)[None, :]
    f = np.hypot(fx, fy)
    spec = np.fft.rfft2(white) * transfer(f)
    spec[0, 0] = 0.0
    return np.fft.irfft2(spec, s=(rows, cols))


def _print_grey(z: np.ndarray) -> AlbedoMap:
    """A zero-mean pattern scaled to the bark print's grey mean and RMS, printed like it."""
    mean, std = _bark_grey_stats()
    s = float(z.std())
    g = mean + std * (z - z.mean()) / (s if s > 0 else 1.0)
    grey = np.clip(g, 0.0, 1.0)
    rows, cols = grey.shape
    return AlbedoMap(print_reflectance(grey).astype(np.float32), _CIRC_MM / cols,
                     _HEIGHT_MM / rows)


@lru_cache(maxsize=8)
def target_skin(texture: str, seed: int = 0) -> AlbedoMap:
    """The target's skin for a texture code.

    ``"bark"`` (the paper grid's), ``"photo:NAME"`` (a bundled photograph printed like the
    bark, :data:`ttimpact_ros.sim.textures.PHOTOS`), ``"ridges:PERIOD_MM"`` (vertical
    sinusoidal ridges, a whole number of periods around the pipe), ``"coarse:SIGMA_MM"``
    (white noise under a Gaussian of that standard deviation), ``"pink"`` (1/f amplitude
    spectrum). Synthetic skins share the bark print's grey mean and RMS; row 0 is the
    floor end, the ``u`` axis wraps."""
    kind, _, arg = texture.partition(":")
    if kind == "bark" and not arg:
        return bark_skin(circumference_mm=_CIRC_MM, height_mm=_HEIGHT_MM)
    if kind == "photo":
        return bark_skin(circumference_mm=_CIRC_MM, height_mm=_HEIGHT_MM, photo_name=arg)
    cols = int(round(_CIRC_MM / _SYNTH_TEXEL_MM))
    rows = int(round(_HEIGHT_MM / _SYNTH_TEXEL_MM))
    rng = np.random.default_rng([int(seed), int.from_bytes(texture.encode()[:8], "little")])
    try:
        value = float(arg) if arg else math.nan
    except ValueError:
        value = math.nan
    if kind == "ridges" and value > 0:
        n = max(1, int(round(_CIRC_MM / value)))
        u = (np.arange(cols) + 0.5) / cols
        return _print_grey(np.tile(np.cos(2.0 * math.pi * n * u), (rows, 1)))
    if kind == "coarse" and value > 0:
        sig = value / _SYNTH_TEXEL_MM
        return _print_grey(_spectral_noise(
            rows, cols, rng, lambda f: np.exp(-2.0 * (math.pi * sig * f) ** 2)))
    if kind == "pink" and not arg:
        f0 = 1.0 / cols                        # the pipe's circumference: the lowest frequency
        return _print_grey(_spectral_noise(rows, cols, rng,
                                           lambda f: 1.0 / np.maximum(f, f0)))
    raise ValueError(f"unknown target texture {texture!r}: bark, photo:NAME, "
                     "ridges:PERIOD_MM, coarse:SIGMA_MM or pink")


@lru_cache(maxsize=2)
def family_scene(background_intensity: float, *, seed: int = 0, target_texture: str = "bark",
                 target_x_mm: float = PAPER_GEOMETRY["target_x_mm"]) -> Scene:
    """:func:`ttimpact_ros.sim.worlds.paper_scene` with the target's skin replaced (cached).

    Only the pipe's albedo changes: its geometry, lighting and shadows, the fabric and the lab
    stay the paper's (the light maps are keyed by geometry, so they are shared)."""
    base = paper_scene(float(background_intensity), seed=seed, target_x_mm=target_x_mm)
    if target_texture == "bark":
        return base
    pipe = base.cylinders[0]
    skin = target_skin(target_texture, seed)
    return dataclasses.replace(base, cylinders=(dataclasses.replace(pipe, albedo=skin),)
                               + tuple(base.cylinders[1:]),
                               name=f"{base.name}+{target_texture}")


def family_sensor(exposure: float = 1.0, noise: float = 1.0) -> SensorModel:
    """The default sensor at ``exposure`` (relative light), its noise multiplied by ``noise``
    at the same mean digital value: ``noise**2`` times fewer electrons at ``noise**2`` times
    less gain multiplies the shot noise by ``noise``, and the read noise (in electrons)
    divided by ``noise`` is ``noise`` times more digital numbers."""
    if not (exposure > 0 and noise > 0):
        raise ValueError(f"exposure and noise must be > 0, got {exposure}, {noise}")
    base = SensorModel()
    k = noise * noise
    return SensorModel(exposure=float(exposure), electrons_per_unit=base.electrons_per_unit / k,
                       gain_e_per_dn=base.gain_e_per_dn / k,
                       read_noise_e=base.read_noise_e / noise)


def texture_version() -> str:
    """Digest of the code that makes a family's frames (textures, scene, sensor, recording):
    part of every family recording's cache key, so changing it never serves stale frames
    (the evaluation code below it is not included: editing it keeps the cache)."""
    global _TEXTURE_VERSION
    if _TEXTURE_VERSION is None:
        h = hashlib.sha256()
        for obj in (_bark_grey_stats, _spectral_noise, _print_grey, target_skin, family_scene,
                    family_sensor, FamilyRecording):
            h.update(inspect.getsource(obj).encode())
        _TEXTURE_VERSION = h.hexdigest()[:12]
    return _TEXTURE_VERSION


_TEXTURE_VERSION: str | None = None


# ============================================================================ recordings
@dataclass(frozen=True)
class FamilyRecording(RailRecording):
    """A rail recording of a family: the paper's, with the family's target texture, light and
    sensor noise. ``family`` prefixes the name (unique across families)."""

    family: str = ""
    target_texture: str = "bark"
    exposure: float = 1.0
    noise: float = 1.0

    def __post_init__(self) -> None:
        super().__post_init__()
        target_skin(self.target_texture, self.seed)   # ValueError for an unknown texture now
        family_sensor(self.exposure, self.noise)

    def __repr__(self) -> str:
        # The frame-cache key is this repr: the dataclass fields and the texture code version.
        fields = ", ".join(f"{f.name}={getattr(self, f.name)!r}"
                           for f in dataclasses.fields(self))
        return f"FamilyRecording({fields}, texture_version={texture_version()!r})"

    @property
    def name(self) -> str:
        return f"{self.family}_{RailRecording.name.fget(self)}"   # type: ignore[attr-defined]

    def scene(self, **kw: Any) -> Scene:
        if kw:
            raise ValueError("a family recording's scene takes no options")
        return family_scene(self.background.intensity, seed=self.seed,
                            target_texture=self.target_texture, target_x_mm=self.target_x_mm)

    def simulation(self, *, camera=None, sensor: SensorModel | None = None,
                   noise: bool = True, scene_kw: dict | None = None):
        return super().simulation(camera=camera, noise=noise, scene_kw=scene_kw,
                                  sensor=sensor if sensor is not None else family_sensor(
                                      self.exposure, self.noise))


#: One configuration: (distance mm, rail velocity mm/s, decimated, Table 3 TTI s).
Config = tuple[float, float, bool, float]


def _quick_configs() -> tuple[Config, ...]:
    """The quick grid's configurations: one Table 3 entry per TTI, its shortest recording."""
    first = background_by_name(FAMILY_BACKGROUNDS[0])
    return tuple((r.distance_mm, r.rail_velocity_mm_s, r.decimated, float(r.tti_table_s))
                 for r in quick_grid() if r.background == first)


def _table3_row(distance_mm: float) -> tuple[Config, ...]:
    return tuple((e.distance_mm, e.rail_velocity_mm_s, e.decimated, e.tti_s) for e in TABLE3
                 if e.distance_mm == distance_mm)


@dataclass(frozen=True)
class Family:
    """A named family of recordings (module docstring)."""

    name: str
    description: str
    axis: str                            #: what it varies: texture, lighting, noise, ...
    configs: tuple[Config, ...]
    target_texture: str = "bark"
    exposure: float = 1.0
    noise: float = 1.0
    adaptation_s: float = 6.0
    backgrounds: tuple[str, ...] = FAMILY_BACKGROUNDS
    #: Rail geometry (the paper's unless a small test family shortens the run).
    travel_mm: float = PAPER_GEOMETRY["travel_mm"]
    target_x_mm: float = PAPER_GEOMETRY["target_x_mm"]
    post_s: float = 1.0

    def recordings(self, *, quick: bool = False, seed: int = 0) -> list[FamilyRecording]:
        """The family's recordings, background-major (consecutive ones share a lit scene);
        ``quick``: every other TTI group and the longest, on black and white."""
        configs = sorted(self.configs, key=lambda c: c[3])
        bgs = self.backgrounds
        if quick:
            keep = configs[::2] + ([configs[-1]] if len(configs) % 2 == 0 else [])
            configs = keep
            bgs = tuple(b for b in bgs if b in QUICK_BACKGROUNDS) or bgs[:2]
        out = []
        for b in bgs:
            bg: Background = background_by_name(b)
            for (dist, v, dec, tti) in configs:
                out.append(FamilyRecording(dist, v, bg, dec, tti, adaptation_s=self.adaptation_s,
                                           travel_mm=self.travel_mm,
                                           target_x_mm=self.target_x_mm, post_s=self.post_s,
                                           seed=seed, family=self.name,
                                           target_texture=self.target_texture,
                                           exposure=self.exposure, noise=self.noise))
        return out


def _families() -> dict[str, Family]:
    q = _quick_configs()
    fams = (
        Family("grass", "target printed with the grass photograph", "texture (photograph)", q,
               target_texture="photo:grass"),
        Family("pink", "1/f random texture on the target", "texture (1/f)", q,
               target_texture="pink"),
        Family("dim3", "0.3x the light (exposure 0.3)", "lighting", q, exposure=0.3),
        Family("near200", "every TTI at L = 200 mm", "distance", _table3_row(200.0)),
        Family("brick", "target printed with the brick photograph", "texture (photograph)", q,
               target_texture="photo:brick"),
        Family("ridges", "vertical ridges, 40.4 mm period (2.3-5.8 deg)",
               "texture (fine, near the 2 deg sampling)", q, target_texture="ridges:40"),
        Family("coarse", "smooth blobs, Gaussian sigma 25 mm", "texture (coarse)", q,
               target_texture="coarse:25"),
        Family("dim10", "0.1x the light (exposure 0.1)", "lighting", q, exposure=0.1),
        Family("noise2x", "twice the sensor noise", "sensor noise", q, noise=2.0),
        Family("far800", "every Table 3 TTI at L = 800 mm (3.1-9.4 s)", "distance",
               _table3_row(800.0)),
        Family("short3s", "3 s of motion before the target (cold start)", "adaptation time", q,
               adaptation_s=3.0),
    )
    return {f.name: f for f in fams}


#: Every family by name (module docstring's table).
FAMILIES: dict[str, Family] = _families()
#: The default protocol: tune on these, report on the others.
TUNED_ON: tuple[str, ...] = ("grass", "pink", "dim3", "near200")
HELD_OUT: tuple[str, ...] = tuple(n for n in FAMILIES if n not in TUNED_ON)


def family_by_name(name: str) -> Family:
    try:
        return FAMILIES[name]
    except KeyError:
        raise ValueError(f"unknown family {name!r}; known: {', '.join(FAMILIES)}") from None


def family_evaluation(family: str | Family, *, quick: bool = False,
                      cache_dir: str | os.PathLike[str] | None = None, jobs: int = 1,
                      receptive_fields: Iterable[ReceptiveField] | None = None,
                      progress: bool = False) -> GridEvaluation:
    """The :class:`GridEvaluation` of one family (frames rendered once, cached)."""
    fam = family if isinstance(family, Family) else family_by_name(family)
    return GridEvaluation(fam.recordings(quick=quick), cache_dir=cache_dir, jobs=jobs,
                          receptive_fields=receptive_fields, progress=progress)


# ============================================================================ calibration
def calibration_for(algorithm: int, calibration: str = "auto",
                    receptive_field: str = "left") -> LogisticCalibration | None:
    """The energy -> seconds curve the processor would use for ``receptive_field`` with
    ``calibration_file = calibration`` (``"auto"``: the one shipped for the algorithm;
    ``None`` when there is none)."""
    values = processor_values({"calibration_file": calibration}, algorithm=algorithm)
    return resolve_calibration(values, [receptive_field]).curves[receptive_field]


def fit_calibration(tti: Sequence[float], target: Sequence[float],
                    name: str = "left") -> LogisticCalibration:
    """eq. 18 fitted to target peaks vs TTI (as ``ttimpact calibrate``; ``C = 1``, more held
    fixed with fewer TTI groups)."""
    n_groups = len(st.group_by_tti(list(tti), np.zeros(len(tti)))[0])
    return fit_logistic(list(tti), list(target), fixed=fixed_for_groups(n_groups),
                        name=name).calibration


def _estimator(algorithm: int, curve: LogisticCalibration | None) -> Estimator:
    v = processor_values(algorithm=algorithm)
    return Estimator(curve, max_tti_s=v["calibration.max_tti_s"],
                     level_alert_s=v["level_alert_s"], level_warning_s=v["level_warning_s"],
                     level_monitor_s=v["level_monitor_s"], warmup_s=0.0)


# ============================================================================ the readout
@dataclass(frozen=True)
class FieldReadout:
    """One receptive field read by the processor's interpolation readout
    (:mod:`ttimpact_ros.core.interpolation`): seconds from the geometry, no curve. Its
    traces hold the field's rate ``1 / seconds`` (1/s; 0 for +inf, NaN while unknown), the
    response the paper's statistics then rank; :meth:`tti` and :meth:`level` read a rate as
    the processor does."""

    values: Mapping[str, Any]
    field: str = "left"

    @classmethod
    def default(cls, algorithm: int = 5, params: Mapping[str, Any] | None = None,
                field: str = "left", spec: str | None = None) -> "FieldReadout":
        """The processor's default field ``field`` (its window; ``spec``: another window)
        read by interpolation, for ``algorithm`` with the pipeline parameters ``params``."""
        if spec is None:
            base = processor_values(algorithm=algorithm)
            spec = next((s for s in base["receptive_fields"]
                         if parse_receptive_fields([s])[0].name == field), None)
            if spec is None:
                raise ValueError(f"the processor's default fields have no {field!r}")
        rf = parse_receptive_fields([spec])[0]
        if not rf.needs_translational_flow:
            raise ValueError(f"{spec!r}: the interpolation readout reads ring fields, not "
                             "looming ones")
        ov = {**dict(params or {}), "readout": InterpolationReadout.name,
              "receptive_fields": [spec]}
        return cls(processor_values(ov, algorithm=algorithm), rf.name)

    @property
    def receptive_field(self) -> BaseReceptiveField:
        return parse_receptive_fields(self.values["receptive_fields"])[0]

    @property
    def width_px(self) -> int:
        return int(self.receptive_field.width_px)

    def tti(self, rate: float) -> float:
        return rate_to_tti(rate, float(self.values["calibration.max_tti_s"]))

    def level(self, tti: float) -> int:
        return level_of(tti, *level_thresholds(self.values))


def readout_traces(ev: GridEvaluation, readout: FieldReadout
                   ) -> dict[tuple[int, str], np.ndarray]:
    """Per (plan index, segment), ``(T, 1)``: the field's rate frame by frame from a fresh
    :class:`~ttimpact_ros.processing.frame_processor.FrameProcessor` per segment (stamps
    ``k * dt``) -- what the processor node reports for these frames."""
    # lazy: the processor pulls in the estimation and optics stack
    from ttimpact_ros.processing.frame_processor import FrameProcessor

    out: dict[tuple[int, str], np.ndarray] = {}
    for i, p in enumerate(ev.plans):
        for s in SEGMENTS:
            frames = ev.frames(i, s)
            proc = FrameProcessor(dict(readout.values))
            tr = np.empty((frames.shape[0], 1))
            for k in range(frames.shape[0]):
                e = proc.process(k * p.dt, np.asarray(frames[k])).estimates[0]
                t = float(e["time_to_impact_s"])
                tr[k, 0] = math.nan if math.isnan(t) else (0.0 if math.isinf(t) else 1.0 / t)
            out[(i, s)] = tr
    return out


# ============================================================================ evaluation
def _cover_mask(rec: RailRecording, start: int, n: int,
                width_px: float | None = None) -> np.ndarray:
    """Frames ``start..start+n-1`` in which the target covers the whole receptive field
    (the recording's, or one ``width_px`` columns wide at the same azimuth)."""
    k = np.arange(start, start + n)
    x = rec.rail.x_at(rec.capture_time(k))
    az = rec.target_azimuth_deg(x)
    hw = rec.target_half_width_deg(x)
    near, far = rec.rf_azimuth_range_deg
    if width_px is not None:
        mid, half = 0.5 * (near + far), 0.5 * (far - near) * float(width_px) / rec.rf_width_px
        near, far = mid - half, mid + half
    return (az - hw <= near) & (az + hw >= far)


def _monotonic(tti: np.ndarray, target: np.ndarray) -> tuple[bool, list[float], list[float]]:
    """Whether the median target response falls strictly with TTI; the groups and medians."""
    t_g, groups = st.group_by_tti(tti, target)
    med = [float(np.median(g)) for g in groups]
    return bool(np.all(np.diff(med) < 0)), [float(t) for t in t_g], med


def seconds_metrics(plans: Sequence[Any], tr: Mapping[tuple[int, str], np.ndarray],
                    target: np.ndarray, algorithm: int,
                    curve: LogisticCalibration | None,
                    readout: FieldReadout | None = None) -> dict[str, Any]:
    """The calibration-dependent part of a family report: the stationary CLEAR (and +inf)
    rate over the no-motion windows, per-frame accuracy over the frames in which the target
    covers the receptive field, and the estimate at each target peak (module docstring).
    NaN rates without a calibration. ``readout``: traces of the interpolation readout's
    rate (:func:`readout_traces`), read through the geometry instead of ``curve``."""
    est: Any = _estimator(algorithm, curve) if readout is None else readout
    width = None if readout is None else readout.width_px
    still_levels, still_inf = [], []
    cover_ok = cover_n = 0
    peak_rel = []
    for i, p in enumerate(plans):
        a, b = p.windows["no_motion"]
        t = np.array([est.tti(x) for x in tr[(i, "no_motion")][a:b, 0]])
        still_inf.append(np.isposinf(t))
        still_levels.append(np.array([est.level(x) for x in t]) == LEVEL_CLEAR)
        seg = tr[(i, "target")][:, 0]
        if p.recording is not None:
            mask = _cover_mask(p.recording, p.segments["target"][0], seg.shape[0], width)
            tt = np.array([est.tti(x) for x in seg[mask]])
            with np.errstate(invalid="ignore"):
                ok = np.isfinite(tt) & (np.abs(tt - p.tti_s) <= TOLERANCE * p.tti_s)
            cover_ok += int(ok.sum())
            cover_n += int(mask.sum())
        tp = est.tti(target[i])
        peak_rel.append((tp - p.tti_s) / p.tti_s if math.isfinite(tp) else math.inf)
    clear = np.concatenate(still_levels)
    inf = np.concatenate(still_inf)
    pr = np.abs(np.array(peak_rel))
    cal = curve is not None or readout is not None
    nan = math.nan
    return {
        "calibrated": cal,
        "stationary_clear_rate": float(clear.mean()) if cal else nan,
        "stationary_inf_rate": float(inf.mean()) if cal else nan,
        "stationary_frames": int(clear.size),
        "cover_frames": cover_n,
        "within_25pct": (cover_ok / cover_n) if (cover_n and cal) else nan,
        "peak_within_25pct": float(np.mean(pr <= TOLERANCE)) if cal else nan,
        "peak_median_abs_error": float(np.median(pr)) if cal else nan,
    }


def evaluate_family(ev: GridEvaluation, algorithm: int, params: Mapping[str, Any] | None = None,
                    *, curve: LogisticCalibration | None | str = "auto",
                    traces: Mapping[tuple[int, str], np.ndarray] | None = None,
                    readout: FieldReadout | None = None) -> dict[str, Any]:
    """The per-family report of one parameter set (module docstring).

    ``curve``: the calibration (``"auto"``: shipped for the algorithm); ``traces``: the
    receptive-field traces if already computed (:meth:`GridEvaluation.traces`). With
    ``readout`` the traces are its rates (:func:`readout_traces`; computed when not given)
    and the response of the statistics is that rate, ``1 / seconds``."""
    if readout is not None:
        curve = None
        tr = traces if traces is not None else readout_traces(ev, readout)
    else:
        if isinstance(curve, str):
            curve = calibration_for(algorithm, curve, ev.receptive_fields[0].name)
        tr = traces if traces is not None else ev.traces(algorithm, params)
    plans = ev.plans
    vals: dict[str, list[float]] = {s: [] for s in SEGMENTS}
    for i, p in enumerate(plans):
        for s in SEGMENTS:
            vals[s].append(float(segment_response(tr[(i, s)][:, 0], s, p.windows[s])))
    resp = Responses(*(np.array(vals[s]) for s in ("no_motion", "background", "target")))
    out: dict[str, Any] = {"algorithm": algorithm, "n_recordings": len(plans)}
    stats = statistics(plans, resp)
    out.update({k: stats.get(k) for k in ("gadj", "g_raw", "overlap_free", "spearman_mean",
                                          "spearman_ci95", "separation",
                                          "target_above_background", "error") if k in stats})
    tti = np.array([p.tti_s for p in plans])
    mono, t_g, med = _monotonic(tti, resp.target)
    out.update(monotonic=mono, tti_groups=t_g, target_medians=med,
               no_motion_median=float(np.median(resp.no_motion)),
               no_motion_max=float(np.max(resp.no_motion)),
               weakest_target_median=med[-1] if med else math.nan)
    out.update(seconds_metrics(ev.plans, tr, resp.target, algorithm, curve, readout))
    out["responses"] = {"tti": tti.tolist(), **resp.to_dict()}
    return out


def evaluate_families(algorithm: int, params: Mapping[str, Any] | None = None, *,
                      families: Sequence[str] | None = None,
                      tuned_on: Sequence[str] = TUNED_ON, calibration: str = "auto",
                      also: Sequence[str] = (), quick: bool = False,
                      cache_dir: str | os.PathLike[str] | None = None,
                      jobs: int = 1, progress: bool = False,
                      readout: str = "energy", field_spec: str | None = None
                      ) -> dict[str, Any]:
    """Every family's report for one parameter set (``families``: default all).

    ``calibration``: ``"auto"`` (the curve shipped for the algorithm), a calibration file, or
    ``"fit"``: eq. 18 fitted to the target peaks of the ``tuned_on`` families among
    ``families`` (what a tuned parameter set, for which no curve is shipped, is calibrated
    with; never fitted on held-out families). ``also``: more calibrations (same choices)
    whose calibration-dependent metrics are added per family under ``by_calibration`` (the
    traces are computed once).

    ``readout``: ``"energy"`` (the paper's field ``left``, 2 x 8, through a curve) or
    ``"interpolation"`` (the processor's default ``left`` field read by the interpolation
    readout, :class:`FieldReadout`: seconds from the geometry, so ``calibration`` and
    ``also`` do not apply; ``field_spec``: another window at the same azimuth, e.g. the
    paper's ``left:90:0:2:8``, whose covered frames are those of the energy's table)."""
    names = list(families) if families is not None else list(FAMILIES)
    for n in names:
        family_by_name(n)
    if readout_class(readout).by_geometry:
        return _interpolation_families(algorithm, params, names, tuned_on, quick, cache_dir,
                                       jobs, progress, also, field_spec)
    if field_spec is not None:
        raise ValueError("field_spec picks the interpolation readout's window; the energy is "
                         "read on the paper's field")
    rf = paper_receptive_field()
    evs = {n: family_evaluation(n, quick=quick, cache_dir=cache_dir, jobs=jobs,
                                receptive_fields=(rf,), progress=progress) for n in names}
    traces = {n: ev.traces(algorithm, params) for n, ev in evs.items()}

    def resolve(choice: str) -> tuple[LogisticCalibration | None, str]:
        if choice != "fit":
            return calibration_for(algorithm, choice, rf.name), choice
        fit_on = [n for n in names if n in tuned_on]
        if not fit_on:
            raise ValueError("calibration 'fit' needs at least one tuned-on family among "
                             f"those evaluated (tuned on: {', '.join(tuned_on)})")
        tti, peaks = [], []
        for n in fit_on:
            for i, p in enumerate(evs[n].plans):
                tti.append(p.tti_s)
                peaks.append(float(segment_response(traces[n][(i, "target")][:, 0], "target",
                                                    p.windows["target"])))
        return fit_calibration(tti, peaks, rf.name), f"fit on {', '.join(fit_on)}"

    curve, cal_desc = resolve(calibration)
    extra = {c: resolve(c) for c in also}
    out: dict[str, Any] = {"algorithm": algorithm, "calibration": cal_desc,
                           "calibration_curve": curve.to_mapping() if curve else None,
                           "also": {desc: (c.to_mapping() if c else None)
                                    for c, desc in extra.values()},
                           "quick": quick, "tuned_on": [n for n in names if n in tuned_on],
                           "families": {}}
    for n in names:
        rep = evaluate_family(evs[n], algorithm, params, curve=curve, traces=traces[n])
        fam = FAMILIES[n]
        rep.update(split="tuned-on" if n in tuned_on else "held-out", axis=fam.axis,
                   description=fam.description, frames=evs[n].n_frames)
        if extra:
            rep["by_calibration"] = {
                desc: seconds_metrics(evs[n].plans, traces[n],
                                      np.asarray(rep["responses"]["target"]), algorithm, c)
                for c, desc in extra.values()}
        out["families"][n] = rep
    return out


def _interpolation_families(algorithm: int, params: Mapping[str, Any] | None,
                            names: Sequence[str], tuned_on: Sequence[str], quick: bool,
                            cache_dir: str | os.PathLike[str] | None, jobs: int,
                            progress: bool, also: Sequence[str],
                            field_spec: str | None) -> dict[str, Any]:
    """:func:`evaluate_families` with the interpolation readout (its docstring)."""
    if also:
        raise ValueError("--also compares calibrations; the interpolation readout has none")
    ro = FieldReadout.default(algorithm, params, spec=field_spec)
    rf = ro.receptive_field
    if rf.azimuth_deg != paper_receptive_field().azimuth_deg:
        raise ValueError(f"{rf.spec()!r}: the rail's target passes azimuth "
                         f"{paper_receptive_field().azimuth_deg:g} deg")
    out: dict[str, Any] = {"algorithm": algorithm, "readout": InterpolationReadout.name,
                           "receptive_field": rf.spec(),
                           "calibration": "none: seconds from the geometry",
                           "calibration_curve": None, "also": {}, "quick": quick,
                           "tuned_on": [n for n in names if n in tuned_on], "families": {}}
    for n in names:
        ev = family_evaluation(n, quick=quick, cache_dir=cache_dir, jobs=jobs,
                               receptive_fields=(rf,), progress=progress)
        rep = evaluate_family(ev, algorithm, params, readout=ro)
        fam = FAMILIES[n]
        rep.update(split="tuned-on" if n in tuned_on else "held-out", axis=fam.axis,
                   description=fam.description, frames=ev.n_frames)
        out["families"][n] = rep
    return out

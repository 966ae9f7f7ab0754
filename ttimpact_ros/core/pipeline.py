"""The complete pipeline (paper Fig. 3): photoreceptor -> lamina -> EMD -> MLI -> LPTC ->
receptive fields. The paper's four algorithms (docs/algorithm.md section 3) are presets of this one
pipeline: stages are switched off by parameters, never replaced by other code paths.

The implementation of the stages (the backend: numpy reference or fused numba kernels) is
chosen once, when a pipeline is built, from the table :data:`~ttimpact_ros.core.backend.BACKENDS`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Iterable, Mapping

import numpy as np

from .derotation import shift_columns, yaw_columns
from .backend import STAGE_CLASSES, STAGE_ORDER, resolve_backend, stage_class
from .emd import EMD
from .filters import DTYPE
from .lamina import Lamina
from .lptc import LPTC
from .mli import CONTRAST_SOURCES, MLI
from .photoreceptor import Photoreceptor
from .receptive_field import (BaseReceptiveField, FieldMeans, paper_receptive_field,
                              parse_receptive_fields)
from .schema import ParamSet, _validate_algorithm
from .stage import Stage

#: Largest frame interval accepted (s). Longer gaps mean the stream stopped; the caller should
#: ``reset()`` rather than integrate across them.
MAX_DT_S: float = 10.0
#: Smallest frame interval accepted (s): 100 kHz, far beyond any camera.
MIN_DT_S: float = 1e-5
#: Large batches run as independent chunks of this many streams, so the arrays a step passes
#: over stay in the CPU cache (the fused kernels made a step ~25 passes, but they are still
#: memory-bound; 16-32 measure alike on the 2 MB-L2 development machine, and 32 keeps a
#: batch of 32 in one chunk).
BATCH_CHUNK: int = 32
#: Smallest working image (rows, cols): the EMD and eq. 10-12 need 3 x 3 neighbourhoods.
MIN_SHAPE: tuple[int, int] = (3, 8)

#: Names of the recorded stage outputs, in processing order: each stage's ``outputs``.
STAGE_NAMES: tuple[str, ...] = tuple(name for cls in STAGE_CLASSES for name in cls.outputs)


@dataclass
class PipelineOutput:
    """Result of one :meth:`Pipeline.step`.

    Attributes
    ----------
    lptc : the LPTC map, ``(rows, cols)`` or ``(B, rows, cols)`` float32 (a copy).
    receptive_fields : receptive-field name -> motion energy ``E_m`` (float, or ``(B,)`` array
        for a batch).
    stages : intermediate outputs when requested (names in :data:`STAGE_NAMES`; stages that are
        switched off are absent).
    flow : receptive-field name -> ``(E_h, E_v)``: the field means of the EMD's horizontal
        (+ towards increasing column) and vertical (+ up) outputs, low-passed as the LPTC
        (:meth:`~ttimpact_ros.core.lptc.LPTC.field_flow`); floats, or ``(B,)`` arrays.
    photoreceptor : a single stream's photoreceptor output (its input where the stage is off;
        world-fixed when derotated; the stage's buffer, valid until the next step), what a
        readout beside the EMD reads (:mod:`.interpolation`); ``None`` for a batch.
    shift_cols : the columns the stage images are shifted by from the camera's azimuths
        (0 without a yaw).
    intensity : a single stream's input to the photoreceptor (the frame, world-fixed when
        derotated; not to be written to), the signal for which brightness constancy holds:
        the photoreceptor's adaptation removes a still texture and leaves its own transients
        (:func:`~.interpolation.log_intensity`); ``None`` for a batch.
    """

    lptc: np.ndarray
    receptive_fields: dict[str, Any]
    stages: dict[str, np.ndarray] = field(default_factory=dict)
    flow: dict[str, tuple[Any, Any]] = field(default_factory=dict)
    photoreceptor: np.ndarray | None = None
    shift_cols: float = 0.0
    intensity: np.ndarray | None = None


class Pipeline:
    """The time-to-impact front end of Skelton, Finn & Brinkworth (2022).

    Parameters
    ----------
    algorithm : the algorithm (one of :data:`~ttimpact_ros.core.schema.ALGORITHMS`, the paper's
        #1-#4) whose preset supplies the defaults.
    params : overrides of schema parameters (validated; see :mod:`.schema`), or a complete
        :class:`ParamSet`.
    receptive_fields : the receptive fields to read (any kind, or their specs; see
        :func:`~ttimpact_ros.core.receptive_field.parse_receptive_fields`); default the
        paper's left window.
    record_stages : return intermediate stage outputs from every step.
    backend : the stage implementations (:data:`~ttimpact_ros.core.backend.BACKENDS`):
        ``"numpy"`` (reference), ``"numba"`` (fused kernels; ``ValueError`` when numba is not
        installed) or ``None`` / ``"auto"``: numba when it is installed and the environment
        does not say ``TTIMPACT_NUMBA=0`` (read now, not at import), else numpy. Chosen once;
        :attr:`backend` reports it, :meth:`reset` keeps it.
    """

    def __init__(self, algorithm: int = 4, params: Mapping[str, Any] | ParamSet | None = None,
                 receptive_fields: Iterable[BaseReceptiveField | str] | None = None, *,
                 record_stages: bool = False, backend: str | None = None) -> None:
        self.algorithm = _validate_algorithm(algorithm)
        self._backend = resolve_backend(backend)
        if isinstance(params, ParamSet):
            self._params = ParamSet(dict(params.values))
        else:
            self._params = ParamSet.for_algorithm(self.algorithm, params)
        rfs = (parse_receptive_fields(receptive_fields) if receptive_fields is not None
               else [paper_receptive_field()])
        self._rfs: tuple[BaseReceptiveField, ...] = tuple(rfs)
        self._names = [rf.name for rf in self._rfs]
        self._means = FieldMeans(self._rfs)
        self.record_stages = bool(record_stages)
        # each stage's class in the chosen backend (a subclass of the reference class)
        self.photoreceptor = stage_class(self._backend, Photoreceptor)()
        self.lamina = stage_class(self._backend, Lamina)()
        self.emd = stage_class(self._backend, EMD)()
        self.mli = stage_class(self._backend, MLI)()
        self.lptc = stage_class(self._backend, LPTC)()
        self._shape: tuple[int, ...] | None = None
        self._chunks: list[Pipeline] = []
        self.frames = 0

    # -- parameters ----------------------------------------------------------------------
    @property
    def receptive_fields(self) -> tuple[BaseReceptiveField, ...]:
        """The receptive fields read at every step (settable: effective from the next step;
        a new set restarts the field-flow low-pass, whose state is per field)."""
        return self._rfs

    @receptive_fields.setter
    def receptive_fields(self, rfs: Iterable[BaseReceptiveField | str]) -> None:
        new = tuple(parse_receptive_fields(rfs))
        if new != self._rfs:
            self._rfs = new
            self._names = [rf.name for rf in new]
            self._means = FieldMeans(new)
            self.lptc.flow.reset()
            for child in self._chunks:      # the streams of a large batch keep their state
                child.receptive_fields = new

    @property
    def params(self) -> ParamSet:
        return self._params

    def set_params(self, **values: Any) -> None:
        """Change parameters (validated, all or nothing); effective from the next step."""
        self._params = self._params.replace(**values)

    @property
    def backend(self) -> str:
        """The backend this pipeline runs (a key of :data:`~ttimpact_ros.core.backend.BACKENDS`),
        fixed when it was built."""
        return self._backend

    @property
    def stages(self) -> tuple[Stage, ...]:
        """The stage objects, in processing order."""
        return tuple(getattr(self, name) for name in STAGE_ORDER)

    def reset(self) -> None:
        """Forget all temporal state and the frame shape (the next frame starts afresh); the
        parameters, receptive fields and backend stay."""
        for stage in self.stages:
            stage.reset()
        self._chunks = []
        self._shape = None
        self.frames = 0

    # -- processing ----------------------------------------------------------------------
    def validate_frame(self, frame: Any, dt: Any) -> tuple[np.ndarray, float]:
        """Check a frame and frame interval; raise ``ValueError`` without touching state.

        O(1) Python per frame: the checks of type, dtype and shape read attributes only, and
        the range and finiteness are two SIMD reductions (a NaN or inf shows in the min or max)."""
        if not isinstance(frame, np.ndarray):
            raise ValueError(f"frame must be a numpy array, got {type(frame).__name__}")
        if frame.dtype.kind != "f":
            raise ValueError(
                f"frame dtype must be floating point (linear intensities in [0, 1]), got "
                f"{frame.dtype}; convert integer sensor data first (e.g. 12-bit: / 4095)")
        if frame.shape != self._shape:
            self._check_new_shape(frame.shape)
        lo, hi = float(frame.min()), float(frame.max())      # NaN propagates into both
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise ValueError("frame contains NaN or inf")
        if lo < 0.0 or hi > 1.0:
            raise ValueError(f"frame values must be linear intensities in [0, 1], got range "
                             f"[{lo:g}, {hi:g}]")
        if type(dt) is not float:
            try:
                dt = float(dt)
            except (TypeError, ValueError):
                raise ValueError(f"dt must be a number of seconds, got {dt!r}") from None
        if not (MIN_DT_S <= dt <= MAX_DT_S):            # also false for NaN
            raise ValueError(f"dt = {dt!r} s is outside [{MIN_DT_S:g}, {MAX_DT_S:g}] s")
        return (frame if frame.dtype == DTYPE else frame.astype(DTYPE)), dt

    def _check_new_shape(self, shape: tuple[int, ...]) -> None:
        """Raise ``ValueError`` unless ``shape`` may start a stream (or this is its first
        frame): the checks :meth:`validate_frame` makes only when the shape changes."""
        if len(shape) not in (2, 3):
            raise ValueError(f"frame must be (rows, cols) or (B, rows, cols), got shape "
                             f"{shape}")
        rows, cols = shape[-2:]
        if rows < MIN_SHAPE[0] or cols < MIN_SHAPE[1] or (len(shape) == 3 and shape[0] < 1):
            raise ValueError(f"frame shape {shape} is too small (at least "
                             f"{MIN_SHAPE[0]} x {MIN_SHAPE[1]})")
        if self._shape is not None:
            raise ValueError(f"frame shape {shape} differs from the stream's "
                             f"{self._shape}; call reset() to start a new stream")

    def step(self, frame: np.ndarray, dt: float, *, stages: bool | None = None,
             yaw_rad: float | None = None) -> PipelineOutput:
        """Process one frame (or one frame of each stream of a batch) taken ``dt`` s after
        the previous one. Bad input raises ``ValueError`` and leaves the state unchanged.

        ``yaw_rad``: the camera's yaw when the frame was taken (REP-103, rad; any fixed zero,
        e.g. the odometry's heading), to remove the camera's own rotation from the flow
        (:mod:`.derotation`): the stages run on the frame resampled to world-fixed azimuths,
        the receptive fields and the LPTC map are read back at the camera's azimuths
        (recorded stages stay world-fixed). ``None``: no compensation, bit-identical to a
        pipeline that never got a yaw. Give it for every frame of a stream or for none."""
        x, dt = self.validate_frame(frame, dt)
        shift = 0.0
        if yaw_rad is not None:
            if isinstance(yaw_rad, bool) or not isinstance(yaw_rad, (int, float, np.floating)) \
                    or not math.isfinite(yaw_rad):
                raise ValueError(f"yaw_rad must be a finite number (rad) or None, got {yaw_rad!r}")
            shift = yaw_columns(float(yaw_rad), x.shape[-1])
        record = self.record_stages if stages is None else bool(stages)
        if x.ndim == 3 and x.shape[0] > BATCH_CHUNK:
            return self._step_chunked(x, frame.shape, dt, record, shift)
        return self._step(x, frame.shape, dt, record, shift)

    def _step_chunked(self, x: np.ndarray, shape: tuple[int, ...], dt: float,
                      record: bool, shift: float) -> PipelineOutput:
        starts = range(0, x.shape[0], BATCH_CHUNK)
        if not self._chunks:
            self._chunks = [Pipeline(self.algorithm, self._params, self.receptive_fields,
                                     backend=self._backend) for _ in starts]
        outs = []
        for child, s in zip(self._chunks, starts):
            child._params = self._params  # live parameter changes reach every chunk
            part = x[s:s + BATCH_CHUNK]
            outs.append(child._step(part, part.shape, dt, record, shift))
        self._shape = shape
        self.frames += 1
        return PipelineOutput(
            lptc=np.concatenate([o.lptc for o in outs]),
            receptive_fields={k: np.concatenate([o.receptive_fields[k] for o in outs])
                              for k in outs[0].receptive_fields},
            stages={k: np.concatenate([o.stages[k] for o in outs]) for k in outs[0].stages},
            flow={k: (np.concatenate([o.flow[k][0] for o in outs]),
                      np.concatenate([o.flow[k][1] for o in outs])) for k in outs[0].flow})

    def _step(self, x: np.ndarray, shape: tuple[int, ...], dt: float,
              record: bool, shift: float = 0.0) -> PipelineOutput:
        p = self._params.values
        out: dict[str, np.ndarray] = {}
        if shift:
            # to world-fixed azimuths; a sharp edge rings a little, kept inside [0, 1]
            x = np.clip(shift_columns(x, shift), 0.0, 1.0)

        def camera(m: np.ndarray) -> np.ndarray:     # ... and back, for what is read out
            return shift_columns(m, -shift) if shift else m

        if p["photoreceptor_enabled"]:
            pr = self.photoreceptor.step(x, dt=dt, params=p)
            adaptation = self.photoreceptor.adaptation_state
            if record:
                out["photoreceptor"] = pr.copy()
                out["pr_adaptation"] = adaptation.copy()
        else:
            pr = adaptation = x
        lmc = self.lamina.step(pr, dt=dt, params=p) if p["lamina_enabled"] else pr
        if record and p["lamina_enabled"]:
            out["lamina"] = lmc.copy()
        e_h, e_v = self.emd.step(lmc, dt=dt, params=p)
        # the fields' mean EMD outputs, read before the MLI (its inputs; the MLI does not
        # change them, but reading here does not depend on that)
        if shift:        # both back in one transform
            back = camera(np.stack((e_h, e_v)))
            flow_in = self._means.pair(back[0], back[1])
        else:
            flow_in = self._means.pair(e_h, e_v)
        if record:
            out["emd_h"], out["emd_v"] = e_h.copy(), e_v.copy()
            out["emd_delay"] = self.emd.delay_arm.copy()

        source = luminance = None
        if p["contrast_adaptation_enabled"]:
            # the candidate intensity sources of eq. 10-12, by their recorded-output names
            # (a switched-off stage passes its input on, as above)
            signals = {"pr_adaptation": adaptation, "photoreceptor": pr, "lamina": lmc,
                       "emd_delay": self.emd.delay_arm}
            source = signals[CONTRAST_SOURCES[p["ca_source"]].signal]
            if p["ca_normaliser"] == "luminance":
                luminance = np.mean(adaptation, axis=(-2, -1))
        # the MLI's geometry (optical scaling, the opponent sign) is relative to the heading,
        # which sits `shift` columns along in the world-fixed stage images
        self.mli.heading_cols = int(round(shift)) % x.shape[-1] if shift else 0
        r = self.mli.step(e_h, e_v, dt=dt, params=p, contrast_source=source,
                          luminance=luminance)
        if record:
            for key in ("contrast_gain", "motion_gain"):
                if key in self.mli.last:
                    out[key] = self.mli.last[key].copy()
            out["mli_magnitude"] = np.array(r, copy=True)
        lptc = self.lptc.step(r, dt=dt, params=p).copy()
        if record:
            out["lptc"] = lptc
        lptc = camera(lptc)
        self._shape = shape
        self.frames += 1
        flow = self.lptc.field_flow(flow_in, dt=dt, params=p)
        values = self._means(lptc)
        scalar = lptc.ndim == 2
        names = self._names
        if scalar:       # Python floats of the same values, converted in one call each
            rf_values = dict(zip(names, values.tolist()))
            flows = dict(zip(names, zip(*flow.tolist())))
        else:
            rf_values = {n: values[i] for i, n in enumerate(names)}
            flows = {n: (flow[0, i].astype(np.float64), flow[1, i].astype(np.float64))
                     for i, n in enumerate(names)}
        return PipelineOutput(lptc=lptc, receptive_fields=rf_values, stages=out, flow=flows,
                              photoreceptor=pr if scalar else None, shift_cols=shift,
                              intensity=x if scalar else None)

    def run(self, frames: Iterable[np.ndarray], dt: float | Iterable[float]) -> dict[str, np.ndarray]:
        """Convenience: step through ``frames`` and return each receptive field's trace
        (``(T,)`` or ``(T, B)``). ``dt`` is one interval or one per frame."""
        dts = iter(dt) if not np.isscalar(dt) else None
        traces: dict[str, list[Any]] = {rf.name: [] for rf in self.receptive_fields}
        for f in frames:
            res = self.step(f, next(dts) if dts is not None else dt)  # type: ignore[arg-type]
            for k, v in res.receptive_fields.items():
                traces[k].append(v)
        return {k: np.asarray(v) for k, v in traces.items()}

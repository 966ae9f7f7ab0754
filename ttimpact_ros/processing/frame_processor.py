"""The processor's frame -> estimate logic as a plain object (no rclpy), shared by
``processor_node`` (:mod:`ttimpact_ros.nodes.processor_node`) and offline processing
(``ttimpact process-bag``, :mod:`.offline`), so the two cannot drift apart.

Per frame: the native image (mono8 / mono16 with ``mono16_bits`` significant bits / 32FC1)
becomes the 36 x 180 working image (36 x 180 passes, panoramas are resampled, annular frames
unwrapped with the lens calibration); the frame interval follows the stamps (the first frame
after a (re)start uses ``nominal_rate_hz``; a repeated stamp or a small step back rejects the
frame; a jump beyond ``max_frame_gap_s`` either way restarts the pipeline); the pipeline steps;
each receptive field's energy becomes seconds, confidence and level
(:mod:`.estimation`). A rejected frame raises :class:`FrameRejected` with the diagnostics
reason and leaves the stream state unchanged.

Start-up and rebuilds: the first frame used to build the pipeline's state, load or
compile the numba kernels and build the unwrap tables -- 0.3 s with the kernels in numba's
disk cache, 3 s without -- while a 100 Hz stream overflowed the subscription queue.
:meth:`FrameProcessor.warm_up` does all of that before the first frame, on a scratch
pipeline and synthetic frames, so the live stream state is never touched (the first real frame
starts exactly as it would without it). A live parameter change is split likewise:
:meth:`FrameProcessor.prepare` builds and warms everything the change needs without touching
the live state (it may run in another thread while frames are processed), and
:meth:`FrameProcessor.commit` swaps it in at a frame boundary, all at once.
"""
from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
import time
from collections import Counter, deque
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from ttimpact_ros.core import _kernels
from ttimpact_ros.core.geometry import N_COLS, N_ROWS, elevation_of_row
from ttimpact_ros.core.intensity import intensity_scale
from ttimpact_ros.core.pipeline import MIN_DT_S, Pipeline
from ttimpact_ros.core.receptive_field import (BaseReceptiveField, FieldMeans, ReceptiveField,
                                              flow_directions_deg, parse_receptive_fields,
                                              translation_flow_direction_deg)
from ttimpact_ros.core.schema import SCHEMA_BY_NAME, ParamSet, typed_settings
from ttimpact_ros.io.image_codec import (LUMINANCE_ENCODINGS, CorruptImage, UnsupportedEncoding,
                                         compressed_to_luminance, image_to_luminance)
from ttimpact_ros.optics.lens import LensCalibration
from ttimpact_ros.optics.unwrap import FrontEnd
from ttimpact_ros.processing.avoidance import wrap_deg
from ttimpact_ros.processing.estimation import (LEVEL_MONITOR, LEVEL_UNKNOWN, LEVEL_WARNING,
                                                CalibrationChoice,
                                                LevelConfirmation, direction_agreements,
                                                field_in_flow_gap, level_thresholds)
from ttimpact_ros.processing.frontal import FrontalScale, FrontalSettings
from ttimpact_ros.processing.readouts import Readout, calibration_for, readout_class

#: Largest mean yaw rate (rad/s, 1 deg/s) over :data:`STILL_YAW_WINDOW_S` at which the camera
#: counts as still for ``blank_needs_motion``: a robot turning on the spot turns tens of
#: degrees a second.
STILL_YAW_RATE_RAD_S: float = math.radians(1.0)
#: The span (s) the yaw's stillness is judged over. Frame to frame, a cheap gyro's noise
#: (0.005 rad/s/sqrt(Hz): ~3 deg/s averaged over 10 ms) exceeds any useful threshold; its
#: yaw over 0.5 s wanders by ~0.2 deg, against the 0.5 deg that 1 deg/s allows.
STILL_YAW_WINDOW_S: float = 0.5

#: Distinct panorama shapes kept (each has a precomputed resampler); more means a broken
#: publisher, and the cache is rebuilt rather than grown.
MAX_INPUT_SHAPES = 4

#: Pipeline steps of a warm-up: the first step after a reset initialises the stage states
#: through other code than the steps after it (measured: with an empty numba cache the second
#: frame compiled for another 0.1 s), the last one also records the stages
#: (``publish_stages`` may be switched on live).
WARMUP_STEPS = 3

#: Native pixel types the processor accepts (mono8, mono16, 32FC1); a warm-up feeds each.
INPUT_DTYPES: tuple[np.dtype, ...] = (np.dtype(np.uint8), np.dtype(np.uint16),
                                      np.dtype(np.float32))

#: Parameters whose change builds new state that costs time on the first frame: the pipeline
#: parameters (a stage switched on, another contrast source or exponent selects other kernels,
#: which numba loads from its cache -- up to ~30 ms -- or compiles -- about 1 s) and the input
#: mode (a new front end; the annular unwrap tables take ~0.1 s). Receptive fields,
#: calibration and levels rebuild only small Python objects.
WARM_UP_KEYS: frozenset[str] = frozenset(SCHEMA_BY_NAME) | {"input_mode"}

#: Seconds a child interpreter may take to compile a rebuild's kernels
#: (:func:`precompile_out_of_process`) before the rebuild compiles them in-process instead.
PRECOMPILE_TIMEOUT_S = 120.0


class FrameRejected(Exception):
    """A frame that is not processed; ``reason`` is the diagnostics counter key."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(detail)
        self.reason, self.detail = reason, detail


@dataclass(frozen=True)
class StreamSettings:
    """The processor parameters of the input and timing path, typed once from the complete
    (schema-validated) values; the processor schema documents each."""

    input_mode: str
    lens_file: str
    mono16_bits: int
    nominal_rate_hz: float
    max_frame_gap_s: float
    min_flow_angle_deg: float


@dataclass
class FrameResult:
    """Outputs for one processed frame (what the node publishes).

    ``estimates``: one dict per receptive field with the ``TimeToImpact`` fields
    (``receptive_field``, ``azimuth_deg``, ``elevation_deg``, ``time_to_impact_s``,
    ``motion_energy``, ``confidence``, ``level``, ``flow_direction_deg``,
    ``direction_agreement``); ``lptc``: the LPTC map (float32).
    """

    stamp_s: float
    estimates: list[dict[str, Any]]
    lptc: np.ndarray
    stages: dict[str, np.ndarray] = field(default_factory=dict)
    restarted: bool = False


@dataclass
class Prepared:
    """A parameter change made ready by :meth:`FrameProcessor.prepare`, not yet live.

    ``values``: the complete parameter values after the change; the other fields hold what
    the change rebuilt (``None``: unchanged); ``warm_s``: time spent warming up (0 when not
    asked to), of which ``compile_s`` in a child interpreter (``compile_error``: why that
    failed, and the kernels were compiled in-process instead).
    """

    changes: dict[str, Any]
    values: dict[str, Any]
    pipeline_params: ParamSet | None = None
    receptive_fields: list[BaseReceptiveField] | None = None
    #: the readout after the change (:meth:`Readout.prepared`; it shares what it keeps)
    readout: Readout | None = None
    front_end: Any = None
    lens: Any = None
    warm_s: float = 0.0
    compile_s: float = 0.0
    compile_error: str = ""


# -- compiling a rebuild's kernels in another interpreter ------------------------------------
def precompile_out_of_process(values: Mapping[str, Any], *,
                              timeout_s: float = PRECOMPILE_TIMEOUT_S) -> float:
    """Compile (or load) the pipeline kernels that processor parameter ``values`` need in a
    child interpreter, which leaves them in numba's disk cache (same environment, so the same
    ``NUMBA_CACHE_DIR`` and backend); returns the seconds it took. Raises ``RuntimeError``
    (with the child's last output) when the child fails, ``subprocess.TimeoutExpired`` after
    ``timeout_s``.

        Why: compiling in a worker thread of the processor stalled its frames. numba compiles
        in Python and its compile makes ~10^5 objects, so a full garbage collection runs in
        the middle of it, holding the GIL: 77-91 ms on an idle 2-core machine, 0.4 s under CI
        load (32 frames of a 100 Hz stream lost). The child holds no lock of ours; loading
        the cached kernels afterwards takes ~13 ms (measured: frame gaps during a rebuild
        <= 13 ms instead of 88-102 ms)."""
    t0 = time.perf_counter()
    code = ("from ttimpact_ros.processing.frame_processor import _precompile_child; "
            "_precompile_child()")
    done = subprocess.run([sys.executable, "-c", code], input=json.dumps(dict(values)),
                          capture_output=True, text=True, timeout=timeout_s, check=False)
    if done.returncode != 0:
        tail = (done.stderr or done.stdout).strip().splitlines()[-3:]
        raise RuntimeError(f"kernel compile child exited {done.returncode}: "
                           + " | ".join(tail))
    return time.perf_counter() - t0


def _precompile_child() -> None:
    """The child of :func:`precompile_out_of_process`: values (JSON) on stdin."""
    fp = FrameProcessor(json.load(sys.stdin))
    fp._warm_pipeline(fp.pipeline.params, fp.receptive_fields, fp.values, fp.readout.estimators)


# -- the frame processor ---------------------------------------------------------------------
class FrameProcessor:
    """Stateful per-frame processing with the processor's (complete, validated) parameter
    values. ``handled`` counts restarts (``time_reset``, ``time_jump``), ``clipped`` the
    integer frames whose data exceeded ``mono16_bits``; :attr:`events` lists what the last
    frame triggered (for the node's log)."""

    @property
    def calibration(self) -> CalibrationChoice:
        """Which energy -> time curves the estimators use (for logs and diagnostics); fields
        at the heading or the tail (``min_flow_angle_deg``) are listed as ``no_flow``."""
        return calibration_for(self.values, self.receptive_fields)

    def __init__(self, values: Mapping[str, Any]) -> None:
        self.values = dict(values)
        v = self.values
        self.settings = typed_settings(StreamSettings, v)
        self.algorithm = int(v["algorithm"])
        self.receptive_fields = parse_receptive_fields(v["receptive_fields"])
        self.pipeline = Pipeline(self.algorithm, {n: v[n] for n in SCHEMA_BY_NAME},
                                 self.receptive_fields)
        #: how the fields' seconds are read (``readout``; :mod:`.readouts`), chosen once
        self.readout: Readout = readout_class(v["readout"])(v, self.receptive_fields)
        #: the looming fields' expansion readout (``frontal_readout: expansion``), or None
        self.frontal: FrontalScale | None = _frontal_for(v, self.receptive_fields)
        #: field-frames a looming field read WARNING for a blank view (``blank_contrast``)
        self.blank_frames = 0
        #: of those, field-frames read MONITOR because the camera was still
        #: (``blank_needs_motion``)
        self.still_blank_frames = 0
        self._yaws: deque[tuple[float, float]] = deque()   # (stamp, yaw) of the last 0.5 s
        #: the fields' WARNING / ALERT confirmation (``level_confirm_s``)
        self.confirmation = LevelConfirmation(float(v["level_confirm_s"]))
        self._lens: Any = None
        self._frontend: Any = None
        self._frontend_mode: str | None = None
        self._shapes: set[tuple[int, int]] = set()
        # (dtype, mono16_bits) -> intensity scale of the accepted pixel types (a dict lookup
        # per frame where the check and the scale cost ~6 us)
        self._scales: dict[tuple[np.dtype, int], float] = {}
        self._last_stamp: float | None = None
        self._stream_start: float | None = None
        self.handled: Counter[str] = Counter()
        self.clipped = 0
        self.events: list[tuple[str, str]] = []
        self._plan_key: tuple[tuple[BaseReceptiveField, ...], float] | None = None
        self._plan: _FieldPlan | None = None
        self._blank_key: tuple[tuple[int, ...], tuple[BaseReceptiveField, ...],
                               bool] | None = None
        self._blank_means: FieldMeans | None = None

    # -- warm start and live parameter changes --------------------------------------------
    @staticmethod
    def needs_warm_up(changes: Mapping[str, Any]) -> bool:
        """Whether applying ``changes`` builds state worth warming before the next frame
        (:data:`WARM_UP_KEYS`)."""
        return any(k in WARM_UP_KEYS for k in changes)

    def warm_up(self) -> float:
        """Build and exercise everything the first frame would otherwise build: the lens
        calibration and the front end of the input mode (the annular unwrap tables for the
        lens's size in modes ``auto`` / ``annular``, the 36 x 180 path in ``auto`` /
        ``panoramic``, each fed mono8, mono16 and 32FC1 synthetic frames), and the pipeline's
        kernels (loaded from numba's cache or compiled) and code paths on a scratch pipeline
        of the same algorithm, parameters, receptive fields and backend
        (:data:`WARMUP_STEPS` steps) followed by a scratch readout.

        The live stream state (pipeline states, last stamp, counters) is not touched, so the
        next frame is processed exactly as without the warm-up. Returns the seconds spent.
        Panoramas of other sizes get their resampler on their first frame (their size is not
        known in advance; building one is fast)."""
        t0 = time.perf_counter()
        if self._lens is None:
            self._lens = self._load_lens()
        fe = self._front_end()
        self._warm_front_end(fe, self.settings.input_mode, self._lens)
        self._warm_pipeline(self.pipeline.params, self.receptive_fields, self.values,
                            self.readout.estimators)
        return time.perf_counter() - t0

    def prepare(self, changes: Mapping[str, Any], *, warm: bool = True,
                out_of_process: bool = False) -> Prepared:
        """Build what accepted parameter ``changes`` (validated against the schema) need,
        without touching the live state: parsed receptive fields, the readout, the pipeline's
        new parameter set, a new front end; with ``warm`` also exercise them on synthetic
        frames (as :meth:`warm_up`). Raises ``ValueError`` (nothing changed) when the
        changes cannot be applied. Safe to call from another thread while :meth:`process`
        runs, one call at a time; :meth:`commit` the result before preparing the next.

        ``out_of_process`` (with ``warm``, numba backend, pipeline parameters changed): when the
        new parameters need kernels this process has not compiled (a dry run), compile them in
        a child interpreter first (:func:`precompile_out_of_process`), so this process only
        loads them from numba's disk cache."""
        t0 = time.perf_counter()
        changes = dict(changes)
        values = {**self.values, **changes}
        prep = Prepared(changes=changes, values=values)
        pipe = {k: val for k, val in changes.items() if k in SCHEMA_BY_NAME}
        if pipe:
            prep.pipeline_params = self.pipeline.params.replace(**pipe)
        if warm and out_of_process and pipe and self.pipeline.backend == "numba" and \
                not self._runs_compiled(prep.pipeline_params, values):
            try:
                prep.compile_s = precompile_out_of_process(values)
            except (OSError, RuntimeError, subprocess.SubprocessError) as exc:
                prep.compile_error = str(exc)
        if "receptive_fields" in changes:
            prep.receptive_fields = parse_receptive_fields(values["receptive_fields"])
        rfs = prep.receptive_fields if prep.receptive_fields is not None else \
            self.receptive_fields
        prep.readout = self.readout.prepared(changes, values, rfs)
        lens = self._lens
        if "input_mode" in changes:
            if lens is None:
                lens = prep.lens = self._load_lens()
            prep.front_end = self._new_front_end(values["input_mode"], lens)
        if warm:
            if prep.front_end is not None:
                self._warm_front_end(prep.front_end, values["input_mode"], lens)
            self._warm_pipeline(prep.pipeline_params or self.pipeline.params, rfs, values,
                                prep.readout.estimators)
            prep.warm_s = time.perf_counter() - t0
        return prep

    def _runs_compiled(self, params: ParamSet, values: Mapping[str, Any]) -> bool:
        """Whether a scratch pipeline of ``params`` runs on kernels this process has compiled
        already (a dry run under :func:`~ttimpact_ros.core._kernels.compiled_only`; most
        changes -- a gain, a time constant -- select no other kernel)."""
        rfs = parse_receptive_fields(values["receptive_fields"])
        try:
            with _kernels.compiled_only():
                self._warm_pipeline(params, rfs, values)
        except _kernels.NotCompiled:
            return False
        return True

    def commit(self, prep: Prepared) -> None:
        """Make a :meth:`prepare` result live (call between frames; nothing in it can fail
        any more, so a frame sees all of the change or none of it)."""
        self.values = prep.values
        self.settings = typed_settings(StreamSettings, prep.values)
        if prep.pipeline_params is not None:
            self.pipeline.set_params(**{k: v for k, v in prep.changes.items()
                                        if k in SCHEMA_BY_NAME})
        if prep.receptive_fields is not None:
            self.receptive_fields = prep.receptive_fields
            self.pipeline.receptive_fields = tuple(prep.receptive_fields)
        if prep.readout is not None:
            self.readout = prep.readout
            self.readout.adopt(prep.changes)
        if any(k.startswith("frontal_") or k == "receptive_fields" for k in prep.changes):
            self.frontal = _frontal_for(prep.values, self.receptive_fields)
        if "level_confirm_s" in prep.changes or prep.receptive_fields is not None:
            # a new time, or field indices that name other fields: confirm from now on
            self.confirmation.confirm_s = float(prep.values["level_confirm_s"])
            self.confirmation.reset()
        if prep.lens is not None and self._lens is None:
            self._lens = prep.lens
        if prep.front_end is not None:
            self._frontend = prep.front_end
            self._frontend_mode = self.settings.input_mode
            self._shapes.clear()

    def apply(self, changes: Mapping[str, Any]) -> None:
        """Apply accepted parameter changes (already validated against the schema) now, all
        or nothing: :meth:`prepare` without warming, then :meth:`commit`."""
        if changes:
            self.commit(self.prepare(changes, warm=False))

    def _warm_front_end(self, fe: Any, mode: str, lens: Any) -> None:
        shapes: list[tuple[int, int]] = []
        if mode in ("auto", "panoramic"):
            shapes.append((N_ROWS, N_COLS))
        if mode in ("auto", "annular"):
            shapes.append(tuple(lens.shape))
        for shape in shapes:
            for dtype in INPUT_DTYPES:
                fe(_synthetic_native(shape, dtype, self.settings.mono16_bits),
                   scale=intensity_scale(dtype, mono16_bits=self.settings.mono16_bits))

    def _warm_pipeline(self, params: ParamSet, rfs: Sequence[BaseReceptiveField],
                       values: Mapping[str, Any],
                       estimators: Mapping[str, Any] | None = None) -> None:
        """Exercise a scratch pipeline and a scratch readout of ``values`` (the live ones are
        not touched); ``estimators``: the curves already built for ``values`` (stateless, so
        shared), else built."""
        if _kernels.AVAILABLE:
            # kernels the scratch steps below do not reach (the readout's window sums once
            # its buffer is full, the blank-view squares at the first plain wall)
            _kernels.warm_field_means()
        scratch = Pipeline(self.algorithm, params, rfs, backend=self.pipeline.backend)
        readout = readout_class(values["readout"])(values, rfs, estimators=estimators)
        dt = 1.0 / self.settings.nominal_rate_hz
        for k in range(WARMUP_STEPS):
            out = scratch.step(_synthetic_working(k), dt, stages=k == WARMUP_STEPS - 1)
            readout.step(out, dt)
            for j in range(len(rfs)):
                readout.estimate(j, k * dt, 1.0)

    # -- input -----------------------------------------------------------------------------
    @staticmethod
    def decode(msg: Any, *, topic: str = "") -> np.ndarray:
        """The luminance of an Image-like message (``height``, ``width``, ``encoding``,
        ``step``, ``is_bigendian``, ``data``: a ``sensor_msgs/Image`` or a rosbags one) in
        any encoding of :data:`~ttimpact_ros.io.image_codec.LUMINANCE_ENCODINGS`
        (:func:`~ttimpact_ros.io.image_codec.image_to_luminance`); raises
        :class:`FrameRejected` (``empty``, ``unsupported_encoding``, ``malformed``). The
        unsupported-encoding message follows image_pipeline's wording."""
        if msg.height == 0 or msg.width == 0 or len(msg.data) == 0:
            raise FrameRejected("empty", f"zero-sized image {msg.width} x {msg.height} "
                                f"({len(msg.data)} bytes)")
        try:
            return image_to_luminance(msg, topic=topic)
        except UnsupportedEncoding:
            raise FrameRejected("unsupported_encoding",
                                f"Raw image topic '{topic}' has unsupported encoding "
                                f"'{msg.encoding}' (accepted: "
                                f"{', '.join(LUMINANCE_ENCODINGS)})") from None
        except ValueError as exc:
            raise FrameRejected("malformed", f"malformed image: {exc}") from None

    @staticmethod
    def decode_compressed(msg: Any, *, topic: str = "") -> np.ndarray:
        """The luminance of a CompressedImage-like message (``format``, ``data``; JPEG or
        PNG, :func:`~ttimpact_ros.io.image_codec.compressed_to_luminance`); raises
        :class:`FrameRejected` (``empty``, ``unsupported_encoding``, ``corrupt``)."""
        if len(msg.data) == 0:
            raise FrameRejected("empty", f"empty compressed image (format '{msg.format}')")
        try:
            return compressed_to_luminance(msg, topic=topic)
        except UnsupportedEncoding as exc:
            raise FrameRejected("unsupported_encoding", str(exc)) from None
        except CorruptImage as exc:
            raise FrameRejected("corrupt", str(exc)) from None

    def _load_lens(self) -> Any:
        path = self.settings.lens_file
        return LensCalibration.from_yaml(path) if path else LensCalibration.default()

    @staticmethod
    def _new_front_end(mode: str, lens: Any) -> Any:
        return FrontEnd(lens, input_kind={"panoramic": "panorama"}.get(mode, mode))

    def _front_end(self) -> Any:
        mode = self.settings.input_mode
        if self._frontend is None or self._frontend_mode != mode:
            if self._lens is None:
                self._lens = self._load_lens()
            self._frontend = self._new_front_end(mode, self._lens)
            self._frontend_mode = mode
            self._shapes.clear()
        return self._frontend

    def working_image(self, arr: np.ndarray) -> np.ndarray:
        """The 36 x 180 float32 working image in [0, 1] of a native frame (``uint8``,
        ``uint16`` or ``float32``); raises :class:`FrameRejected`."""
        arr = np.asarray(arr)
        if arr.size == 0:
            raise FrameRejected("empty", f"zero-sized image {arr.shape}")
        if arr.ndim != 2:
            raise FrameRejected("unsupported_encoding",
                                f"expected one channel, got shape {arr.shape}")
        bits = self.settings.mono16_bits
        scale = self._scales.get((arr.dtype, bits))
        if scale is None:
            if arr.dtype.newbyteorder("=") not in (np.dtype(np.uint8), np.dtype(np.uint16),
                                                   np.dtype(np.float32)):
                raise FrameRejected("unsupported_encoding", f"unsupported pixel type "
                                    f"{arr.dtype} (accepted: mono8, mono16, 32FC1)")
            scale = self._scales[(arr.dtype, bits)] = intensity_scale(arr.dtype,
                                                                      mono16_bits=bits)
        rows, cols = arr.shape
        mode = self.settings.input_mode
        fe = self._front_end()
        lens_shape = tuple(self._lens.shape)
        shape = (rows, cols)
        if shape != (N_ROWS, N_COLS):
            if mode == "annular" and shape != lens_shape:
                raise FrameRejected("wrong_size", f"annular input must be {lens_shape[1]} x "
                                    f"{lens_shape[0]} (lens calibration), got {cols} x {rows}")
            if mode == "auto" and shape != lens_shape and not (
                    rows >= N_ROWS and cols >= N_COLS and 3.0 <= cols / rows <= 12.0):
                raise FrameRejected(
                    "wrong_size", f"image {cols} x {rows} is neither the lens calibration's "
                    f"{lens_shape[1]} x {lens_shape[0]} annulus nor a panorama "
                    f"(>= {N_COLS} x {N_ROWS}, width/height 3..12)")
            if mode == "panoramic" and (rows < 3 or cols < 8):
                raise FrameRejected("wrong_size", f"panorama {cols} x {rows} is too small")
            if shape not in self._shapes:
                if len(self._shapes) >= MAX_INPUT_SHAPES:
                    self._frontend = None
                    fe = self._front_end()
                self._shapes.add(shape)
        if arr.dtype.kind == "f":
            if arr.size <= 4 * N_ROWS * N_COLS or shape == (N_ROWS, N_COLS):
                if not np.all(np.isfinite(arr)):
                    raise FrameRejected("non_finite", "image contains NaN or inf")
        try:
            work = fe(arr, scale=scale)
        except ValueError as exc:
            raise FrameRejected("wrong_size", str(exc)) from None
        lo, hi = float(work.min()), float(work.max())
        if not (math.isfinite(lo) and math.isfinite(hi)):
            raise FrameRejected("non_finite", "image contains NaN or inf")
        if arr.dtype.kind == "f":
            if lo < -1e-6 or hi > 1.0 + 1e-6:
                raise FrameRejected("out_of_range", f"32FC1 intensities must lie in [0, 1], "
                                    f"got [{lo:g}, {hi:g}]")
        elif hi > 1.0 + 1e-6:
            self.clipped += 1
            self.events.append(("clipped", f"integer data exceed {self.settings.mono16_bits} "
                                f"bits (max {hi:g} of 1); clipped: check mono16_bits"))
        if lo < 0.0 or hi > 1.0:               # else the clip changes nothing (8 us saved)
            np.clip(work, 0.0, 1.0, out=work)
        return work

    # -- timing ----------------------------------------------------------------------------
    def interval(self, stamp: float) -> tuple[float, bool]:
        """Frame interval for ``stamp`` and whether the stream restarts; or
        :class:`FrameRejected`."""
        nominal = 1.0 / self.settings.nominal_rate_hz
        if self._last_stamp is None:
            return nominal, True
        dt = stamp - self._last_stamp
        gap = self.settings.max_frame_gap_s
        if abs(dt) < MIN_DT_S:
            raise FrameRejected("duplicate_stamp",
                                f"stamp {stamp:.6f} repeats the previous frame's")
        if dt < 0:
            if -dt > gap:
                self.handled["time_reset"] += 1
                self.events.append(("time_reset", f"time went back {-dt:.3f} s (> "
                                    f"max_frame_gap_s {gap:g}): pipeline restarted"))
                return nominal, True
            raise FrameRejected("time_backwards", f"stamp went back {-dt * 1e3:.1f} ms")
        if dt > gap:
            self.handled["time_jump"] += 1
            self.events.append(("time_jump", f"time jumped {dt:.3f} s (> max_frame_gap_s "
                                f"{gap:g}): pipeline restarted"))
            return nominal, True
        return dt, False

    # -- one frame ---------------------------------------------------------------------------
    def process(self, stamp_s: float, frame: np.ndarray, *, stages: bool = False,
                yaw_rad: float | None = None) -> FrameResult:
        """Process one native frame stamped ``stamp_s`` (s); raises :class:`FrameRejected`
        (the stream state is then unchanged). ``yaw_rad``: the camera's yaw at the frame
        (REP-103), to compensate its rotation (:meth:`Pipeline.step`)."""
        self.events = []
        work = self.working_image(frame)
        stamp = float(stamp_s)
        dt, restart = self.interval(stamp)
        if restart:
            self.pipeline.reset()
            self.readout.reset()
            self.confirmation.reset()
            if self.frontal is not None:
                self.frontal.reset()
        try:
            out = self.pipeline.step(work, dt, stages=stages, yaw_rad=yaw_rad)
        except ValueError as exc:
            raise FrameRejected("pipeline_rejected", str(exc)) from None
        self.readout.step(out, dt)
        if self.frontal is not None:
            self.frontal.step(work, stamp, yaw_rad)
        if restart:
            self._stream_start = stamp
        self._last_stamp = stamp
        start = self._stream_start if self._stream_start is not None else stamp
        running_s = stamp - start  # a stream may start at stamp 0.0
        plan = self._field_plan()
        flows = out.flow
        # flow_direction_deg's scalar math, not numpy's arctan2 (which differs in the last
        # bit); the rest of the ring in array operations (readouts.Readout.estimates)
        direction = flow_directions_deg([flows[name] for name in plan.names])
        agree = direction_agreements(np.array(direction), plan.expected_deg)
        tti, conf, level = self.readout.estimates(running_s, agree)
        energy = self.readout.values()
        # no translational flow to measure there (estimation module docstring)
        tti[plan.no_flow], conf[plan.no_flow], level[plan.no_flow] = np.nan, 0.0, LEVEL_UNKNOWN
        agree[plan.no_flow] = np.nan
        for j, k in self._frontal_index().items():
            energy[j] = self.frontal.fits[k].rate
            est = self.frontal.estimate(
                k, running_s, warmup_s=float(self.values["warmup_s"]),
                max_tti_s=float(self.values["calibration.max_tti_s"]),
                thresholds=level_thresholds(self.values))
            tti[j], conf[j], level[j], agree[j] = est.time_to_impact_s, est.confidence, \
                est.level, np.nan
        if self.values["blank_needs_motion"]:   # (off: no yaw history on the hot path)
            self._note_yaw(yaw_rad, stamp, restart)
        else:
            self._yaws.clear()                   # switched on later: an empty history
        blank = plan.blank_index[self._blank_contrasts(plan.blank, work)
                                 < plan.blank_below].tolist() if plan.blank else []
        if blank:
            # nothing in the window can move in the image: a blank surface fills it, near
            # enough to hide everything behind it (a far scene has texture); a camera that
            # does not move cannot hit it (blank_needs_motion)
            still = bool(self.values["blank_needs_motion"]) and \
                self.readout.motion_seen() is False and self._yaw_still(yaw_rad is not None)
            for j in blank:
                tti[j], conf[j], level[j] = np.nan, 1.0, LEVEL_MONITOR if still else \
                    LEVEL_WARNING
            self.blank_frames += len(blank)
            self.still_blank_frames += len(blank) if still else 0
        self.confirmation.levels(stamp, level)
        energy[~np.isfinite(energy)] = np.nan
        estimates = [
            {"receptive_field": name, "azimuth_deg": azimuth, "elevation_deg": elevation,
             "time_to_impact_s": t, "motion_energy": e, "confidence": c, "level": lv,
             "flow_direction_deg": d, "direction_agreement": a}
            for name, azimuth, elevation, t, e, c, lv, d, a in zip(
                plan.names, plan.azimuth_deg, plan.elevation_deg, _nan_once(tti),
                _nan_once(energy), conf.tolist(), level.tolist(), direction, _nan_once(agree))]
        return FrameResult(stamp, estimates, np.ascontiguousarray(out.lptc, np.float32),
                           dict(out.stages), restart)

    def _note_yaw(self, yaw_rad: float | None, stamp: float, restart: bool) -> None:
        """Keep the yaws (with their stamps) of the last :data:`STILL_YAW_WINDOW_S`; a restart
        or a frame without a yaw forgets them."""
        if restart or yaw_rad is None:
            self._yaws.clear()
        if yaw_rad is None:
            return
        while self._yaws and stamp - self._yaws[0][0] > STILL_YAW_WINDOW_S:
            self._yaws.popleft()
        self._yaws.append((stamp, float(yaw_rad)))

    def _yaw_still(self, with_yaw: bool) -> bool:
        """Whether the camera does not turn: True without a yaw; else the newest yaw within
        :data:`STILL_YAW_RATE_RAD_S` times the age of every kept yaw at least half the window
        old (younger ones are within a gyro's noise of anything), False until one is that
        old."""
        if not with_yaw:
            return True
        if not self._yaws:
            return False
        stamp, yaw = self._yaws[-1]
        old = [(t, y) for t, y in self._yaws if stamp - t >= 0.5 * STILL_YAW_WINDOW_S]
        return bool(old) and all(
            abs((yaw - y + math.pi) % (2.0 * math.pi) - math.pi)
            <= STILL_YAW_RATE_RAD_S * (stamp - t) for t, y in old)

    def _blank_contrasts(self, fields: tuple[int, ...], image: np.ndarray) -> np.ndarray:
        """:func:`window_contrast` of the fields ``fields`` (indices) on ``image`` in one
        :class:`FieldMeans` call for all of them, on the image and its square in float64
        (five windows one by one cost ~0.04 ms a frame, the squares through numpy's gather
        ~0.03 ms): the means to the bit, the mean squares to ~1e-16 (a window across the
        seam sums its float64 squares in another order)."""
        to_floor = bool(self.values["blank_to_floor"])
        key = (fields, tuple(self.receptive_fields), to_floor)
        if self._blank_key != key:
            rfs = [self.receptive_fields[j] for j in fields]
            self._blank_means = FieldMeans([to_lowest_row(rf) for rf in rfs] if to_floor
                                           else rfs)
            self._blank_key = key
        both = np.empty((2,) + image.shape)
        np.copyto(both[0], image)              # float32 -> float64 is exact
        np.square(both[0], out=both[1])
        m, m2 = self._blank_means(both).T
        var = m2 - m * m
        out = np.zeros(len(fields))
        np.divide(np.sqrt(np.maximum(var, 0.0)), m, out=out, where=m > 0.0)
        return out

    def _field_plan(self) -> "_FieldPlan":
        """What a frame's estimates take from the fields and the parameters alone
        (:class:`_FieldPlan`), built again when the fields, the flow gap
        (``min_flow_angle_deg``) or the blank-view rules' parameters change."""
        looming_below = float(self.values["blank_contrast"])
        key = (tuple(self.receptive_fields), float(self.settings.min_flow_angle_deg),
               looming_below, float(self.values["blank_ring_contrast"]) or looming_below,
               float(self.values["blank_ring_deg"]))
        if self._plan_key != key:
            self._plan = _FieldPlan.of(*key)
            self._plan_key = key
        return self._plan

    def _frontal_index(self) -> dict[int, int]:
        """Field index -> its index in the expansion readout (the looming fields)."""
        if self.frontal is None:
            return {}
        names = [rf.name for rf in self.frontal.receptive_fields]
        return {j: names.index(rf.name) for j, rf in enumerate(self.receptive_fields)
                if rf.name in names}


def _nan_once(values: np.ndarray) -> list[float]:
    """``values.tolist()`` with every NaN the one ``math.nan`` object: two equal results then
    compare equal as lists and tuples (which test identity before ``==``, and NaN equals
    nothing), as they did when each field's NaN was ``math.nan``."""
    return [v if v == v else math.nan for v in values.tolist()]


@dataclass(frozen=True)
class _FieldPlan:
    """Per receptive field (in the processor's order) what its estimate takes from the field
    alone: name, direction, whether it lies in the flow gap, the flow direction translation
    gives at its centre; and which fields the blank-view rules read, with their thresholds
    (``blank_contrast`` for the looming fields, ``blank_ring_contrast`` for the ring fields
    outside the gap within ``blank_ring_deg``, nearest the heading first)."""

    names: tuple[str, ...]
    azimuth_deg: tuple[float, ...]
    elevation_deg: tuple[float, ...]
    no_flow: np.ndarray        # bool, per field
    expected_deg: np.ndarray   # float64, per field (NaN: no flow expected)
    blank: tuple[int, ...]     # the fields the blank-view rules read
    blank_index: np.ndarray    # the same, as an index array
    blank_below: np.ndarray    # float64, each one's threshold

    @classmethod
    def of(cls, rfs: Sequence[BaseReceptiveField], gap_deg: float, looming_below: float,
           ring_below: float, ring_deg: float) -> "_FieldPlan":
        angle = [abs(wrap_deg(rf.azimuth_deg)) for rf in rfs]   # the controller's measure
        looming = [j for j, rf in enumerate(rfs) if not rf.needs_translational_flow
                   and looming_below > 0.0]
        ring = sorted((j for j, rf in enumerate(rfs) if rf.needs_translational_flow
                       and not field_in_flow_gap(rf, gap_deg) and ring_below > 0.0
                       and angle[j] <= ring_deg), key=lambda j: angle[j])
        return cls(tuple(rf.name for rf in rfs), tuple(float(rf.azimuth_deg) for rf in rfs),
                   tuple(float(rf.elevation_deg) for rf in rfs),
                   np.array([field_in_flow_gap(rf, gap_deg) for rf in rfs], bool),
                   np.array([_expected_direction(rf) for rf in rfs], np.float64),
                   tuple(looming + ring), np.array(looming + ring, np.intp),
                   np.array([looming_below] * len(looming) + [ring_below] * len(ring)))


def to_lowest_row(rf: BaseReceptiveField) -> BaseReceptiveField:
    """``rf``'s window in the working image (``N_ROWS`` x ``N_COLS``) stretched down to its
    lowest row, the columns and the top row kept (``blank_to_floor``). Why: a plain wall in
    front of a ground robot covers the window and every row below it only when it stands
    nearer than the floor that the lowest row sees; farther, the floor's texture shows
    beneath it. A kind without a plain window is returned as it is."""
    if not isinstance(rf, ReceptiveField):
        return rf
    rows, _ = rf.window()
    height = N_ROWS - rows.start
    if height == rows.stop - rows.start:
        return rf
    centre = rows.start + (height - 1) / 2.0           # of rows.start .. N_ROWS - 1
    return dataclasses.replace(rf, elevation_deg=float(elevation_of_row(centre)),
                               height_px=height)


def window_contrast(rf: BaseReceptiveField, image: np.ndarray) -> float:
    """The RMS contrast of ``image`` in ``rf``'s window: the standard deviation of the pixels
    (as the field weighs them) over their mean; 0 for a window with no light."""
    m = float(rf.mean(image))
    if not m > 0.0:
        return 0.0
    var = float(rf.mean(np.square(image, dtype=np.float64))) - m * m
    return math.sqrt(max(var, 0.0)) / m


def _frontal_for(values: Mapping[str, Any], rfs: Sequence[BaseReceptiveField]
                 ) -> FrontalScale | None:
    """The expansion readout of the looming fields of ``rfs`` when ``frontal_readout`` is
    ``expansion`` and there are some (None otherwise)."""
    looming = [rf for rf in rfs if not rf.needs_translational_flow]
    if values.get("frontal_readout") != "expansion" or not looming:
        return None
    return FrontalScale(looming, FrontalSettings(min_t=float(values["frontal_min_t"]),
                                                 tau_s=float(values["frontal_tau_s"]),
                                                 halves=bool(values["frontal_halves"])))


def _expected_direction(rf: BaseReceptiveField) -> float:
    """The flow direction forward translation gives at the field's centre (deg)."""
    return translation_flow_direction_deg(rf.azimuth_deg, rf.elevation_deg)


# -- synthetic warm-up frames ----------------------------------------------------------------
def _synthetic_working(k: int) -> np.ndarray:
    """36 x 180 float32 in [0.2, 0.8]: a fixed random texture shifted ``k`` columns (motion,
    so every stage computes on non-trivial values)."""
    rng = np.random.default_rng(14)
    tex = 0.2 + 0.6 * rng.random((N_ROWS, N_COLS), dtype=np.float32)
    return np.ascontiguousarray(np.roll(tex, k, axis=1))


def _synthetic_native(shape: tuple[int, int], dtype: np.dtype, mono16_bits: int
                      ) -> np.ndarray:
    """A native frame of ``shape`` and ``dtype`` with in-range data (a ramp)."""
    ramp = np.linspace(0.2, 0.8, shape[0] * shape[1], dtype=np.float32).reshape(shape)
    if dtype.kind == "f":
        return ramp.astype(dtype)
    top = 255 if dtype.itemsize == 1 else (1 << int(mono16_bits)) - 1
    return np.round(ramp * top).astype(dtype)

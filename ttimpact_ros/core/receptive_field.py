"""Receptive fields: named regions of the LPTC map whose mean is one motion-energy value.

The paper's receptive field (3.2.5) is "the mean of a window 2 pixels wide and 8 pixels high
centred around the horizon and the left extreme": azimuth +90 deg (LEFT, between columns
89|90), elevation 0 deg (row 25.09), 2 x 8 pixels -> columns 89-90, rows 22-29.

Kinds: every shape is one subclass of :class:`BaseReceptiveField` plus one entry of
:data:`RECEPTIVE_FIELD_KINDS`; :func:`parse_receptive_field` dispatches on the kind. Specs (the
form of the ROS parameter ``receptive_fields``):

* ``"name:azimuth_deg[:elevation_deg[:width_px[:height_px]]]"``, e.g. ``"left:90:0:2:8"``:
  the default kind, ``window`` (:class:`ReceptiveField`);
* ``"kind/name:fields..."``: an explicit kind, e.g. ``"window/left:90:0:2:8"`` (the same
  window). The fields after the name are the kind's own. A ``/`` cannot occur in a name, so
  the two forms never overlap.
"""
from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from functools import lru_cache
from typing import ClassVar, Iterable, Sequence

import numpy as np

from . import _kernels
from .geometry import (ELEVATION_BOTTOM_DEG, ELEVATION_TOP_DEG, N_COLS, N_ROWS,
                       column_of_azimuth, row_of_elevation)

#: The kind of a spec without an explicit ``kind/`` prefix.
DEFAULT_KIND: str = "window"
#: Separates an explicit kind from the name in a spec (``"kind/name:..."``).
KIND_SEPARATOR: str = "/"


def check_name(name: str) -> None:
    """Raise ``ValueError`` unless ``name`` is a valid receptive-field name (alphanumeric with
    ``_`` or ``-``: it becomes part of topic names, file keys and CSV columns)."""
    if not name or not name.replace("_", "").replace("-", "").isalnum():
        raise ValueError(f"receptive field name must be alphanumeric (with _ or -), "
                         f"got {name!r}")


class BaseReceptiveField(ABC):
    """Base of the receptive-field kinds (one subclass per shape).

    Subclasses must provide

    * ``kind`` (class attribute): the kind's name, its key in :data:`RECEPTIVE_FIELD_KINDS`
      and the prefix of its specs;
    * ``name``, ``azimuth_deg``, ``elevation_deg``: the field's name and the direction it is
      centred on (REP-103 azimuth: 0 heading, +90 left; elevation above the horizon) -- the
      fields an estimate message carries;
    * :meth:`from_spec` (classmethod): build one from a spec's ``:``-separated fields,
      the name first, raising ``ValueError`` that quotes the spec when they do not fit;
    * :meth:`spec_fields`: the fields after the name, so that
      ``parse_receptive_field(rf.spec()) == rf``;
    * :meth:`mean`: the field's motion energy of an LPTC map (``float``) or of a batch of
      maps (``(B,)`` array).
    """

    kind: ClassVar[str]
    #: whether the field measures translational flow, so that it reports nothing within
    #: ``min_flow_angle_deg`` of the heading or the tail (``False``: the kind reads another
    #: cue there, e.g. ``looming``'s image expansion ahead)
    needs_translational_flow: ClassVar[bool] = True
    name: str
    azimuth_deg: float
    elevation_deg: float

    @classmethod
    @abstractmethod
    def from_spec(cls, parts: Sequence[str], spec: str) -> "BaseReceptiveField":
        """Build from the stripped fields ``parts`` (name first) of the spec ``spec``."""

    @abstractmethod
    def spec_fields(self) -> tuple[str, ...]:
        """The spec's fields after the name."""

    @abstractmethod
    def mean(self, lptc: np.ndarray) -> float | np.ndarray:
        """Motion energy of an LPTC map (float) or a batch of maps (``(B,)`` array)."""

    def flat_indices(self, n_rows: int, n_cols: int) -> np.ndarray | None:
        """The flat pixel indices (row-major) whose plain mean is :meth:`mean`, or ``None``
        for a kind whose mean is not one (then :class:`FieldMeans` calls :meth:`mean`)."""
        return None

    def spec(self) -> str:
        """The spec this field parses from (no kind prefix for the default kind)."""
        body = ":".join((self.name, *self.spec_fields()))
        return body if self.kind == DEFAULT_KIND else f"{self.kind}{KIND_SEPARATOR}{body}"


@dataclass(frozen=True)
class ReceptiveField(BaseReceptiveField):
    """Kind ``window``: a window of ``width_px`` x ``height_px`` pixels centred on a direction.

    ``azimuth_deg`` follows REP-103 (0 heading, +90 left); ``elevation_deg`` is above the
    horizon. Windows wrap around the 360 deg seam. Sizes are in pixels of the 36 x 180
    working image and scale with other image sizes.
    """

    kind: ClassVar[str] = "window"

    name: str
    azimuth_deg: float
    elevation_deg: float = 0.0
    width_px: int = 2
    height_px: int = 8

    def __post_init__(self) -> None:
        check_name(self.name)
        for field_name in ("azimuth_deg", "elevation_deg"):
            if not math.isfinite(getattr(self, field_name)):
                raise ValueError(f"receptive field '{self.name}': {field_name} must be finite")
        if not (int(self.width_px) == self.width_px and 1 <= self.width_px <= N_COLS):
            raise ValueError(f"receptive field '{self.name}': width_px must be an integer in "
                             f"[1, {N_COLS}], got {self.width_px!r}")
        if not (int(self.height_px) == self.height_px and 1 <= self.height_px <= N_ROWS):
            raise ValueError(f"receptive field '{self.name}': height_px must be an integer in "
                             f"[1, {N_ROWS}], got {self.height_px!r}")

    @classmethod
    def from_spec(cls, parts: Sequence[str], spec: str) -> "ReceptiveField":
        """``name:azimuth_deg[:elevation_deg[:width_px[:height_px]]]``, e.g.
        ``"left:90:0:2:8"``."""
        if not 2 <= len(parts) <= 5:
            raise ValueError(f"receptive field spec {spec!r} must be "
                             "'name:azimuth_deg[:elevation_deg[:width_px[:height_px]]]'")
        try:
            nums = [float(p) for p in parts[1:3]] + [int(p) for p in parts[3:]]
        except ValueError:
            raise ValueError(f"receptive field spec {spec!r} has a non-numeric field") from None
        return cls(parts[0], *nums)

    @staticmethod
    def parse(spec: str) -> BaseReceptiveField:
        """Alias of :func:`parse_receptive_field` (kept for existing callers)."""
        return parse_receptive_field(spec)

    def spec_fields(self) -> tuple[str, ...]:
        return (f"{self.azimuth_deg:g}", f"{self.elevation_deg:g}", f"{self.width_px}",
                f"{self.height_px}")

    def window(self, n_rows: int = N_ROWS, n_cols: int = N_COLS) -> tuple[slice, np.ndarray]:
        """Row slice and (wrapped) column indices of the window in an image of this shape."""
        return _window(self, n_rows, n_cols)

    def flat_indices(self, n_rows: int, n_cols: int) -> np.ndarray:
        """The window's flat pixel indices, row by row (the order :meth:`mean` sums)."""
        rows, cols = self.window(n_rows, n_cols)
        return (np.arange(rows.start, rows.stop)[:, None] * n_cols + cols[None, :]).ravel()

    def mean(self, lptc: np.ndarray) -> float | np.ndarray:
        """Window mean of an LPTC map (float) or a batch of maps (``(B,)`` array)."""
        rows, cols = self.window(lptc.shape[-2], lptc.shape[-1])
        value = lptc[..., rows, :][..., cols].mean(axis=(-2, -1), dtype=np.float64)
        return float(value) if lptc.ndim == 2 else value


@lru_cache(maxsize=256)
def _window(rf: ReceptiveField, n_rows: int, n_cols: int) -> tuple[slice, np.ndarray]:
    width = max(1, round(rf.width_px * n_cols / N_COLS))
    height = max(1, min(n_rows, round(rf.height_px * n_rows / N_ROWS)))
    col_c = column_of_azimuth(rf.azimuth_deg, n_cols)
    row_c = row_of_elevation(rf.elevation_deg, n_rows)
    # Round half up, so a 2-px window centred on 89.5 covers 89-90 and an 8-row window on
    # the horizon (25.09) covers 22-29.
    c0 = math.floor(col_c - (width - 1) / 2.0 + 0.5)
    r0 = math.floor(row_c - (height - 1) / 2.0 + 0.5)
    r0 = min(max(r0, 0), n_rows - height)
    cols = np.arange(c0, c0 + width) % n_cols
    cols.setflags(write=False)
    return slice(r0, r0 + height), cols


@dataclass(frozen=True)
class LoomingField(ReceptiveField):
    """Kind ``looming`` (experimental): a window exactly as ``window``, but exempt from the
    heading/tail rule (``min_flow_angle_deg``). Meant for a wide window centred on the
    heading, e.g. ``"looming/ahead:0:0:16:8"``: an obstacle ahead expands away from the
    heading, which the opponent output (#5) counts as positive on both halves, so the
    window's mean energy grows as the obstacle approaches. Its direction agreement is not
    used (the mean flow of a symmetric expansion cancels)."""

    kind: ClassVar[str] = "looming"
    needs_translational_flow: ClassVar[bool] = False


def paper_receptive_field() -> ReceptiveField:
    """The paper's 2 x 8 window at the left perpendicular on the horizon (section 3.2.5)."""
    return ReceptiveField("left", 90.0, 0.0, 2, 8)


#: Fields of the default ring (every 22.5 deg of azimuth).
RING_FIELDS: int = 16


def ring_field_name(azimuth_deg: float) -> str:
    """Name of a ring field at ``azimuth_deg`` (wrapped to (-180, 180]): ``left`` (+90),
    ``right`` (-90), ``front`` (0), ``rear`` (180), else the side and the whole degrees from
    the heading (``left22`` = +22.5, ``right45`` = -45, ``left157`` = +157.5): no ``-``, so
    the names are valid in ROS names too."""
    az = -((-float(azimuth_deg) + 180.0) % 360.0) + 180.0
    special = {90.0: "left", -90.0: "right", 0.0: "front", 180.0: "rear"}
    if az in special:
        return special[az]
    return f"{'left' if az > 0 else 'right'}{int(abs(az))}"


def ring_receptive_fields(n: int = RING_FIELDS, width_px: int = 2, height_px: int = 8,
                          elevation_deg: float = 0.0) -> list[ReceptiveField]:
    """``n`` windows of ``width_px`` x ``height_px`` at ``elevation_deg``, every ``360 / n``
    deg of azimuth from the heading, ordered by azimuth from -180 (exclusive) to +180 and
    named by :func:`ring_field_name`. With the defaults (16, 2 x 8, horizon) the field at +90
    is the paper's ``left:90:0:2:8``."""
    if not (int(n) == n and 1 <= n <= N_COLS):
        raise ValueError(f"a ring needs an integer number of fields in [1, {N_COLS}], got {n!r}")
    step = 360.0 / int(n)
    azimuths = sorted({-((-(k * step) + 180.0) % 360.0) + 180.0 for k in range(int(n))})
    fields = [ReceptiveField(ring_field_name(az), az, float(elevation_deg), width_px,
                             height_px) for az in azimuths]
    names = [f.name for f in fields]
    if len(set(names)) != len(names):
        raise ValueError(f"a ring of {n} fields has azimuths closer than 1 deg: names {names}")
    return fields


def ring_specs(n: int = RING_FIELDS, width_px: int = 2, height_px: int = 8,
               elevation_deg: float = 0.0) -> list[str]:
    """The specs of :func:`ring_receptive_fields` (the processor's default
    ``receptive_fields``)."""
    return [rf.spec() for rf in ring_receptive_fields(n, width_px, height_px, elevation_deg)]


#: The frontal looming field of the processor's default: 16 columns (32 deg) x 8 rows
#: centred on the heading, where the ring's fields report nothing. Its width was chosen on the
#: closed-loop benchmark's seed-100 worlds (docs/results/closed_loop.md); calibrated on head-on drives.
AHEAD_LOOMING_SPEC: str = "looming/ahead:0:0:16:8"


#: The window (columns, rows) of the ring the interpolation readout reads, the processor's
#: default since that readout became the default: chosen on the fit drives of the closed-loop
#: accuracy runs (6 x 12 scored 0.80-0.82, 10 x 12 0.77; docs/accuracy.md). A wider window
#: holds more texture for the least squares; the energy readout keeps the paper's 2 x 8.
INTERPOLATION_WINDOW_PX: tuple[int, int] = (6, 12)


def energy_receptive_field_specs() -> list[str]:
    """The receptive fields of the energy readout's calibration: the ring of the paper's
    2 x 8 windows (:func:`ring_specs`) and the frontal looming field
    (:data:`AHEAD_LOOMING_SPEC`) -- the fields ``config/calibration_algorithm5.yaml`` holds
    curves for (``config/processor_energy.yaml``)."""
    return ring_specs() + [AHEAD_LOOMING_SPEC]


def default_receptive_field_specs() -> list[str]:
    """The processor's default ``receptive_fields``: the ring of
    :data:`INTERPOLATION_WINDOW_PX` windows, read by the default interpolation readout, and
    the frontal looming field (:data:`AHEAD_LOOMING_SPEC`), which keeps the energy readout
    and its shipped curve."""
    w, h = INTERPOLATION_WINDOW_PX
    return ring_specs(width_px=w, height_px=h) + [AHEAD_LOOMING_SPEC]


@lru_cache(maxsize=1024)      # a pure function of a field's fixed direction, asked per frame
def translation_flow_direction_deg(azimuth_deg: float, elevation_deg: float = 0.0,
                                   n_rows: int = N_ROWS, n_cols: int = N_COLS) -> float:
    """Direction (deg) of the image motion that forward translation causes at a direction, in
    the convention of ``TimeToImpact.flow_direction_deg``: 0 = towards increasing azimuth
    (to the left in REP-103, i.e. towards decreasing column), 90 = up (increasing elevation),
    in the working image's pixels; ``NaN`` at the heading and the tail, where the flow
    vanishes.

    Moving along the heading ``x``, a point in the unit direction ``d`` moves away from the
    focus of expansion: its angular velocity is ``-(x - (x.d) d) v / L``, with components
    ``sin(az)`` along azimuth and ``sin(el) cos(az)`` along elevation; in pixels the azimuth
    component is ``1 / cos(el)`` wider (columns span azimuth) and each is divided by its
    degrees per pixel. On the horizon this is 0 on the left half (motion towards the tail)
    and 180 on the right half.
    """
    az, el = math.radians(float(azimuth_deg)), math.radians(float(elevation_deg))
    deg_row = (ELEVATION_TOP_DEG - ELEVATION_BOTTOM_DEG) / (n_rows - 1)
    deg_col = 360.0 / n_cols
    u = math.sin(az) / max(math.cos(el), 1e-9) / deg_col
    w = math.sin(el) * math.cos(az) / deg_row
    if math.hypot(u, w) < 1e-9:
        return math.nan
    return math.degrees(math.atan2(w, u))


def flow_direction_deg(emd_h: float, emd_v: float) -> float:
    """The ``flow_direction_deg`` convention (:func:`translation_flow_direction_deg`) of a
    mean EMD output: ``E_h`` is positive for motion towards increasing column (decreasing
    azimuth), ``E_v`` for upward motion (:mod:`.emd`), so the direction is
    ``atan2(E_v, -E_h)``; ``NaN`` when both are 0 (no motion) or not finite."""
    return flow_directions_deg([(emd_h, emd_v)])[0]


def flow_directions_deg(flows: Iterable[tuple[float, float]]) -> list[float]:
    """:func:`flow_direction_deg` of each ``(E_h, E_v)`` pair (the rule lives here), in
    scalar math (numpy's ``arctan2`` differs in the last bit) without a Python call per
    field."""
    isfinite, atan2, degrees, nan = math.isfinite, math.atan2, math.degrees, math.nan
    out = []
    for a, b in flows:
        h, v = float(a), float(b)
        out.append(degrees(atan2(v, -h)) if isfinite(h) and isfinite(v) and
                   (h != 0.0 or v != 0.0) else nan)
    return out


def angle_from_axis_deg(azimuth_deg: float) -> float:
    """Smallest angle (deg, 0..90) between a direction's azimuth and the line of travel
    (the heading 0 or the tail 180)."""
    a = abs(float(azimuth_deg)) % 180.0
    return min(a, 180.0 - a)


#: Map dtypes :func:`~ttimpact_ros.core._kernels.field_means` reads (numpy's pairwise sum in
#: float64 of either: a float32 map's pixels widened, a float64 map's as they are).
_KERNEL_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))


class FieldMeans:
    """The means of many receptive fields over a map or a batch of maps:
    ``FieldMeans(rfs)(maps)`` is ``(n,)`` float64 (or ``(n,) + batch`` for maps of shape
    ``batch + (rows, cols)``), entry ``i`` equal to ``rfs[i].mean(maps)`` to the bit for
    float32 maps (the same pixels summed in float64 in numpy's pairwise order); float64
    maps are summed in the same order, which for a batch can differ from ``mean`` over
    the strided window in the last bit.

    The plan of a frame shape is built once: every field's flat pixel indices in one array
    with its offsets. With numba installed, float32 and float64 maps are read by one kernel
    call for all fields and all maps (:func:`~ttimpact_ros.core._kernels.field_means`);
    otherwise, and for other dtypes, one numpy gather per window size. Kinds without
    :meth:`~BaseReceptiveField.flat_indices` fall back to their own ``mean``.
    """

    def __init__(self, rfs: Sequence[BaseReceptiveField]) -> None:
        self.rfs = tuple(rfs)
        self._plans: dict[tuple[int, int], _MeansPlan] = {}

    def _plan(self, n_rows: int, n_cols: int) -> "_MeansPlan":
        plan = self._plans.get((n_rows, n_cols))
        if plan is None:
            plan = self._plans[(n_rows, n_cols)] = _MeansPlan(self.rfs, n_rows, n_cols)
        return plan

    def __call__(self, maps: np.ndarray) -> np.ndarray:
        n_rows, n_cols = maps.shape[-2:]
        batch = maps.shape[:-2]
        plan = self._plan(n_rows, n_cols)
        if plan.fused and maps.dtype in _KERNEL_DTYPES:
            flat = np.ascontiguousarray(maps).reshape(-1, n_rows * n_cols)
            out = np.empty((len(self.rfs), flat.shape[0]), dtype=np.float64)
            _kernels.field_means_any(flat, plan.indices, plan.offsets, out)
            return out.reshape((len(self.rfs),) + batch)
        return plan.numpy_means(self.rfs, maps)

    def pair(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """``(2, n) + batch``: the means of ``a`` and of ``b`` (same shape), as
        ``np.stack([self(a), self(b)])`` without stacking the maps."""
        n_rows, n_cols = a.shape[-2:]
        plan = self._plan(n_rows, n_cols)
        if not (plan.fused and a.dtype == b.dtype == np.float32):
            return np.stack([self(a), self(b)])
        out = np.empty((2, len(self.rfs), a.size // (n_rows * n_cols)), dtype=np.float64)
        for k, m in enumerate((a, b)):
            _kernels.field_means_any(np.ascontiguousarray(m).reshape(-1, n_rows * n_cols),
                                     plan.indices, plan.offsets, out[k])
        return out.reshape((2, len(self.rfs)) + a.shape[:-2])


class _MeansPlan:
    """The fields' pixels in a frame of one shape: for the kernel, all flat indices in one
    array and each field's offsets into it (``fused``: every field has indices and numba is
    installed); for numpy, one ``(positions, indices)`` gather per window size."""

    def __init__(self, rfs: Sequence[BaseReceptiveField], n_rows: int, n_cols: int) -> None:
        groups: dict[int, tuple[list[int], list[np.ndarray]]] = {}
        other: list[int] = []
        flat: list[np.ndarray] = []
        for i, rf in enumerate(rfs):
            idx = rf.flat_indices(n_rows, n_cols)
            if idx is None:
                other.append(i)
                continue
            flat.append(idx)
            pos, rows = groups.setdefault(int(idx.size), ([], []))
            pos.append(i)
            rows.append(idx)
        self.groups = [(np.array(pos), np.stack(rows)) for pos, rows in groups.values()]
        self.groups += [(np.array([i]), np.empty((0, 0), np.intp)) for i in other]
        self.fused = _kernels.AVAILABLE and not other
        self.indices = np.concatenate(flat).astype(np.intp) if flat else np.empty(0, np.intp)
        self.offsets = np.cumsum([0] + [f.size for f in flat]).astype(np.intp)

    def numpy_means(self, rfs: Sequence[BaseReceptiveField], maps: np.ndarray) -> np.ndarray:
        n_rows, n_cols = maps.shape[-2:]
        batch = maps.shape[:-2]
        out = np.empty((len(rfs),) + batch, dtype=np.float64)
        flat = maps.reshape(batch + (n_rows * n_cols,))
        for pos, idx in self.groups:
            if idx.size == 0:
                out[pos[0]] = rfs[int(pos[0])].mean(maps)
                continue
            g = flat[..., idx]                               # batch + (k, m)
            m = g.mean(axis=-1, dtype=np.float64)            # batch + (k,)
            out[pos] = np.moveaxis(m, -1, 0) if batch else m
        return out


#: kind name -> class: every receptive-field shape (a new one is a class plus an entry here).
RECEPTIVE_FIELD_KINDS: dict[str, type[BaseReceptiveField]] = {
    ReceptiveField.kind: ReceptiveField,
    LoomingField.kind: LoomingField,
}


def parse_receptive_field(spec: str) -> BaseReceptiveField:
    """A receptive field from its spec (module docstring): ``"kind/name:fields..."``, or
    without ``kind/`` the default kind ``window``. Raises ``ValueError`` quoting the spec."""
    text = str(spec)
    parts = [p.strip() for p in text.split(":")]
    kind = DEFAULT_KIND
    if KIND_SEPARATOR in parts[0]:
        kind, parts[0] = (p.strip() for p in parts[0].split(KIND_SEPARATOR, 1))
    cls = RECEPTIVE_FIELD_KINDS.get(kind)
    if cls is None:
        raise ValueError(f"receptive field spec {text!r} has an unknown kind {kind!r} "
                         f"(known: {sorted(RECEPTIVE_FIELD_KINDS)})")
    return cls.from_spec(parts, text)


def parse_receptive_fields(
        specs: Iterable[str | BaseReceptiveField]) -> list[BaseReceptiveField]:
    """A list of receptive fields from specs (or ready-made fields, passed through): at least
    one, with unique names. Raises ``ValueError`` naming the problem."""
    if isinstance(specs, (str, BaseReceptiveField)):
        raise ValueError(f"receptive fields must be a list of specs, got one: {specs!r}")
    rfs = [s if isinstance(s, BaseReceptiveField) else parse_receptive_field(s) for s in specs]
    if not rfs:
        raise ValueError("receptive_fields must name at least one receptive field")
    names = [rf.name for rf in rfs]
    if len(set(names)) != len(names):
        raise ValueError(f"receptive field names must be unique, got {names}")
    return rfs

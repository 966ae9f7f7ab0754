"""Why a collision happened (``ttimpact avoid --explain``): one row per collision of the
avoidance benchmark, from the last :data:`WINDOW_S` s the episode kept (docs/results/closed_loop.md,
"Explaining collisions").

For a collision the row names:

* the world, its kind, the surface hit and its texture family;
* the contact: the bearing of the nearest surface point from the heading at contact, and
  the field that should have warned -- the one the method reads closest to that bearing
  (a looming field for the frontal cone, never a field it blanks at the heading or tail);
* what that field reported in the window: the shortest seconds, the first WARNING (or
  ALERT) and how long before contact it came, the true ``L / v`` in its window then, the
  share of frames it was UNKNOWN and the share masked by the turning gate, its mean
  confidence;
* the controller: the share of each state in the window, the state at the first warning and
  at contact, and how far the heading turned;
* a cause class (:data:`CAUSES`), decided in this order:

  ``turned into it``
      at the window's start the contact point lay outside the controller's field of regard
      and the robot turned towards it (by more than :data:`TURN_DEG`);
  ``not seen``
      the field never reported WARNING or ALERT in the window (a blank view's WARNING, with
      NaN seconds, is a warning: the controller turns on it);
  ``seen late``
      its first warning came only after the true time had fallen under :data:`LATE_S`;
  ``seen, wrong choice``
      it warned in time, and the controller still drove into the surface.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from ttimpact_ros.processing.avoidance import wrap_deg
from ttimpact_ros.processing.estimation import LEVEL_UNKNOWN, LEVEL_WARNING, in_flow_gap
from ttimpact_ros.sim.camera import PanoramicCamera
from ttimpact_ros.sim.courses import AvoidWorld

__all__ = ["CAUSES", "COLLISION_KEYS", "LATE_S", "TURN_DEG", "WINDOW_S", "FieldView",
           "StepWindow", "explain_collision"]

#: Seconds before contact a row looks at (and the episode keeps).
WINDOW_S: float = 2.0
#: A warning that comes after the true time (the camera's range over the speed) fell under
#: this is late: a robot at 0.25 m/s then has 250 mm to the surface, 100 mm of it before its
#: 150 mm body touches -- less than it needs to stop and turn.
LATE_S: float = 1.0
#: A heading change larger than this towards a surface outside the field of regard turned
#: the robot into it.
TURN_DEG: float = 20.0
#: Cause classes, in the order they are decided (module docstring).
CAUSES: tuple[str, ...] = ("turned into it", "not seen", "seen late", "seen, wrong choice")
#: Keys of a row (the JSON's ``collisions_explained`` entries; the table's columns).
COLLISION_KEYS: tuple[str, ...] = (
    "world", "method", "kind", "surface", "texture", "contact_bearing_deg", "field",
    "field_azimuth_deg", "reported_min_s", "first_warning_before_contact_s",
    "true_s_at_first_warning", "unknown_share", "masked_share", "mean_confidence",
    "state_share", "state_at_first_warning", "state_at_contact", "heading_turn_deg",
    "bearing_at_window_start_deg", "cause")
#: Bearings scanned for the contact point (deg).
_SCAN_STEP_DEG: float = 1.0


@dataclass(frozen=True)
class FieldView:
    """One field as the method reads it: its name, azimuth (deg from the heading), whether
    it measures translational flow (a ring field) or expansion (a looming one), and its
    window's width (deg of azimuth)."""

    name: str
    azimuth_deg: float
    translational: bool
    width_deg: float = 0.0


@dataclass
class StepWindow:
    """The last steps of an episode (at most :data:`WINDOW_S` s): per step the pose, the
    speed, the controller state and the estimates the controller got (after the turning
    gate), ``(steps, fields)`` arrays; ``masked`` the steps the gate masked."""

    t_s: np.ndarray
    x_mm: np.ndarray
    y_mm: np.ndarray
    heading_rad: np.ndarray
    v_m_s: np.ndarray
    state: Sequence[str]
    tti_s: np.ndarray
    level: np.ndarray
    confidence: np.ndarray
    masked: np.ndarray


def _contact_bearing_deg(world: AvoidWorld, x: float, y: float, heading_rad: float,
                         height_mm: float) -> tuple[float, tuple[float, float]]:
    """The bearing (deg from the heading, REP-103) of the nearest surface at the camera's
    height, and that point (mm)."""
    az = np.arange(-180.0, 180.0, _SCAN_STEP_DEG)
    h = math.degrees(heading_rad)
    ranges = [world.scene.range_at(x, y, h + a, height_mm) for a in az]
    k = int(np.argmin(ranges))
    a = math.radians(h + az[k])
    return float(az[k]), (x + ranges[k] * math.cos(a), y + ranges[k] * math.sin(a))


def _field_for(bearing_deg: float, fields: Sequence[FieldView],
               min_flow_angle_deg: float) -> int:
    """The field the method reads closest to ``bearing_deg``: a looming field inside the
    heading gap, else the nearest ring field outside it."""
    def usable(f: FieldView) -> bool:
        return not f.translational or not in_flow_gap(f.azimuth_deg, min_flow_angle_deg)

    looming_cone = in_flow_gap(bearing_deg, min_flow_angle_deg) and abs(bearing_deg) < 90.0
    pool = [j for j, f in enumerate(fields) if usable(f)
            and (not f.translational) == looming_cone] or \
        [j for j, f in enumerate(fields) if usable(f)]
    return min(pool, key=lambda j: abs(wrap_deg(fields[j].azimuth_deg - bearing_deg)))


def _true_s(world: AvoidWorld, w: StepWindow, f: FieldView, height_mm: float) -> np.ndarray:
    """``L / v`` of the nearest surface inside a field's window (its azimuth span, sampled
    every :data:`_SCAN_STEP_DEG`) at each step of the window; +inf when not moving. The
    window, not the centre ray: a post can pass through a window beside its centre."""
    half = 0.5 * f.width_deg
    offsets = np.arange(-half, half + 1e-9, _SCAN_STEP_DEG) if half > 0 else np.zeros(1)
    out = np.full(w.t_s.size, math.inf)
    for k in range(w.t_s.size):
        v = float(w.v_m_s[k]) * 1000.0
        if v > 0:
            h = math.degrees(float(w.heading_rad[k])) + f.azimuth_deg
            out[k] = min(world.scene.range_at(float(w.x_mm[k]), float(w.y_mm[k]), h + o,
                                              height_mm) for o in offsets) / v
    return out


def _cause(turned_in: bool, first: int | None, truth_at_first: float) -> str:
    if turned_in:
        return CAUSES[0]
    if first is None:
        return CAUSES[1]
    if truth_at_first < LATE_S:
        return CAUSES[2]
    return CAUSES[3]


def explain_collision(world: AvoidWorld, method: str, hit: tuple[str, str], window: StepWindow,
                      fields: Sequence[FieldView], *,
                      min_flow_angle_deg: float, field_of_regard_deg: float) -> dict[str, Any]:
    """The row of one collision (module docstring; keys :data:`COLLISION_KEYS`).

    A field warns where its level is WARNING or ALERT -- what the controller acts on, a
    blank view's warning with NaN seconds included; ``min_flow_angle_deg``: the heading/tail
    gap the method blanks; ``field_of_regard_deg``: the controller's."""
    if window.t_s.size == 0:
        raise ValueError("an empty window explains nothing")
    height = float(PanoramicCamera().height_mm)
    last = window.t_s.size - 1
    bearing, point = _contact_bearing_deg(world, float(window.x_mm[last]),
                                          float(window.y_mm[last]),
                                          float(window.heading_rad[last]), height)
    j = _field_for(bearing, fields, min_flow_angle_deg)
    f = fields[j]
    tti, level = window.tti_s[:, j], window.level[:, j]
    # the level the controller got: a blank view warns with NaN seconds (blank_contrast)
    warned = np.flatnonzero(level >= LEVEL_WARNING)
    first = int(warned[0]) if warned.size else None
    truth = _true_s(world, window, f, height)
    t_contact = float(window.t_s[last])
    # where the contact point lay when the window opened, and how the robot turned since
    start_bearing = wrap_deg(math.degrees(math.atan2(point[1] - float(window.y_mm[0]),
                                                     point[0] - float(window.x_mm[0])))
                             - math.degrees(float(window.heading_rad[0])))
    turn = wrap_deg(math.degrees(float(window.heading_rad[last] - window.heading_rad[0])))
    turned_in = abs(start_bearing) > field_of_regard_deg and abs(turn) > TURN_DEG and \
        turn * start_bearing > 0
    states = list(window.state)
    finite = tti[np.isfinite(tti)]
    known = level != LEVEL_UNKNOWN
    return {
        "world": world.name, "method": method, "kind": world.kind,
        "surface": hit[0], "texture": hit[1],
        "contact_bearing_deg": round(bearing, 1), "field": f.name,
        "field_azimuth_deg": float(f.azimuth_deg),
        "reported_min_s": float(finite.min()) if finite.size else None,
        "first_warning_before_contact_s": None if first is None
        else round(t_contact - float(window.t_s[first]), 3),
        "true_s_at_first_warning": None if first is None else
        (None if not math.isfinite(truth[first]) else round(float(truth[first]), 3)),
        "unknown_share": round(float(np.mean(~known)), 3),
        "masked_share": round(float(np.mean(window.masked)), 3),
        "mean_confidence": round(float(np.mean(window.confidence[:, j])), 3),
        "state_share": {s: round(states.count(s) / len(states), 3)
                        for s in dict.fromkeys(states)},
        "state_at_first_warning": None if first is None else states[first],
        "state_at_contact": states[last],
        "heading_turn_deg": round(turn, 1),
        "bearing_at_window_start_deg": round(start_bearing, 1),
        "cause": _cause(turned_in, first, float(truth[first]) if first is not None
                        else math.nan),
    }


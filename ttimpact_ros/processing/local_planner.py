"""A local planner on the obstacle memory (no rclpy): steer around what the fields saw
instead of reacting to what they see now.

The reactive controller (:mod:`.avoidance`) answers each frame's levels. Its two failures
in closed loop are structural: a time to impact ``L / v`` grows as the robot slows, so a
level that makes it slow down goes away, and what a side field saw is forgotten by the time
the robot turns towards it. This planner works on ranges instead: every confident estimate
becomes a point at ``v tau`` (eq. 15) in :class:`~.obstacle_memory.ObstacleMemory`, moved by
odometry, and each command is chosen against all the points the memory holds.

Per command (a vector-field-histogram step, in the robot frame, REP-103):

- **free distance** of each candidate heading ``theta`` (``-max_candidate_deg`` to
  ``+max_candidate_deg``, ``candidate_step_deg`` apart): how far the robot's swept corridor
  (half-width ``body_radius_m + margin_m``) reaches along ``theta`` before the remembered
  points inside it add up to ``min_weight`` (each point weighs ``exp(-age / decay_s)``). A
  single flickering estimate is a point of weight <= 1; a surface a field reads for a tenth
  of a second at 100 Hz is ten. The distance is capped at ``horizon_m``;
- **heading**: of the candidates whose free distance reaches ``clear_distance_m``, the one
  nearest the preferred bearing (the goal's, or straight ahead), with ``turn_cost`` per
  radian of change from the last chosen heading (no dithering between two gaps); where none
  does, the one with the most room. A detour keeps to the side of the preferred bearing it
  took first, while that side has a free heading, until the preferred bearing is free to
  the horizon (a detour that flips sides in front of a wall oscillates there);
- **speed**: the cruise speed scaled by the free distance along the current heading
  (0 at ``stop_distance_m``, full at ``slow_distance_m``) and by ``cos`` of the heading
  error (turn before driving on), but never below ``min_speed_factor`` while the way ahead
  is free beyond ``stop_distance_m``: a robot standing still measures nothing (no flow),
  so it keeps creeping where it can;
- **stop**: the way ahead shorter than ``stop_distance_m`` -> forward speed 0 and a turn in
  place towards the chosen heading;
- **fail safe**: no estimates for ``stale_timeout_s`` -> stop, as the reactive controller.

:meth:`LocalPlanner.command` returns the same :class:`~.avoidance.Command` (state
``cruise``, ``slow``, ``turn``, ``stop`` or ``failsafe``) as the reactive controller.

It plans on the memory's defaults: every frame's points, at most 2000 (at 100 Hz the newest
1.2 s of 17 fields, about 3 s of the 5-7 fields with a finite time in a typical frame).
Keeping one frame in five so that 4 s fit let the tti robot hit 24 of 25 worlds of design
seed 0: each surface gave a fifth of the points, too few to reach ``min_weight``
(docs/results/closed_loop.md, "The local planner").
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from ttimpact_ros.processing.avoidance import Command

__all__ = ["CONTROLLERS", "LocalPlanner", "PlannerConfig", "free_distances"]

#: The example controllers: the reactive one on each frame's levels (:mod:`.avoidance`) and
#: this planner on the obstacle memory.
CONTROLLERS: tuple[str, ...] = ("reactive", "planner")


@dataclass(frozen=True)
class PlannerConfig:
    """The planner's settings (SI units, degrees)."""

    cruise_speed_m_s: float = 0.25
    body_radius_m: float = 0.15       # the robot's radius
    margin_m: float = 0.10            # clearance kept beyond the body
    horizon_m: float = 1.5            # free distances are capped here
    clear_distance_m: float = 0.9     # a heading this free is acceptable
    slow_distance_m: float = 0.7      # full speed with this much room ahead
    stop_distance_m: float = 0.25     # less room ahead: stop and turn in place
    min_speed_factor: float = 0.3     # the slowest forward speed while not stopped
    min_weight: float = 3.0           # summed point weight that blocks a corridor
    candidate_step_deg: float = 5.0
    max_candidate_deg: float = 90.0
    turn_cost: float = 0.3            # cost per radian of change from the last heading
    heading_gain: float = 2.0         # yaw rate per radian of heading error (1/s)
    max_turn_rate_rad_s: float = 1.0
    stale_timeout_s: float = 0.3      # no estimates newer than this -> stop (fail safe)

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"PlannerConfig.{f.name} must be a finite number, got {v!r}")
            if v < 0:
                raise ValueError(f"PlannerConfig.{f.name} must be >= 0, got {v!r}")
        for name in ("horizon_m", "candidate_step_deg", "stale_timeout_s", "min_weight"):
            if not getattr(self, name) > 0:
                raise ValueError(f"PlannerConfig.{name} must be > 0, got "
                                 f"{getattr(self, name)!r}")
        if not self.stop_distance_m < self.slow_distance_m <= self.horizon_m:
            raise ValueError("PlannerConfig needs stop_distance_m < slow_distance_m <= "
                             f"horizon_m, got {self.stop_distance_m!r}, "
                             f"{self.slow_distance_m!r}, {self.horizon_m!r}")
        if not self.clear_distance_m <= self.horizon_m:
            raise ValueError("PlannerConfig.clear_distance_m must be <= horizon_m, got "
                             f"{self.clear_distance_m!r} > {self.horizon_m!r}")
        if self.min_speed_factor > 1.0 or self.max_candidate_deg > 180.0:
            raise ValueError("PlannerConfig.min_speed_factor must be <= 1 and "
                             "max_candidate_deg <= 180")

    @property
    def corridor_m(self) -> float:
        """The swept corridor's half-width."""
        return self.body_radius_m + self.margin_m

    def candidates_rad(self) -> np.ndarray:
        """The candidate headings, robot frame (0 = straight ahead, > 0 left)."""
        n = int(math.floor(self.max_candidate_deg / self.candidate_step_deg + 1e-9))
        return np.radians(self.candidate_step_deg * np.arange(-n, n + 1, dtype=float))


def free_distances(x_m: np.ndarray, y_m: np.ndarray, weight: np.ndarray,
                   headings_rad: np.ndarray, corridor_m: float, horizon_m: float,
                   min_weight: float, bin_m: float = 0.02) -> np.ndarray:
    """Per heading, how far a corridor of half-width ``corridor_m`` reaches from the origin
    before the weights of the points inside it add up to ``min_weight`` (capped at
    ``horizon_m``; 0 when the points at the origin already block it).

    A point at ``(along, across)`` in a heading's frame meets the robot's disc of radius
    ``corridor_m`` once the robot has moved ``along - sqrt(corridor^2 - across^2)`` (0 when
    the disc already holds it); only points ahead (``along > 0``) block: moving along the
    heading takes the robot away from the others. Distances are
    binned at ``bin_m`` (one vectorised pass, no sort)."""
    h = np.asarray(headings_rad, float)
    out = np.full(h.size, float(horizon_m))
    x, y, w = (np.asarray(a, float).ravel() for a in (x_m, y_m, weight))
    if x.size == 0:
        return out
    c, s = np.cos(h)[:, None], np.sin(h)[:, None]
    along = c * x[None, :] + s * y[None, :]
    across = -s * x[None, :] + c * y[None, :]
    r2 = corridor_m * corridor_m - across * across
    inside = r2 > 0.0
    meet = along - np.sqrt(np.where(inside, r2, 0.0))
    inside &= (meet < horizon_m) & (along > 0.0)
    n_bins = int(math.ceil(horizon_m / bin_m)) + 1
    k = np.clip(np.floor(np.maximum(meet, 0.0) / bin_m), 0, n_bins - 1).astype(np.intp)
    rows, cols = np.nonzero(inside)
    if rows.size == 0:
        return out
    hist = np.bincount(rows * n_bins + k[rows, cols], weights=w[cols],
                       minlength=h.size * n_bins).reshape(h.size, n_bins)
    blocked = np.cumsum(hist, axis=1) >= min_weight
    hit = blocked.any(axis=1)
    first = np.argmax(blocked, axis=1)
    out[hit] = np.minimum(first[hit] * bin_m, horizon_m)
    return out


class LocalPlanner:
    """Chooses a heading and a speed against remembered points (module docstring)."""

    def __init__(self, config: PlannerConfig | None = None) -> None:
        self.config = config if config is not None else PlannerConfig()
        if not isinstance(self.config, PlannerConfig):
            raise ValueError(f"config must be a PlannerConfig, got {type(config).__name__}")
        self._candidates = self.config.candidates_rad()
        self.reset()

    def reset(self) -> None:
        """Forget the last heading and the last update (the next command is fail safe)."""
        self._received_s: float | None = None
        self._last_heading = 0.0
        self._detour = 0.0             # the side of the preferred bearing a detour keeps to
        self.free_m = np.full(self._candidates.size, math.nan)

    def reconfigure(self, config: PlannerConfig) -> None:
        """New settings (the last heading and update are kept); the candidate set follows."""
        if not isinstance(config, PlannerConfig):
            raise ValueError(f"config must be a PlannerConfig, got {type(config).__name__}")
        self.config = config
        self._candidates = config.candidates_rad()
        self.free_m = np.full(self._candidates.size, math.nan)

    def mark_update(self, received_s: float) -> None:
        """Estimates arrived at ``received_s`` (the clock :meth:`command` gets)."""
        r = float(received_s)
        if not math.isfinite(r):
            raise ValueError(f"received_s must be finite, got {received_s!r}")
        self._received_s = r

    @property
    def candidates_deg(self) -> np.ndarray:
        return np.degrees(self._candidates)

    @property
    def heading_deg(self) -> float:
        """The heading (robot frame, degrees) the last command steered towards."""
        return math.degrees(self._last_heading)

    @property
    def free_ahead_m(self) -> float:
        """The corridor's free distance straight ahead at the last command (NaN before one;
        :attr:`PlannerConfig.horizon_m` where nothing blocks it)."""
        return float(self.free_m[np.argmin(np.abs(self._candidates))])

    def command(self, now_s: float, x_m: np.ndarray, y_m: np.ndarray, weight: np.ndarray,
                preferred_rad: float = 0.0) -> Command:
        """The command at ``now_s`` for the remembered points ``(x_m, y_m)`` (robot frame)
        with weights ``weight``, steering towards ``preferred_rad`` (robot frame) where the
        way is free."""
        c = self.config
        now = float(now_s)
        if self._received_s is None:
            return Command(0.0, 0.0, "failsafe", "no estimates received")
        age = now - self._received_s
        if math.isnan(age) or abs(age) > c.stale_timeout_s:
            return Command(0.0, 0.0, "failsafe", f"estimates {age:.3f} s old: stale or "
                           "clocks disagree")
        pref = float(preferred_rad)
        if not math.isfinite(pref):
            pref = 0.0
        pref = math.atan2(math.sin(pref), math.cos(pref))
        cand = self._candidates
        x, y, wt = (np.asarray(a, float).ravel() for a in (x_m, y_m, weight))
        # a point inside the body cannot be (the robot would have hit it): a range read
        # while the seconds and the speed disagreed, not an obstacle
        real = np.hypot(x, y) >= c.body_radius_m
        free = free_distances(x[real], y[real], wt[real], cand, c.corridor_m, c.horizon_m,
                              c.min_weight)
        self.free_m = free
        ok = free >= c.clear_distance_m
        k_pref = int(np.argmin(np.abs(cand - pref)))
        if free[k_pref] >= c.horizon_m - 1e-9:
            self._detour = 0.0          # the preferred way is open: no detour to keep
        elif self._detour != 0.0:
            # going round something: keep to the side chosen first while that side has a
            # free heading (a detour that flips sides each time the goal bearing moves
            # oscillates in front of a wall)
            same = ok & (np.sign(cand - pref) * self._detour >= 0.0)
            if same.any():
                ok = same
        if ok.any():
            cost = np.abs(cand - pref) + c.turn_cost * np.abs(cand - self._last_heading)
            cost[~ok] = np.inf
            j = int(np.argmin(cost))
            why = f"heading {math.degrees(cand[j]):+.0f} deg free {free[j]:.2f} m"
        else:
            # no gap: the most room, ties towards the last heading
            most = free.max()
            best = np.flatnonzero(free >= most - 1e-9)
            j = int(best[np.argmin(np.abs(cand[best] - self._last_heading))])
            why = f"no free heading; most room {free[j]:.2f} m at {math.degrees(cand[j]):+.0f} deg"
        if free[k_pref] < c.horizon_m - 1e-9 and self._detour == 0.0 and cand[j] != cand[k_pref]:
            self._detour = float(np.sign(cand[j] - cand[k_pref]))
        heading = float(cand[j])
        self._last_heading = heading
        w = max(-c.max_turn_rate_rad_s, min(c.max_turn_rate_rad_s, c.heading_gain * heading))
        ahead = float(free[np.argmin(np.abs(cand))])
        if ahead < c.stop_distance_m:
            turn = math.copysign(c.max_turn_rate_rad_s, heading if heading != 0.0 else 1.0)
            return Command(0.0, turn, "stop", f"{ahead:.2f} m ahead; {why}")
        room = (ahead - c.stop_distance_m) / (c.slow_distance_m - c.stop_distance_m)
        factor = max(c.min_speed_factor, min(1.0, room) * max(0.0, math.cos(heading)))
        state = "cruise" if factor >= 1.0 - 1e-9 and abs(heading) < 1e-9 else \
            "turn" if abs(heading) >= math.radians(c.candidate_step_deg) - 1e-9 else "slow"
        return Command(c.cruise_speed_m_s * factor, w, state, f"{ahead:.2f} m ahead; {why}")

"""An example obstacle-avoidance controller on the per-direction estimates (no rclpy).

Input: the latest set of per-receptive-field estimates (:class:`DirectionEstimate`: azimuth,
seconds to impact, level, confidence), as ``ttimpact_msgs/TimeToImpactArray`` carries them.
Output: a unicycle command (:class:`Command`: forward speed, yaw rate; REP-103, positive yaw
rate = counter-clockwise = turning left), as ``geometry_msgs/Twist`` on ``/cmd_vel`` carries it.

Rules, on the *considered* estimates -- those whose azimuth (wrapped to (-180, 180]) satisfies
``|azimuth| <= field_of_regard_deg`` and whose confidence is at least ``min_confidence``:

- no update ever, or the last one older than ``stale_timeout_s`` (``now_s - received_s``; or
  newer than ``now_s + stale_timeout_s``, a clock mismatch) -> ``Command(0, 0, "failsafe")``:
  a controller that cannot see stops;
- any considered field ALERT -> ``"stop"``: forward speed 0; turn in place away from the
  threatened side at ``alert_turn_rate_rad_s`` (0 = stand still; a robot that only stops never
  leaves a dead end);
- else any WARNING -> ``"turn"``: ``warning_speed_factor x cruise`` and ``turn_rate_rad_s``
  away from the side whose shortest time is smaller (left = azimuth > 0, right < 0);
- else any MONITOR -> ``"slow"``: ``monitor_speed_factor x cruise``, straight;
- else (all CLEAR / UNKNOWN) -> ``"cruise"``: ``cruise_speed_m_s`` (times
  ``unknown_speed_factor`` when not one considered field has a known level: no information is
  not the same as a clear way, and an integrator may want to creep then).

Side choice ("the side with the shortest time"): per side, the shortest non-NaN
``time_to_impact_s`` of its considered fields (``+inf`` = nothing approaching; a side without
a known time has ``+inf``; a field at WARNING or ALERT with NaN seconds -- the processor's
blank view, a surface too near and too plain to measure -- counts as 0 s, the nearest); the
robot turns away from the side with the smaller one, i.e.
towards the side with more time. Fields at exactly 0 or 180 deg belong to neither side (they
report UNKNOWN anyway: no translational flow there). On a tie -- or when the sides' times
differ by no more than ``turn_hysteresis_s`` -- the previous turn direction is kept (no
dithering between two walls of a corridor); the first turn without a preference goes left.
With ``turn_commit_s`` > 0 a turn in progress (a ``turn`` or ``stop`` commanded within the
last ``turn_commit_s``) keeps its direction unless the side it turns towards holds a field at
WARNING or ALERT nearer than anything on the other side: what it turns into must itself be a
threat, not a far surface that reads a little nearer than the far surface on the other side.
Why: the frontal looming field lies on neither side, so when it warns, fields several
seconds away decide the turn, and as the robot turns those swap sides every few tenths of a
second -- the robot dithers with no net turn and drives on into what the frontal field saw.
Off by default: on the benchmark's design worlds it changed 6 of 100 outcomes, more of them
for the worse (docs/results/closed_loop.md, "A turn kept while it lasts").

A robot that stops against something it did not see measures no image motion, so its
estimates read "nothing approaching": :class:`StallWatch` (odometry against the commands)
tells the caller to turn in place instead of pushing on.

The level thresholds are the processor's (``level_alert_s`` <= ``level_warning_s`` <=
``level_monitor_s``); a consumer with seconds only gets levels from
:meth:`ttimpact_ros.processing.estimation.Estimator.level` (or :func:`level_of` here).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Sequence

from ttimpact_ros.processing.estimation import (LEVEL_ALERT, LEVEL_CLEAR, LEVEL_MONITOR,
                                                LEVEL_NAMES, LEVEL_UNKNOWN, LEVEL_WARNING,
                                                check_level_order)
from ttimpact_ros.processing.estimation import level_of as _level_of  # the processor's rule

#: Command states, in the order of the rules above.
STATES = ("failsafe", "stop", "turn", "slow", "cruise")


def wrap_deg(angle_deg: float) -> float:
    """``angle_deg`` wrapped to (-180, 180]."""
    a = math.fmod(float(angle_deg), 360.0)
    if a > 180.0:
        a -= 360.0
    elif a <= -180.0:
        a += 360.0
    return a


def level_of(time_to_impact_s: float, alert_s: float = 1.0, warning_s: float = 2.0,
             monitor_s: float = 5.0) -> int:
    """The level of a time to impact with the processor's rule (NaN -> UNKNOWN, t <= alert ->
    ALERT, ...), for consumers that have seconds only (e.g. a ground-truth oracle)."""
    check_level_order(alert_s, warning_s, monitor_s)
    return _level_of(float(time_to_impact_s), alert_s, warning_s, monitor_s)


@dataclass(frozen=True)
class DirectionEstimate:
    """One receptive field's estimate (fields as ``ttimpact_msgs/TimeToImpact``)."""

    azimuth_deg: float        # REP-103, camera frame
    time_to_impact_s: float   # NaN = unknown, +inf = nothing approaching
    level: int                # estimation.LEVEL_* (UNKNOWN/CLEAR/MONITOR/WARNING/ALERT)
    confidence: float = 1.0

    def __post_init__(self) -> None:
        if not math.isfinite(self.azimuth_deg):
            raise ValueError(f"azimuth_deg must be finite, got {self.azimuth_deg!r}")
        if self.level not in LEVEL_NAMES:
            raise ValueError(f"level must be one of {sorted(LEVEL_NAMES)} "
                             f"({', '.join(LEVEL_NAMES.values())}), got {self.level!r}")
        t = self.time_to_impact_s
        if not math.isnan(t) and t < 0.0:
            raise ValueError(f"time_to_impact_s must be >= 0, +inf or NaN, got {t!r}")


@dataclass(frozen=True)
class AvoidanceConfig:
    """The controller's settings (SI units); the ``avoidance_node``'s parameters mirror them
    one to one (``nodes/node_params.py: AVOIDANCE_PARAMS``)."""

    cruise_speed_m_s: float = 0.25
    monitor_speed_factor: float = 0.5   # speed factor on MONITOR
    turn_rate_rad_s: float = 1.0        # on WARNING, away from the side with the shortest time
    warning_speed_factor: float = 0.3
    stale_timeout_s: float = 0.3        # no estimates newer than this -> stop (fail safe)
    field_of_regard_deg: float = 112.5  # fields with |azimuth| <= this are considered
    min_confidence: float = 0.0         # estimates with lower confidence are ignored
    # NAV's additions:
    alert_turn_rate_rad_s: float = 1.0  # on ALERT: in-place turn away (0 = stand still)
    unknown_speed_factor: float = 1.0   # speed factor when no considered field is known
    turn_hysteresis_s: float = 0.0      # keep the previous turn unless sides differ by more
    turn_commit_s: float = 0.0          # a turn in progress keeps its direction (module doc)

    def __post_init__(self) -> None:
        def need(name: str, ok: bool, what: str) -> None:
            if not ok:
                raise ValueError(f"AvoidanceConfig.{name} must be {what}, got "
                                 f"{getattr(self, name)!r}")

        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"AvoidanceConfig.{f.name} must be a finite number, got {v!r}")
        need("cruise_speed_m_s", self.cruise_speed_m_s >= 0.0, ">= 0")
        for name in ("monitor_speed_factor", "warning_speed_factor", "unknown_speed_factor"):
            need(name, 0.0 <= getattr(self, name) <= 1.0, "in [0, 1]")
        need("turn_rate_rad_s", self.turn_rate_rad_s >= 0.0, ">= 0")
        need("alert_turn_rate_rad_s", self.alert_turn_rate_rad_s >= 0.0, ">= 0")
        need("stale_timeout_s", self.stale_timeout_s > 0.0, "> 0")
        need("field_of_regard_deg", 0.0 <= self.field_of_regard_deg <= 180.0, "in [0, 180]")
        need("min_confidence", 0.0 <= self.min_confidence <= 1.0, "in [0, 1]")
        need("turn_hysteresis_s", self.turn_hysteresis_s >= 0.0, ">= 0")
        need("turn_commit_s", self.turn_commit_s >= 0.0, ">= 0")
        # a slower level must not be faster than a milder one: WARNING <= MONITOR
        if self.warning_speed_factor > self.monitor_speed_factor:
            raise ValueError("AvoidanceConfig.warning_speed_factor must be <= "
                             f"monitor_speed_factor, got {self.warning_speed_factor!r} > "
                             f"{self.monitor_speed_factor!r}")


@dataclass(frozen=True)
class Command:
    """A unicycle command (REP-103: ``angular_rad_s`` > 0 turns left)."""

    linear_m_s: float
    angular_rad_s: float
    state: str      # "cruise", "slow", "turn", "stop", "failsafe"
    reason: str


class AvoidanceController:
    """Holds the latest estimate set and turns it into a :class:`Command` (module doc)."""

    def __init__(self, config: AvoidanceConfig | None = None) -> None:
        self.config = config if config is not None else AvoidanceConfig()
        if not isinstance(self.config, AvoidanceConfig):
            raise ValueError(f"config must be an AvoidanceConfig, got {type(config).__name__}")
        self.reset()

    def reset(self) -> None:
        """Forget the estimates and the turn direction (the next command is fail safe)."""
        self._stamp_s: float | None = None
        self._received_s: float | None = None
        self._estimates: tuple[DirectionEstimate, ...] = ()
        self._turn_sign = 0.0   # last turn direction: +1 left, -1 right, 0 none yet
        self._turn_s = -math.inf  # when the last turn or stop was commanded
        self.updates = 0

    def reconfigure(self, config: AvoidanceConfig) -> None:
        """New settings; the latest estimates and the turn direction are kept (a live
        parameter change must not reset the fail-safe clock or flip a turn)."""
        if not isinstance(config, AvoidanceConfig):
            raise ValueError(f"config must be an AvoidanceConfig, got {type(config).__name__}")
        self.config = config

    @property
    def stamp_s(self) -> float | None:
        """Stamp of the latest estimate set (``None`` before the first)."""
        return self._stamp_s

    def update(self, stamp_s: float, estimates: Sequence[DirectionEstimate],
               received_s: float | None = None) -> None:
        """The latest estimate set, stamped ``stamp_s`` (the image's time), received at
        ``received_s`` (default ``stamp_s``) on the clock that :meth:`command` gets."""
        stamp = float(stamp_s)
        received = stamp if received_s is None else float(received_s)
        if not (math.isfinite(stamp) and math.isfinite(received)):
            raise ValueError(f"stamp_s and received_s must be finite, got {stamp_s!r}, "
                             f"{received_s!r}")
        ests = tuple(estimates)
        for e in ests:
            if not isinstance(e, DirectionEstimate):
                raise ValueError(f"estimates must be DirectionEstimate, got {type(e).__name__}")
        self._stamp_s, self._received_s, self._estimates = stamp, received, ests
        self.updates += 1

    def considered(self) -> list[DirectionEstimate]:
        """The latest estimates inside the field of regard and confident enough."""
        c = self.config
        return [e for e in self._estimates
                if abs(wrap_deg(e.azimuth_deg)) <= c.field_of_regard_deg
                and e.confidence >= c.min_confidence]   # NaN confidence: never considered

    def side_times(self, min_level: int = LEVEL_UNKNOWN) -> tuple[float, float]:
        """``(left, right)``: the shortest known time to impact of the considered fields on
        each side (+inf where none is known); only of the fields at ``min_level`` or above
        when given (e.g. ``LEVEL_WARNING``: the threats)."""
        left = right = math.inf
        for e in self.considered():
            if e.level < min_level:
                continue
            t = e.time_to_impact_s
            if math.isnan(t):
                if e.level < LEVEL_WARNING:
                    continue
                # a warning without seconds (a blank view: blank_contrast) is a surface too
                # near to measure: that side counts as the nearer
                t = 0.0
            a = wrap_deg(e.azimuth_deg)
            if 0.0 < a < 180.0:
                left = min(left, t)
            elif a < 0.0:
                right = min(right, t)
        return left, right

    def _turn_away(self, now: float) -> tuple[float, str]:
        """Turn sign (+1 left, -1 right) away from the side with the shorter time; a turn in
        progress kept (``turn_commit_s``, module docstring)."""
        c = self.config
        left, right = self.side_times()
        keep = self._turn_sign
        committed = keep != 0.0 and now - self._turn_s <= c.turn_commit_s
        if committed:
            # flip only for a threat on the side turned towards, nearer than the other side
            threat = self.side_times(LEVEL_WARNING)[0 if keep > 0 else 1]
            committed = not threat < (right if keep > 0 else left)
        if committed:
            sign, why = keep, "turn kept"
        elif left == right or (keep != 0.0 and math.isfinite(left) and math.isfinite(right)
                               and abs(left - right) <= c.turn_hysteresis_s):
            sign = keep if keep != 0.0 else 1.0
            why = "sides equal" if left == right else "within hysteresis"
        else:
            sign = -1.0 if left < right else 1.0
            why = f"{'left' if sign < 0 else 'right'} side nearer"
        self._turn_sign, self._turn_s = sign, now
        return sign, f"{why} (left {left:.2f} s, right {right:.2f} s)"

    def command(self, now_s: float) -> Command:
        """The command at ``now_s`` (same clock as ``received_s``)."""
        c = self.config
        now = float(now_s)
        if self._received_s is None:
            return Command(0.0, 0.0, "failsafe", "no estimates received")
        age = now - self._received_s
        if math.isnan(age) or age > c.stale_timeout_s:
            return Command(0.0, 0.0, "failsafe",
                           f"estimates stale: {age:.3f} s old > {c.stale_timeout_s:g} s")
        if age < -c.stale_timeout_s:
            return Command(0.0, 0.0, "failsafe",
                           f"estimates {-age:.3f} s in the future: clocks disagree")
        considered = self.considered()
        levels = [e.level for e in considered]
        worst = max(levels, default=LEVEL_UNKNOWN)
        n = len(considered)
        if worst == LEVEL_ALERT:
            sign, why = self._turn_away(now)
            k = levels.count(LEVEL_ALERT)
            return Command(0.0, sign * c.alert_turn_rate_rad_s, "stop",
                           f"ALERT in {k} of {n} fields; {why}")
        if worst == LEVEL_WARNING:
            sign, why = self._turn_away(now)
            k = levels.count(LEVEL_WARNING)
            return Command(c.cruise_speed_m_s * c.warning_speed_factor,
                           sign * c.turn_rate_rad_s, "turn",
                           f"WARNING in {k} of {n} fields; {why}")
        if worst == LEVEL_MONITOR:
            k = levels.count(LEVEL_MONITOR)
            return Command(c.cruise_speed_m_s * c.monitor_speed_factor, 0.0, "slow",
                           f"MONITOR in {k} of {n} fields")
        if worst == LEVEL_CLEAR:
            return Command(c.cruise_speed_m_s, 0.0, "cruise",
                           f"clear: {levels.count(LEVEL_CLEAR)} of {n} fields known")
        return Command(c.cruise_speed_m_s * c.unknown_speed_factor, 0.0, "cruise",
                       f"no known level in {n} considered fields")


class StallWatch:
    """Notices a robot that does not move although commanded to: a stopped camera sees no
    image motion, so every field reads "nothing approaching" (``+inf``) and a controller
    on the estimates alone would go on pushing into what stopped it (a bumper, a wall it
    never saw, a wheel stuck).

    :meth:`update` takes each command's forward speed and the odometry's measured one; once
    the commanded speed has been at least ``min_command_m_s`` while the measured one stayed
    below ``min_speed_m_s`` for ``timeout_s``, the robot is *blocked*: :meth:`blocked`
    is true for ``turn_s`` (the caller turns in place, away from it if it can tell), after
    which the watch starts again. ``timeout_s = 0`` switches it off."""

    def __init__(self, timeout_s: float = 1.0, turn_s: float = 1.5,
                 min_command_m_s: float = 0.05, min_speed_m_s: float = 0.02) -> None:
        for name, v in (("timeout_s", timeout_s), ("turn_s", turn_s),
                        ("min_command_m_s", min_command_m_s), ("min_speed_m_s", min_speed_m_s)):
            if not (math.isfinite(v) and v >= 0.0):
                raise ValueError(f"StallWatch.{name} must be finite and >= 0, got {v!r}")
        self.timeout_s, self.turn_s = float(timeout_s), float(turn_s)
        self.min_command_m_s, self.min_speed_m_s = float(min_command_m_s), float(min_speed_m_s)
        self.stalls = 0
        self.reset()

    def reset(self) -> None:
        """Forget the pushing and any turn in progress (the count is kept)."""
        self._since: float | None = None     # pushing without moving since this time
        self._until: float | None = None     # blocked (turning) until this time

    def update(self, now_s: float, commanded_m_s: float, measured_m_s: float) -> None:
        """One command (its forward speed) and the latest odometry speed at ``now_s``; a
        non-finite speed or time restarts the watch (nothing can be judged)."""
        now, cmd, meas = float(now_s), float(commanded_m_s), float(measured_m_s)
        if self.timeout_s == 0.0 or not all(map(math.isfinite, (now, cmd, meas))):
            self.reset()
            return
        if self._until is not None:
            if now < self._until:
                return
            self._until = None
        if cmd >= self.min_command_m_s and abs(meas) < self.min_speed_m_s:
            if self._since is None:
                self._since = now
            elif now - self._since >= self.timeout_s:
                self._until, self._since = now + self.turn_s, None
                self.stalls += 1
        else:
            self._since = None

    def blocked(self, now_s: float) -> bool:
        """Whether the robot counts as blocked at ``now_s`` (turn in place instead)."""
        return self._until is not None and float(now_s) < self._until

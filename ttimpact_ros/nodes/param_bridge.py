"""ROS parameters from the schema: declaration with descriptors, validation, deferred apply.

One ROS parameter per schema entry (:class:`ttimpact_ros.core.schema.Param` or
:class:`.node_params.NodeParam`), with the description, unit, range (``floating_point_range``
with ``step = 0``, ``integer_range``), choices and ``read_only`` in its descriptor. Live
changes through the SetParameters service are validated in the on-set callback (coercion and
range by :meth:`Param.validate`, cross-parameter rules by a node-supplied ``check``), with the
reason returned on rejection; accepted changes are queued by the post-set callback and taken by
the node with :meth:`ParamBridge.take_pending` at its next frame boundary -- never half-applied
inside the validator (STYLE.md).

Atomicity: ``SetParametersAtomically`` hands the validator the whole request, which is checked
as one prospective value set (so ``level_alert_s``, ``level_warning_s``, ``level_monitor_s``
can move together past each other) and accepted or rejected as a whole. ``SetParameters``
validates and sets each parameter of a request on its own, in order (ROS semantics: one result
per parameter); the node still takes the accepted ones together between two frames, so no
frame sees part of a request.
"""
from __future__ import annotations

import threading
from typing import Any, Callable, Iterable, Mapping

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor,
                                ParameterType, SetParametersResult)
from rclpy.node import Node
from rclpy.parameter import Parameter

from ttimpact_ros.core.schema import Param

_ROS_TYPE = {
    "float": ParameterType.PARAMETER_DOUBLE,
    "int": ParameterType.PARAMETER_INTEGER,
    "bool": ParameterType.PARAMETER_BOOL,
    "string": ParameterType.PARAMETER_STRING,
    "string_array": ParameterType.PARAMETER_STRING_ARRAY,
}


def ros_type(p: Param) -> int:
    if p.kind == "choice":
        if all(isinstance(c, bool) for c in p.choices):
            return ParameterType.PARAMETER_BOOL
        if all(isinstance(c, int) and not isinstance(c, bool) for c in p.choices):
            return ParameterType.PARAMETER_INTEGER
        if all(isinstance(c, float) for c in p.choices):
            return ParameterType.PARAMETER_DOUBLE
        return ParameterType.PARAMETER_STRING
    return _ROS_TYPE[p.kind]


def descriptor(p: Param) -> ParameterDescriptor:
    """The ROS parameter descriptor of one schema entry."""
    unit = f" [{p.unit}]" if p.unit else ""
    d = ParameterDescriptor(
        name=p.name, type=ros_type(p), read_only=bool(p.read_only),
        description=f"{p.description}{unit} (stage: {p.stage}; default from: {p.source})")
    if p.kind == "float":
        d.floating_point_range = [FloatingPointRange(
            from_value=float(p.low), to_value=float(p.high), step=0.0)]
        if p.log:
            d.additional_constraints = "log scale"
    elif p.kind == "int":
        d.integer_range = [IntegerRange(from_value=int(p.low), to_value=int(p.high), step=1)]
    elif p.kind == "choice":
        d.additional_constraints = "one of " + ", ".join(map(str, p.choices))
        ints = sorted(c for c in p.choices if isinstance(c, int) and not isinstance(c, bool))
        if ints and len(ints) == len(p.choices) and ints == list(range(ints[0], ints[-1] + 1)):
            d.integer_range = [IntegerRange(from_value=ints[0], to_value=ints[-1], step=1)]
    return d


def ros_value(p: Param, value: Any) -> Any:
    """A schema value in the Python type ROS expects for this parameter."""
    if p.kind == "float":
        return float(value)
    if p.kind == "string_array":
        return list(value)
    return value


class ParamBridge:
    """Declares ``params`` on ``node`` and keeps the validated values.

    ``defaults`` overrides the schema defaults (e.g. an algorithm preset); ROS parameter
    overrides (``-p``, ``--params-file``) win over both. ``check(values)`` raises ``ValueError``
    for cross-parameter violations; it sees the complete prospective value set.
    ``check_keys``: the names ``check`` reads; a change touching none of them cannot change
    its verdict on values that passed it, so it is not run again (it may be costly: the
    processor's builds the calibration, reading its file).
    """

    def __init__(self, node: Node, params: Iterable[Param], *,
                 defaults: Mapping[str, Any] | None = None,
                 check: Callable[[Mapping[str, Any]], None] | None = None,
                 check_keys: Iterable[str] | None = None,
                 on_change: Callable[[dict[str, Any]], None] | None = None) -> None:
        self._node = node
        self.schema: dict[str, Param] = {p.name: p for p in params}
        self._check = check
        self._check_keys = frozenset(check_keys) if check_keys is not None else None
        self._on_change = on_change
        self._lock = threading.Lock()
        self._pending: dict[str, Any] = {}
        self._restoring = False
        defaults = dict(defaults or {})
        values: dict[str, Any] = {}
        for p in self.schema.values():
            default = ros_value(p, defaults.get(p.name, p.default))
            param = node.declare_parameter(p.name, default, descriptor(p))
            try:
                values[p.name] = p.validate(param.value)
            except ValueError as exc:
                raise ValueError(f"{node.get_name()}: {exc}") from None
        if check is not None:
            check(values)
        self.values: dict[str, Any] = values
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._accepted)

    # -- callbacks -------------------------------------------------------------------------
    def coerce(self, changes: Mapping[str, Any]) -> dict[str, Any]:
        """``changes`` to this bridge's parameters, each checked and coerced by its schema
        entry (``ValueError``); other names (use_sim_time, qos_overrides.*) are dropped."""
        coerced: dict[str, Any] = {}
        for name, value in changes.items():
            p = self.schema.get(name)
            if p is None:
                continue  # not ours (use_sim_time, qos_overrides.*): rclpy handles those
            coerced[name] = p.validate(value)
        return coerced

    def validate(self, changes: Mapping[str, Any]) -> dict[str, Any]:
        """Validate ``changes`` against the current values; return them coerced or raise."""
        coerced = self.coerce(changes)
        if self._check is not None and coerced and (
                self._check_keys is None or not self._check_keys.isdisjoint(coerced)):
            with self._lock:
                prospective = {**self.values, **self._pending, **coerced}
            self._check(prospective)
        return coerced

    def _validate(self, parameters: list[Parameter]) -> SetParametersResult:
        try:
            self.validate({p.name: p.value for p in parameters})
        except ValueError as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _accepted(self, parameters: list[Parameter]) -> None:
        if self._restoring:  # values already in effect (restore): nothing to apply
            return
        try:  # the on-set callback validated exactly this set a moment ago: coerce only
            coerced = self.coerce({p.name: p.value for p in parameters})
        except ValueError:  # pragma: no cover - validated a moment ago
            return
        if not coerced:
            return
        with self._lock:
            self._pending.update(coerced)
        if self._on_change is not None:
            self._on_change(coerced)

    # -- node side -------------------------------------------------------------------------
    @property
    def has_pending(self) -> bool:
        return bool(self._pending)

    def take_pending(self) -> dict[str, Any]:
        """The accepted changes since the last call (applied to :attr:`values`)."""
        with self._lock:
            pending, self._pending = self._pending, {}
            self.values.update(pending)
        return pending

    def restore(self, values: Mapping[str, Any]) -> list[str]:
        """Set parameters back to ``values`` -- the ones in effect -- after an accepted change
        could not be applied, so that get_parameters reports what is live. Parameters with a
        newer change pending keep it (it is tried next). Returns the names restored."""
        with self._lock:
            names = [k for k in values if k in self.schema and k not in self._pending]
            self.values.update({k: values[k] for k in names})
        if not names:
            return []
        self._restoring = True
        try:
            self._node.set_parameters([Parameter(k, value=ros_value(self.schema[k], values[k]))
                                       for k in names])
        finally:
            self._restoring = False
        return names

    def __getitem__(self, name: str) -> Any:
        return self.values[name]

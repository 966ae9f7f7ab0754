"""Load a parameter file (``node: ros__parameters: ...``, e.g. a tuner's output) into a
*running* processor through its SetParametersAtomically service -- the ``ros2 param load``
of this package (the ros2 CLI is not available as wheels).

All values are validated against the schema here first, read-only parameters (which cannot
change live) are skipped and reported, and the rest is set atomically: the node's own
validator accepts all or rejects all with its reason, and the node applies them together at
its next frame boundary.
"""
from __future__ import annotations

import threading
from typing import Any, Mapping

import rclpy
from rcl_interfaces.srv import SetParametersAtomically
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from ttimpact_ros.core.schema import SCHEMA, unknown_names
from ttimpact_ros.processing.processor_schema import PROCESSOR_PARAMS

from .param_bridge import ros_value


def live_changes(values: Mapping[str, Any]) -> tuple[dict[str, Any], list[str]]:
    """Validated, ROS-typed values that may change live, and the read-only names skipped."""
    schema = {p.name: p for p in (*PROCESSOR_PARAMS, *SCHEMA)}
    changes: dict[str, Any] = {}
    skipped: list[str] = []
    for name, value in values.items():
        p = schema.get(name)
        if p is None:
            raise ValueError(f"unknown processor parameter {unknown_names([name], schema)}")
        if p.read_only:
            skipped.append(name)
            continue
        changes[name] = ros_value(p, p.validate(value))
    return changes, skipped


def set_parameters_atomically(node_name: str, values: Mapping[str, Any], *,
                              timeout_s: float = 10.0) -> tuple[bool, str]:
    """Set ``values`` on the running node ``node_name`` in one atomic call.

    Returns ``(successful, reason)``; raises ``TimeoutError`` when the node does not answer.
    """
    own_context = not rclpy.ok()
    if own_context:
        rclpy.init()
    node = rclpy.create_node("ttimpact_param_loader")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        service = f"{node_name.rstrip('/')}/set_parameters_atomically"
        client = node.create_client(SetParametersAtomically, service)
        if not client.wait_for_service(timeout_sec=timeout_s):
            raise TimeoutError(f"service {service} is not available (is the node running?)")
        req = SetParametersAtomically.Request()
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        done = threading.Event()
        fut = client.call_async(req)
        fut.add_done_callback(lambda _f: done.set())
        if not done.wait(timeout_s):
            raise TimeoutError(f"service {service} did not answer in {timeout_s} s")
        result = fut.result().result
        return bool(result.successful), str(result.reason)
    finally:
        executor.shutdown()
        spinner.join(5.0)
        node.destroy_node()
        if own_context:
            rclpy.try_shutdown()

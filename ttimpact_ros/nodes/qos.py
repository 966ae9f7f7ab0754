"""QoS profiles of the ttimpact topics (REP-2003 conventions, STYLE.md).

- Image publishers (camera, replay): reliable, keep-last (the system default), so both
  reliable and best-effort subscribers match.
- The processor's image subscription: sensor-data QoS (best effort, keep-last 10,
  ``processor_node.IMAGE_QUEUE_DEPTH``) by default;
  overridable per topic at start-up with the standard parameters
  ``qos_overrides./camera/image_raw.subscription.{reliability,depth,history,durability}``
  (:class:`QoSOverridingOptions`; every publisher too). Use reliable with depth >= 10 to
  process every frame.
- Estimates, LPTC maps and diagnostics: reliable, keep-last 10.
"""
from __future__ import annotations

from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSPolicyKind, QoSProfile,
                       ReliabilityPolicy, qos_profile_sensor_data)
from rclpy.qos_overriding_options import QoSOverridingOptions

from ttimpact_ros.io.topics import (  # noqa: F401 - the nodes' topic names, re-exported
    DIAGNOSTICS_TOPIC, ESTIMATE_TOPIC, IMAGE_TOPIC, LPTC_TOPIC, STAGES_TOPIC)


def sensor_qos(depth: int = 5) -> QoSProfile:
    """Best effort, keep-last ``depth``, volatile (rclpy's ``qos_profile_sensor_data``)."""
    q = QoSProfile(**{k: getattr(qos_profile_sensor_data, k) for k in
                      ("history", "reliability", "durability", "lifespan", "deadline",
                       "liveliness", "liveliness_lease_duration")}, depth=depth)
    return q


def reliable_qos(depth: int = 10) -> QoSProfile:
    """Reliable, keep-last ``depth``, volatile (the system default with an explicit depth)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def latched_qos(depth: int = 1) -> QoSProfile:
    """Reliable, transient-local: late subscribers get the last message (status topics)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def overridable() -> QoSOverridingOptions:
    """History, depth, reliability (rclpy's default set) and durability overridable through
    the read-only ``qos_overrides.<topic>.<publisher|subscription>.<policy>`` parameters."""
    return QoSOverridingOptions(policy_kinds=(QoSPolicyKind.HISTORY, QoSPolicyKind.DEPTH,
                                              QoSPolicyKind.RELIABILITY,
                                              QoSPolicyKind.DURABILITY))

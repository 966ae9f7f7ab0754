"""The ``ttimpact_msgs`` types for the ``rosbags`` typestore (offline bags, no rclpy).

The .msg files of the interface package are the one definition: registering the same text
gives the identical RIHS01 type hash as the rosidl-generated type (tested), so bags written
offline and live topics agree.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

PACKAGE = "ttimpact_msgs"
MESSAGES: tuple[str, ...] = ("TimeToImpact", "TimeToImpactArray")
_REPO_MSG_DIR = Path(__file__).resolve().parents[2] / PACKAGE / "msg"


def msg_dir() -> Path:
    """Directory holding the .msg files: the source tree, else an installed share/ dir."""
    candidates = [_REPO_MSG_DIR, Path(sys.prefix) / "share" / PACKAGE / "msg"]
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            candidates.append(Path(prefix) / "share" / PACKAGE / "msg")
    for cand in candidates:
        if all((cand / f"{m}.msg").is_file() for m in MESSAGES):
            return cand
    raise FileNotFoundError(f"{PACKAGE} .msg files not found in any of "
                            f"{[str(c) for c in candidates]}")


def msg_types() -> dict[str, Any]:
    """``{'ttimpact_msgs/msg/Name': definition}`` parsed by rosbags from the .msg files."""
    from rosbags.typesys import get_types_from_msg  # lazy: start-up time (rosbags)

    types: dict[str, Any] = {}
    d = msg_dir()
    for name in MESSAGES:
        types.update(get_types_from_msg((d / f"{name}.msg").read_text(),
                                        f"{PACKAGE}/msg/{name}"))
    return types


def register(typestore: Any) -> Any:
    """Register the ttimpact_msgs types in a rosbags typestore (idempotent); returns it."""
    typestore.register(msg_types())
    return typestore


def typestore(store: str = "ROS2_JAZZY") -> Any:
    """A rosbags typestore of the given distribution with ttimpact_msgs registered."""
    from rosbags.typesys import Stores, get_typestore  # lazy: start-up time (rosbags)

    return register(get_typestore(getattr(Stores, store)))

"""Plain JSON for the evaluation reports: NaN and infinities become ``null``."""
from __future__ import annotations

import math
from typing import Any, Mapping

import numpy as np

__all__ = ["json_safe"]


def json_safe(x: Any) -> Any:
    """Plain JSON: NaN and +/-inf become ``null`` (no qualifying frames / no estimate)."""
    if isinstance(x, Mapping):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x

"""The stage contract every biological stage keeps (tested over every stage).

A stage is a small explicit state object: ``step(...)`` advances it by one frame of ``dt``
seconds and returns its output with the input's shape (``(rows, cols)`` or
``(B, rows, cols)``); ``reset()`` restores the initial (empty) state; the first step after a
reset initialises all temporal state to the steady state of its input. Parameters are passed
per step (a :class:`~ttimpact_ros.core.schema.ParamSet`), so a live parameter change takes
effect at the next frame boundary without rebuilding state.
"""
from __future__ import annotations

from typing import Any, Mapping

from .filters import LowPass


class Stage:
    """Base of the pipeline stages. Subclasses must implement ``step``; every
    :class:`LowPass` attribute is state that ``reset`` clears."""

    name: str = "stage"

    def reset(self) -> None:
        for value in vars(self).values():
            if isinstance(value, LowPass):
                value.reset()

    def step(self, *args: Any, dt: float, params: Mapping[str, Any]) -> Any:  # pragma: no cover
        raise NotImplementedError

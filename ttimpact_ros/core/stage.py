"""The stage contract every biological stage keeps (tested over every entry of the backend
table, :data:`ttimpact_ros.core.backend.BACKENDS`).

A stage is a small explicit state object: ``step(...)`` advances it by one frame of ``dt``
seconds and returns its output with the input's shape (``(rows, cols)`` or
``(B, rows, cols)``); ``reset()`` restores the initial (empty) state; the first step after a
reset initialises all temporal state to the steady state of its input. Parameters are passed
per step (a :class:`~ttimpact_ros.core.schema.ParamSet`), so a live parameter change takes
effect at the next frame boundary without rebuilding state.

The stage modules (photoreceptor, lamina, emd, mli, lptc) hold the numpy/OpenCV reference of
each stage; a backend (:mod:`.fused`) subclasses a reference stage, overrides ``step`` with an
implementation that computes the same numbers, and may substitute its own low-pass through
:attr:`Stage.lowpass_class`.
"""
from __future__ import annotations

from typing import Any, ClassVar, Mapping

from .filters import LowPass


class Stage:
    """Base of the pipeline stages.

    Subclasses must set ``name`` (the stage's name in the schema and the backend table) and
    ``outputs`` (the names under which the pipeline records its outputs), implement
    ``step``, and create their temporal state as ``self.lowpass_class()`` instances: every
    :class:`LowPass` attribute is state that ``reset`` clears.
    """

    #: the stage's name (a key of the backend table and a parameter group of the schema)
    name: ClassVar[str] = "stage"
    #: names of the outputs :class:`~ttimpact_ros.core.pipeline.Pipeline` records for it
    outputs: ClassVar[tuple[str, ...]] = ()
    #: the temporal low-pass implementation (a backend may substitute a fused one)
    lowpass_class: ClassVar[type[LowPass]] = LowPass

    def reset(self) -> None:
        for value in vars(self).values():
            if isinstance(value, LowPass):
                value.reset()

    def step(self, *args: Any, dt: float, params: Mapping[str, Any]) -> Any:  # pragma: no cover
        raise NotImplementedError

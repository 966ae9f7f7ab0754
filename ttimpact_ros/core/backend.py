"""The backend table: which class implements which biological stage, for each backend.

This is the one place that says it. A :class:`~ttimpact_ros.core.pipeline.Pipeline` picks its
backend once, when it is built (:func:`resolve_backend`), and instantiates the classes listed
here; nothing switches implementation at run time. Every entry keeps the stage contract of
:mod:`.stage` (tested over the whole table), and every backend computes the reference's
numbers to float32 rounding (``test/test_core_fast.py``).

* ``numpy``: the reference, numpy/OpenCV (the stage modules themselves).
* ``numba``: the fused kernels (:mod:`.fused`), needs numba.

:data:`STAGE_CLASSES` is also the one list of the biological stages in processing order
(paper Fig. 3): the schema's parameter groups (:data:`ttimpact_ros.core.schema.STAGES`) and the
pipeline's recorded outputs (:data:`ttimpact_ros.core.pipeline.STAGE_NAMES`) derive from it.
A new backend is one :class:`Backend` entry (its classes subclass the reference classes).
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from types import MappingProxyType
from typing import Mapping, TypeVar

from . import _kernels
from .emd import EMD
from .fused import FusedEMD, FusedLamina, FusedLPTC, FusedMLI, FusedPhotoreceptor
from .lamina import Lamina
from .lptc import LPTC
from .mli import MLI
from .photoreceptor import Photoreceptor
from .stage import Stage

#: The biological stages in processing order (paper Fig. 3), as their reference classes.
STAGE_CLASSES: tuple[type[Stage], ...] = (Photoreceptor, Lamina, EMD, MLI, LPTC)
#: Their names (``Stage.name``), in processing order.
STAGE_ORDER: tuple[str, ...] = tuple(cls.name for cls in STAGE_CLASSES)

#: ``Pipeline(backend=...)`` values that let the environment decide.
AUTO: str = "auto"
#: Environment variable that turns the numba backend off for ``auto`` ("0", "false", "no"),
#: read each time a pipeline is built.
ENV_NUMBA: str = "TTIMPACT_NUMBA"
_ENV_OFF: tuple[str, ...] = ("0", "false", "no")

S = TypeVar("S", bound=Stage)


@dataclass(frozen=True)
class Backend:
    """One backend: the class of each stage, and whether it can run here.

    ``stages`` maps every name of :data:`STAGE_ORDER` (in that order) to a subclass of that
    stage's reference class; ``missing`` says why the backend cannot run (empty when it can).
    """

    name: str
    description: str
    stages: Mapping[str, type[Stage]]
    missing: str = ""

    @property
    def available(self) -> bool:
        return not self.missing


def _stage_table(*classes: type[Stage]) -> Mapping[str, type[Stage]]:
    return MappingProxyType({cls.name: cls for cls in classes})


#: backend name -> :class:`Backend` (the stage -> class table of each).
BACKENDS: Mapping[str, Backend] = MappingProxyType({
    "numpy": Backend("numpy", "numpy/OpenCV reference", _stage_table(*STAGE_CLASSES)),
    "numba": Backend("numba", "fused numba kernels, OpenCV blurs",
                     _stage_table(FusedPhotoreceptor, FusedLamina, FusedEMD, FusedMLI,
                                  FusedLPTC),
                     missing="" if _kernels.AVAILABLE else
                     "numba is not installed (pip install numba)"),
})


def resolve_backend(backend: str | None = None) -> str:
    """The backend a pipeline built now runs: ``backend`` checked, or for ``None`` /
    ``"auto"`` numba when it is available and the environment does not say
    ``TTIMPACT_NUMBA=0``, else numpy.

    Raises ``ValueError`` for an unknown name, or a backend that cannot run here (naming why).
    """
    if backend is None or backend == AUTO:
        fast = BACKENDS["numba"]
        off = os.environ.get(ENV_NUMBA, "1") in _ENV_OFF
        return fast.name if fast.available and not off else "numpy"
    entry = BACKENDS.get(backend) if isinstance(backend, str) else None
    if entry is None:
        raise ValueError(f"backend must be one of {[AUTO, *BACKENDS]} or None, got {backend!r}")
    if not entry.available:
        raise ValueError(f"backend {backend!r} cannot run here: {entry.missing}")
    return entry.name


def stage_class(backend: str, reference: type[S]) -> type[S]:
    """The class that implements the stage of ``reference`` (a reference class of
    :data:`STAGE_CLASSES`) in ``backend``: a subclass of it."""
    cls = BACKENDS[backend].stages[reference.name]
    if not issubclass(cls, reference):  # pragma: no cover - the table test guards this
        raise TypeError(f"backend {backend!r}: {cls.__name__} does not implement "
                        f"{reference.__name__}")
    return cls

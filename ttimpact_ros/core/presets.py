"""The algorithm presets: the paper's four algorithms (section 3.3; docs/algorithm.md 3) as
stage switches of the one pipeline, never as other code paths, and our own variant #5.

:data:`PRESETS` is the one table of them; :data:`ttimpact_ros.core.schema.ALGORITHMS` and
:func:`ttimpact_ros.core.schema.preset` derive from it. A new algorithm is one more entry
(and, once tuned, its values in :mod:`ttimpact_ros.core.tuned`, written by
``ttimpact params --adopt``).

#5 is **ours, not the paper's**: #4 with the direction-opponent output of the MLI
(``mli_output = "opponent"``, :func:`ttimpact_ros.core.mli.mli_output`). The paper's magnitude
output integrates uncorrelated sensor noise into a positive floor that sits inside the
calibrated range -- a still camera reads an obstacle about 3 s away -- while the signed
output averages it to zero and leaves the response to translation unchanged (quick grid:
no-motion median 0.092 -> 0.002, the 9.4 s targets 0.058 -> 0.052). Until #5 is tuned itself
it runs #4's tuned values (``tuned_from``) with one operating point moved (``overrides``). It is the processor's default
(:data:`DEFAULT_ALGORITHM`); #1-#4 stay the paper's, reproduced against its numbers.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Mapping


@dataclass(frozen=True)
class AlgorithmPreset:
    """One algorithm: its number (as in the paper), a short name, a one-line description, the
    structural settings it lays over the schema defaults -- the stage switches (schema
    ``*_enabled`` parameters) and choices such as ``mli_output`` that make it a different
    algorithm, so tuning may not change them -- whether it is one of the paper's algorithms
    (reproduced against the paper's numbers) and, for a variant not tuned yet, the algorithm
    whose tuned values it runs."""

    number: int
    name: str
    description: str
    switches: Mapping[str, Any] = field(default_factory=dict)
    paper: bool = True
    tuned_from: int | None = None
    #: Values laid over ``tuned_from``'s tuned values until this algorithm is tuned itself
    #: (tunable parameters, each with the reason in the description).
    overrides: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        # read-only, so the table cannot be changed through a preset() caller
        object.__setattr__(self, "switches", MappingProxyType(dict(self.switches)))
        object.__setattr__(self, "overrides", MappingProxyType(dict(self.overrides)))
        if self.overrides and self.tuned_from is None:
            raise ValueError(f"algorithm {self.number}: overrides apply over tuned_from's values")


#: The paper's algorithms, in order (Table 4's rows; paper Gadj 0.888, 1.786, 3.427, 14.910).
PRESETS: tuple[AlgorithmPreset, ...] = (
    AlgorithmPreset(
        1, "hr_emd", "raw HR-EMD (cardinal + ordinal, no extra high-pass) on the input",
        dict(photoreceptor_enabled=False, lamina_enabled=False, emd_highpass_enabled=False,
             contrast_adaptation_enabled=False, motion_adaptation_enabled=False,
             nonlinearity_enabled=False)),
    AlgorithmPreset(
        2, "pr_lmc_emd", "PR + LMC + EMD with the extra spatial high-pass",
        dict(photoreceptor_enabled=True, lamina_enabled=True, emd_highpass_enabled=True,
             contrast_adaptation_enabled=False, motion_adaptation_enabled=False,
             nonlinearity_enabled=False)),
    AlgorithmPreset(
        3, "motion_adaptation",
        "#2 + MLI motion adaptation and nonlinearity adjustment (no contrast adaptation)",
        dict(photoreceptor_enabled=True, lamina_enabled=True, emd_highpass_enabled=True,
             contrast_adaptation_enabled=False, motion_adaptation_enabled=True,
             nonlinearity_enabled=True)),
    AlgorithmPreset(
        4, "contrast_adaptation", "#3 + MLI contrast adaptation (eq. 10-12)",
        dict(photoreceptor_enabled=True, lamina_enabled=True, emd_highpass_enabled=True,
             contrast_adaptation_enabled=True, motion_adaptation_enabled=True,
             nonlinearity_enabled=True)),
    AlgorithmPreset(
        5, "opponent",
        "ours: #4 with the direction-opponent output (a still camera reads no motion)",
        dict(photoreceptor_enabled=True, lamina_enabled=True, emd_highpass_enabled=True,
             contrast_adaptation_enabled=True, motion_adaptation_enabled=True,
             nonlinearity_enabled=True, mli_output="opponent"),
        paper=False, tuned_from=4,
        # #4's tuned operating point (2.7e-4) saturates the nonlinearity once the readout is
        # signed: the drifting-texture response stops rising with speed (grass 0.4 -> 0.5
        # px/frame fell, brick 0.05 -> 0.5 only 2.9x). At 1e-3 it rises 3.2-3.5x, the
        # contrast ratio stays 1.24 and the quick grid's target medians still fall with TTI.
        overrides=dict(nl_semisat=1e-3)),
)

#: The processor's default algorithm (the ROS node, ``process-bag``, the demo).
DEFAULT_ALGORITHM: int = 5
#: The paper's algorithms (what ``ttimpact reproduce`` compares with the paper).
PAPER_ALGORITHMS: tuple[int, ...] = tuple(p.number for p in PRESETS if p.paper)

#: algorithm number -> preset.
PRESETS_BY_NUMBER: Mapping[int, AlgorithmPreset] = MappingProxyType(
    {p.number: p for p in PRESETS})

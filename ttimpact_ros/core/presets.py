"""The algorithm presets: the paper's four algorithms (section 3.3; ALGORITHM.md section 3) as
stage switches of the one pipeline, never as other code paths.

:data:`PRESETS` is the one table of them; :data:`ttimpact_ros.core.schema.ALGORITHMS` and
:func:`ttimpact_ros.core.schema.preset` derive from it. A fifth algorithm is one more entry
(and, once tuned, its values in :mod:`ttimpact_ros.core.tuned`, written by
``ttimpact params --adopt``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Mapping


@dataclass(frozen=True)
class AlgorithmPreset:
    """One algorithm: its number (as in the paper), a short name, a one-line description and
    the stage switches (schema ``*_enabled`` parameters) it sets over the schema defaults."""

    number: int
    name: str
    description: str
    switches: Mapping[str, bool] = field(default_factory=dict)

    def __post_init__(self) -> None:
        # read-only, so the table cannot be changed through a preset() caller
        object.__setattr__(self, "switches", MappingProxyType(dict(self.switches)))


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
)

#: algorithm number -> preset.
PRESETS_BY_NUMBER: Mapping[int, AlgorithmPreset] = MappingProxyType(
    {p.number: p for p in PRESETS})

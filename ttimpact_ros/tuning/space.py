"""The search space: the schema's tunable parameters of one algorithm, on the unit cube."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable, Mapping

import numpy as np

from ttimpact_ros.core.schema import SCHEMA, Param, preset

#: Which stage switch makes a parameter matter (parameters of a switched-off stage are not
#: searched: they cannot change the fitness).
_SWITCH_OF_PREFIX: tuple[tuple[str, str], ...] = (
    ("pr_", "photoreceptor_enabled"),
    ("lmc_", "lamina_enabled"),
    ("emd_hp_", "emd_highpass_enabled"),
    ("ca_", "contrast_adaptation_enabled"),
    ("ma_", "motion_adaptation_enabled"),
    ("nl_", "nonlinearity_enabled"),
    ("os_", "optical_scaling_enabled"),
)


def relevant_parameters(algorithm: int, names: Iterable[str] | None = None) -> list[Param]:
    """Tunable numeric parameters that affect algorithm ``algorithm`` (optionally only
    ``names``), in schema order."""
    switches = preset(algorithm)
    wanted = set(names) if names is not None else None
    out = []
    for p in SCHEMA:
        if not p.tunable or p.kind not in ("float", "int"):
            continue
        if wanted is not None and p.name not in wanted:
            continue
        switch = next((s for prefix, s in _SWITCH_OF_PREFIX if p.name.startswith(prefix)), None)
        if switch is not None and not switches[switch]:
            continue
        out.append(p)
    if wanted is not None:
        unknown = wanted - {p.name for p in SCHEMA}
        if unknown:
            raise ValueError(f"unknown parameter(s) to tune: {sorted(unknown)}")
    return out


@dataclass(frozen=True)
class SearchSpace:
    """Bijection between parameter values and the unit cube ``[0, 1]^d``.

    Log-scaled parameters (``Param.log``) are searched uniformly in ``log(value)``, so a range
    spanning decades is explored evenly; integers are rounded on decoding.
    """

    params: tuple[Param, ...]

    @classmethod
    def for_algorithm(cls, algorithm: int, names: Iterable[str] | None = None) -> "SearchSpace":
        ps = relevant_parameters(algorithm, names)
        if not ps:
            raise ValueError(f"no tunable parameters for algorithm {algorithm}")
        return cls(tuple(ps))

    @property
    def names(self) -> list[str]:
        return [p.name for p in self.params]

    @property
    def dim(self) -> int:
        return len(self.params)

    def to_unit(self, values: Mapping[str, Any]) -> np.ndarray:
        u = np.empty(self.dim)
        for i, p in enumerate(self.params):
            v = float(p.validate(values[p.name]))
            if p.log:
                u[i] = (math.log(v) - math.log(p.low)) / (math.log(p.high) - math.log(p.low))
            else:
                u[i] = (v - p.low) / (p.high - p.low)
        return u

    def from_unit(self, u: np.ndarray) -> dict[str, Any]:
        u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
        if u.shape != (self.dim,):
            raise ValueError(f"expected a vector of {self.dim} values, got shape {u.shape}")
        out: dict[str, Any] = {}
        for x, p in zip(u, self.params):
            if p.log:
                v = math.exp(math.log(p.low) + x * (math.log(p.high) - math.log(p.low)))
            else:
                v = p.low + x * (p.high - p.low)
            v = min(max(v, p.low), p.high)  # exp/log round-off must not leave the range
            out[p.name] = int(round(v)) if p.kind == "int" else float(v)
        return out

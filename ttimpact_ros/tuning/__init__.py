"""Evolutionary tuning of the pipeline's parameter set (paper section 3.9).

``space`` maps the schema's tunable parameters to the unit cube (log scale where a range spans
decades), ``engines`` evaluate candidates in local processes or on a Ray cluster, ``tuner``
drives CMA-ES (the ``cma`` package) or SciPy's differential evolution with a checkpoint every
generation, ``objectives`` holds the fitness functions (``GridObjective``: Gadj on a recording
grid, with the optional contrast-invariance constraint; ``SphereObjective``: a cheap known
function for tests), and ``engine_bench`` measures evaluations per hour.
"""
from .space import SearchSpace, relevant_parameters
from .tuner import TuneConfig, Tuner, TuneResult, pareto_front

__all__ = ["SearchSpace", "TuneConfig", "TuneResult", "Tuner", "pareto_front",
           "relevant_parameters"]

"""Closed loop: the simulated robot drives and the estimates are judged frame by frame.

:mod:`.runs` drives the scripted runs (``ttimpact accuracy``), :mod:`.metrics` scores them,
:mod:`.calibration_fit` fits the ring's calibration from them (``ttimpact calibrate
--closed-loop``), :mod:`.dis_reference` loads and fits the DIS reference's calibration and
:mod:`.ceiling` bounds what any calibration could reach. :mod:`.benchmark` is the avoidance
benchmark (``ttimpact avoid``): its :mod:`.methods` behind one table, its :mod:`.episode`
and its :mod:`.trajectory_plots`. The worlds come from
:data:`ttimpact_ros.sim.world_table.WORLDS`.
"""

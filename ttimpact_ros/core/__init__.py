"""The time-to-impact pipeline core: pure numpy, no ROS import.

Public API::

    from ttimpact_ros.core import Pipeline
    p = Pipeline(algorithm=4)            # or params={...} overrides
    out = p.step(frame, dt)              # frame (rows, cols) or (B, rows, cols), in [0, 1]
    out.lptc, out.receptive_fields, out.stages
    p.reset()
"""
from .geometry import (N_COLS, N_ROWS, azimuth_of_column, column_of_azimuth,
                       elevation_of_row, row_of_elevation)
from .schema import ALGORITHMS, SCHEMA, SCHEMA_BY_NAME, Param, ParamSet, preset

__all__ = [
    "ALGORITHMS", "N_COLS", "N_ROWS", "Param", "ParamSet", "SCHEMA", "SCHEMA_BY_NAME",
    "azimuth_of_column", "column_of_azimuth", "elevation_of_row", "preset", "row_of_elevation",
]
from .pipeline import Pipeline, PipelineOutput
from .receptive_field import ReceptiveField, paper_receptive_field

__all__ += ["Pipeline", "PipelineOutput", "ReceptiveField", "paper_receptive_field"]

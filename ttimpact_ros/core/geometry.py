"""Image geometry of the panoramic working image (docs/algorithm.md section 1).

The working image has ``N_ROWS`` x ``N_COLS`` = 36 x 180 pixels: 2 deg per column over 360 deg
of azimuth, rows from elevation +38 deg (row 0) to -15 deg (row 35). Azimuth follows REP-103:
0 deg is the heading (FRONT), +90 deg is LEFT, -90 deg RIGHT, 180 deg REAR. The cardinal
directions fall between two columns (paper Fig. 4a): RIGHT 179|0, REAR 44|45, LEFT 89|90,
FRONT 134|135. Column coordinates are pixel centres, so FRONT is column coordinate 134.5.

Every layer (core, optics, sim, nodes) maps directions to pixels through this module only.
"""
from __future__ import annotations

import numpy as np

N_ROWS: int = 36
N_COLS: int = 180
ELEVATION_TOP_DEG: float = 38.0
ELEVATION_BOTTOM_DEG: float = -15.0

#: Column coordinate (pixel centres) of each cardinal direction in a 180-column image.
CARDINAL_COLUMNS: dict[str, float] = {"FRONT": 134.5, "LEFT": 89.5, "REAR": 44.5, "RIGHT": 179.5}


def deg_per_column(n_cols: int = N_COLS) -> float:
    return 360.0 / n_cols


def column_of_azimuth(azimuth_deg: np.ndarray | float, n_cols: int = N_COLS) -> np.ndarray | float:
    """Fractional column coordinate (pixel centres, in [-0.5, n_cols - 0.5)) of an azimuth.

    Azimuth increases to the LEFT (REP-103) while columns increase REAR -> LEFT -> FRONT, i.e.
    columns run clockwise seen from above; FRONT sits at ``0.75 * n_cols - 0.5``.
    """
    front = 0.75 * n_cols - 0.5
    col = front - np.asarray(azimuth_deg, dtype=float) / deg_per_column(n_cols)
    col = np.mod(col + 0.5, n_cols) - 0.5
    return float(col) if np.ndim(col) == 0 else col


def azimuth_of_column(col: np.ndarray | float, n_cols: int = N_COLS) -> np.ndarray | float:
    """Azimuth in degrees, wrapped to (-180, 180], of a (fractional) column coordinate."""
    front = 0.75 * n_cols - 0.5
    az = (front - np.asarray(col, dtype=float)) * deg_per_column(n_cols)
    az = -np.mod(-az + 180.0, 360.0) + 180.0
    return float(az) if np.ndim(az) == 0 else az


def elevation_of_row(row: np.ndarray | float, n_rows: int = N_ROWS) -> np.ndarray | float:
    """Elevation in degrees of a (fractional) row coordinate: row 0 is +38, the last -15."""
    span = ELEVATION_TOP_DEG - ELEVATION_BOTTOM_DEG
    el = ELEVATION_TOP_DEG - np.asarray(row, dtype=float) * span / (n_rows - 1)
    return float(el) if np.ndim(el) == 0 else el


def row_of_elevation(elevation_deg: np.ndarray | float, n_rows: int = N_ROWS) -> np.ndarray | float:
    """Fractional row coordinate of an elevation (inverse of :func:`elevation_of_row`)."""
    span = ELEVATION_TOP_DEG - ELEVATION_BOTTOM_DEG
    row = (ELEVATION_TOP_DEG - np.asarray(elevation_deg, dtype=float)) * (n_rows - 1) / span
    return float(row) if np.ndim(row) == 0 else row

"""Ground-truth clearance: the distance from a point to the nearest surface of a scene, seen
from above (the collision test of the avoidance benchmark, ``ttimpact avoid``, and of the
camera node's simulated robot).

Surfaces are the room's walls, the cylinders' sides and the panels' segments, in the
scene's order (:func:`surface_distances`); obstacles lower than the camera count too: a robot
hits them anyway.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from .scene import Panel, Scene

__all__ = ["clearance_mm", "segment_distance", "surface_distances"]


def segment_distance(x: np.ndarray, y: np.ndarray, p: Panel) -> np.ndarray:
    """Distance (mm) from points to a panel's segment (seen from above)."""
    ex, ey = p.x1_mm - p.x0_mm, p.y1_mm - p.y0_mm
    ln2 = ex * ex + ey * ey
    s = np.clip(((x - p.x0_mm) * ex + (y - p.y0_mm) * ey) / ln2, 0.0, 1.0)
    return np.hypot(x - (p.x0_mm + s * ex), y - (p.y0_mm + s * ey))


def surface_distances(scene: Scene, x: np.ndarray, y: np.ndarray) -> list[np.ndarray]:
    """Distance (mm) from points to each surface: the room's walls, then the cylinders' sides,
    then the panels, in the scene's order."""
    r = scene.room
    out = [np.minimum.reduce([x - r.x0_mm, r.x1_mm - x, y - r.y0_mm, r.y1_mm - y])]
    out += [np.hypot(x - c.x_mm, y - c.y_mm) - c.radius_mm for c in scene.cylinders]
    out += [segment_distance(x, y, p) for p in scene.panels]
    return out


def clearance_mm(scene: Scene, x_mm: Any, y_mm: Any) -> Any:
    """Distance (mm) from points (scalars or arrays) to the nearest surface: a cylinder's
    side, a panel, or the room's walls (a body of radius ``R`` collides where this is
    ``< R``)."""
    d = np.minimum.reduce(surface_distances(scene, np.asarray(x_mm, float),
                                            np.asarray(y_mm, float)))
    return float(d) if d.ndim == 0 else d

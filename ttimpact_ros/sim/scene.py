"""Scenes of simple analytic primitives, lit once and compiled into radiance textures.

World frame (REP-103 on the ground plane): ``x`` forward along the rail, ``y`` to the LEFT,
``z`` up from the floor; millimetres throughout (the paper's unit). A camera pose is planar
(:class:`ttimpact_ros.sim.motion.Pose2D`); its height is the camera's.

Primitives
----------
* :class:`Cylinder` -- a vertical textured cylinder standing on the floor (trees, posts, the
  paper's 90 mm bark-wrapped pipe).
* :class:`Panel` -- a vertical textured rectangle (fabric backgrounds, posters, partitions).
* :class:`Room` -- the enclosing box: four textured walls and a textured floor. The camera is
  always inside it, so every ray ends on a wall, the floor or (above the walls) the ceiling.

Everything is vertical or horizontal, which the renderer exploits: for a vertical surface the
hit distance depends on the ray's azimuth only, and the height of the hit is
``H + t * tan(elevation)``.

Lighting
--------
The scene is static (the camera moves, nothing else), so lighting is baked once: each
surface's irradiance from rectangular, downward-facing Lambertian area lights (ceiling
fixtures), with soft shadows cast by the cylinders, plus a uniform ambient term for the
inter-reflections the model does not trace. Radiance (relative units: a white diffuser in the
scene's reference light is about 1) = albedo x irradiance. The paper's set-up needs the soft
shadows: "the target 'tree' projected a shadow on both sides as it was central to overhead
environmental lighting" (Fig. 2, 3.1), visible in its Fig. 11 as the background darkening
before the target arrives. Panels do not cast shadows (a fabric hanging against a wall would
only shade that wall behind it, which the camera never sees).

:meth:`Scene.compiled` turns a scene into packed, mip-mapped radiance textures for the
renderers in :mod:`ttimpact_ros.sim.camera`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property
from typing import Sequence

import cv2
import numpy as np

from .textures import AlbedoMap

__all__ = [
    "AreaLight", "CompiledScene", "Cylinder", "Panel", "Room", "Scene", "irradiance",
]


@dataclass(frozen=True, eq=False)
class Cylinder:
    """A vertical cylinder standing on the floor.

    Parameters
    ----------
    x_mm, y_mm : float
        Axis position (mm).
    radius_mm : float
        Radius (mm); 45 for the paper's 90 mm pipe.
    height_mm : float
        Height of the top above the floor (mm).
    albedo : AlbedoMap
        Reflectance wrapped around the cylinder: ``u`` along the circumference (its width
        should equal ``2 pi radius``; it wraps), ``v`` up from the floor.
    seam_deg : float
        World angle (deg, from ``+x`` towards ``+y``) around the axis where ``u = 0``; put the
        seam where the camera does not look (the paper's target: at the back, +90 deg).
    ambient_gain : float
        Multiplier on the scene's ambient irradiance for this surface (e.g. extra light
        bounced off a bright background right behind it).
    name : str
        Label for debugging and metadata.
    """

    x_mm: float
    y_mm: float
    radius_mm: float
    height_mm: float
    albedo: AlbedoMap
    seam_deg: float = 90.0
    ambient_gain: float = 1.0
    name: str = "cylinder"

    def __post_init__(self) -> None:
        if not (self.radius_mm > 0 and self.height_mm > 0):
            raise ValueError(f"cylinder {self.name!r}: radius_mm and height_mm must be > 0, "
                             f"got {self.radius_mm}, {self.height_mm}")


@dataclass(frozen=True, eq=False)
class Panel:
    """A vertical rectangle from ``(x0, y0)`` to ``(x1, y1)``, ``z0 <= z <= z1``.

    ``u`` runs from ``(x0, y0)`` towards ``(x1, y1)``, ``v`` up from ``z0``. The lit face is
    on the right-hand side of the direction ``p0 -> p1`` (seen from above); both faces show
    the same texture.
    """

    x0_mm: float
    y0_mm: float
    x1_mm: float
    y1_mm: float
    z0_mm: float
    z1_mm: float
    albedo: AlbedoMap
    ambient_gain: float = 1.0
    name: str = "panel"

    def __post_init__(self) -> None:
        if math.hypot(self.x1_mm - self.x0_mm, self.y1_mm - self.y0_mm) <= 0:
            raise ValueError(f"panel {self.name!r} has zero width")
        if not self.z1_mm > self.z0_mm >= 0:
            raise ValueError(f"panel {self.name!r}: need 0 <= z0_mm < z1_mm, got "
                             f"{self.z0_mm}, {self.z1_mm}")

    @property
    def width_mm(self) -> float:
        return math.hypot(self.x1_mm - self.x0_mm, self.y1_mm - self.y0_mm)


@dataclass(frozen=True, eq=False)
class Room:
    """Axis-aligned box ``[x0, x1] x [y0, y1] x [0, height]`` enclosing the scene.

    ``walls`` are the albedo maps of the walls at ``y = y0`` (south, ``u`` along ``+x``),
    ``x = x1`` (east, ``u`` along ``+y``), ``y = y1`` (north, ``u`` along ``+x``) and
    ``x = x0`` (west, ``u`` along ``+y``); ``v`` up from the floor. ``floor`` covers the box
    with ``u`` along ``+x`` from ``x0`` and ``v`` along ``+y`` from ``y0``. The ceiling (seen
    only above the walls) is a uniform ``ceiling_radiance``.
    """

    x0_mm: float
    x1_mm: float
    y0_mm: float
    y1_mm: float
    height_mm: float
    walls: tuple[AlbedoMap, AlbedoMap, AlbedoMap, AlbedoMap]
    floor: AlbedoMap
    ceiling_radiance: float = 0.2

    def __post_init__(self) -> None:
        if not (self.x1_mm > self.x0_mm and self.y1_mm > self.y0_mm and self.height_mm > 0):
            raise ValueError("room: need x1 > x0, y1 > y0 and height > 0")
        if len(self.walls) != 4:
            raise ValueError(f"room: need 4 wall textures, got {len(self.walls)}")


@dataclass(frozen=True)
class AreaLight:
    """A rectangular ceiling fixture emitting downwards (Lambertian), centred at (x, y, z).

    ``power`` is relative; the sampled irradiance is ``power * cos(theta_surface) *
    cos(theta_light) / r^2`` summed over ``samples_per_side**2`` stratified points.
    """

    x_mm: float
    y_mm: float
    z_mm: float
    size_x_mm: float = 600.0
    size_y_mm: float = 600.0
    power: float = 1.0e6
    samples_per_side: int = 3

    def sample_points(self, seed: int = 0) -> np.ndarray:
        """Stratified (jittered-grid) points on the fixture, shape (n, 3), deterministic."""
        n = int(self.samples_per_side)
        rng = np.random.default_rng(seed)
        g = (np.arange(n)[:, None] + rng.uniform(0.2, 0.8, (n, n))) / n - 0.5
        h = (np.arange(n)[None, :] + rng.uniform(0.2, 0.8, (n, n))) / n - 0.5
        xs = self.x_mm + g.ravel() * self.size_x_mm
        ys = self.y_mm + h.ravel() * self.size_y_mm
        return np.stack([xs, ys, np.full(n * n, self.z_mm)], axis=1)


def irradiance(points: np.ndarray, normals: np.ndarray, lights: Sequence[AreaLight],
               occluders: Sequence[Cylinder] = (), *, chunk: int = 2048) -> np.ndarray:
    """Direct irradiance (relative units) at surface points, with cylinder shadows.

    Parameters
    ----------
    points : ndarray, shape (N, 3)
        Surface points (mm).
    normals : ndarray, shape (N, 3)
        Unit outward normals.
    lights : sequence of AreaLight
    occluders : sequence of Cylinder
        Cylinders that may block the light (exclude the surface's own cylinder: a convex
        surface cannot shadow itself where ``n . l > 0``).

    Returns
    -------
    ndarray, shape (N,), float64
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    nrm = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    if not lights:
        return np.zeros(len(pts))
    samples = np.concatenate([li.sample_points(seed=i) for i, li in enumerate(lights)])
    power = np.concatenate([np.full(li.samples_per_side ** 2, li.power / li.samples_per_side ** 2)
                            for li in lights])
    out = np.empty(len(pts))
    occ = [(o.x_mm, o.y_mm, o.radius_mm, o.height_mm) for o in occluders]
    for a in range(0, len(pts), chunk):
        p = pts[a:a + chunk, None, :]                 # (n, 1, 3)
        d = samples[None, :, :] - p                   # (n, m, 3) towards the light
        r2 = np.einsum("nmk,nmk->nm", d, d)
        r = np.sqrt(r2)
        cos_s = np.einsum("nk,nmk->nm", nrm[a:a + chunk], d) / r
        cos_l = d[..., 2] / r                         # fixture faces down
        e = power[None, :] * np.clip(cos_s, 0, None) * np.clip(cos_l, 0, None) / r2
        for (cx, cy, rad, h) in occ:
            # Segment p + tau d (tau in [0, 1]) against the infinite cylinder, then height.
            px = p[..., 0] - cx
            py = p[..., 1] - cy
            qa = d[..., 0] ** 2 + d[..., 1] ** 2
            qb = 2.0 * (px * d[..., 0] + py * d[..., 1])
            qc = px * px + py * py - rad * rad
            disc = qb * qb - 4.0 * qa * qc
            ok = disc > 0
            sq = np.sqrt(np.where(ok, disc, 0.0))
            with np.errstate(divide="ignore", invalid="ignore"):
                t1 = (-qb - sq) / (2.0 * qa)
                t2 = (-qb + sq) / (2.0 * qa)
            t_in = np.clip(t1, 0.0, None)
            z_in = p[..., 2] + t_in * d[..., 2]
            blocked = ok & (t2 > 1e-6) & (t1 < 1.0) & (z_in <= h)
            e = np.where(blocked, 0.0, e)
        out[a:a + chunk] = e.sum(axis=1)
    return out


@dataclass(frozen=True, eq=False)
class Scene:
    """A static world: room, cylinders, panels, lights.

    Parameters
    ----------
    room : Room
    cylinders, panels : sequence
    lights : sequence of AreaLight
    ambient : float
        Uniform ambient irradiance (relative units, same scale as the lights after
        ``irradiance_scale``) standing in for inter-reflections.
    irradiance_scale : float
        Multiplies the lights' irradiance (scene factories set it so their reference surface
        receives 1.0).
    shadows : bool
        Cast cylinder shadows (the bake costs more with many cylinders).
    lightmap_mm : dict
        Light-map grid spacing (mm) per kind: ``cylinder``, ``panel``, ``wall``, ``floor``;
        light maps are smooth and upsampled bilinearly to the albedo grid.
    name : str
    """

    room: Room
    cylinders: tuple[Cylinder, ...] = ()
    panels: tuple[Panel, ...] = ()
    lights: tuple[AreaLight, ...] = ()
    ambient: float = 0.15
    irradiance_scale: float = 1.0
    shadows: bool = True
    lightmap_mm: dict = field(default_factory=lambda: {
        "cylinder": 5.0, "panel": 8.0, "wall": 100.0, "floor": 50.0})
    name: str = "scene"

    def __post_init__(self) -> None:
        object.__setattr__(self, "cylinders", tuple(self.cylinders))
        object.__setattr__(self, "panels", tuple(self.panels))
        object.__setattr__(self, "lights", tuple(self.lights))
        for c in self.cylinders:
            if not (self.room.x0_mm < c.x_mm < self.room.x1_mm
                    and self.room.y0_mm < c.y_mm < self.room.y1_mm):
                raise ValueError(f"cylinder {c.name!r} at ({c.x_mm}, {c.y_mm}) is outside "
                                 "the room")

    # ------------------------------------------------------------------ lighting
    def irradiance_at(self, points: np.ndarray, normals: np.ndarray,
                      exclude: Cylinder | None = None) -> np.ndarray:
        """Direct irradiance times ``irradiance_scale`` (no ambient) at surface points."""
        occ = [c for c in self.cylinders if c is not exclude] if self.shadows else []
        return self.irradiance_scale * irradiance(points, normals, self.lights, occ)

    def _lit(self, albedo: AlbedoMap, size_mm: tuple[float, float], points_fn, grid_mm: float,
             gain: float, exclude: Cylinder | None = None, geometry_key: tuple = ()
             ) -> np.ndarray:
        """Radiance texture = albedo x (baked direct light + ambient), on albedo's grid.

        The albedo map is stretched to the surface's physical ``size_mm`` (width, height):
        each primitive shows its whole map exactly once. Light maps depend on geometry only,
        so they are cached across scenes (``geometry_key`` names the surface): the paper's
        twelve backgrounds share one bake.
        """
        w_mm, h_mm = size_mm
        nu = max(2, int(math.ceil(w_mm / grid_mm)) + 1)
        nv = max(2, int(math.ceil(h_mm / grid_mm)) + 1)
        occ = tuple(_cyl_key(c) for c in self.cylinders if c is not exclude) if self.shadows \
            else ()
        key = (geometry_key, tuple(size_mm), nu, nv, self.lights, occ, self.irradiance_scale)
        e = _LIGHTMAPS.get(key) if geometry_key else None
        if e is None:
            u = np.linspace(0.0, w_mm, nu)
            v = np.linspace(0.0, h_mm, nv)
            uu, vv = np.meshgrid(u, v)
            pts, nrm = points_fn(uu.ravel(), vv.ravel())
            e = self.irradiance_at(pts, nrm, exclude).reshape(nv, nu).astype(np.float32)
            if geometry_key:
                if len(_LIGHTMAPS) >= _LIGHTMAP_CACHE_SIZE:
                    _LIGHTMAPS.pop(next(iter(_LIGHTMAPS)))
                _LIGHTMAPS[key] = e
        rows, cols = albedo.data.shape
        # Light-map nodes span the surface edge to edge; map texel centres onto them.
        mx = ((np.arange(cols) + 0.5) / cols * (nu - 1)).astype(np.float32)
        my = ((np.arange(rows) + 0.5) / rows * (nv - 1)).astype(np.float32)
        mxx, myy = np.meshgrid(mx, my)
        e_full = cv2.remap(e, mxx, myy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        return albedo.data * (e_full + np.float32(self.ambient * gain))

    @cached_property
    def compiled(self) -> "CompiledScene":
        """The scene lit and packed for rendering (computed once, then cached)."""
        return CompiledScene(self)

    # ------------------------------------------------------------------ queries
    def range_at(self, x_mm: float, y_mm: float, azimuth_world_deg: float,
                 z_mm: float) -> float:
        """Horizontal distance (mm) from ``(x, y)`` to the first surface hit at height ``z``
        in a world direction (deg from ``+x`` towards ``+y``): the ground-truth ``L`` of
        eq. (15) for a camera looking that way at its horizon."""
        return self.hit_at(x_mm, y_mm, azimuth_world_deg, z_mm)[0]

    def hit_at(self, x_mm: float, y_mm: float, azimuth_world_deg: float,
               z_mm: float) -> tuple[float, int]:
        """:meth:`range_at` and which surface it hits: -1 the room's walls, then the
        cylinders (0 ...) and the panels (after the cylinders), in the scene's order."""
        a = math.radians(azimuth_world_deg)
        dx, dy = math.cos(a), math.sin(a)
        best, which = _room_exit(self.room, x_mm, y_mm, dx, dy), -1
        for i, c in enumerate(self.cylinders):
            t = _ray_circle(x_mm, y_mm, dx, dy, c.x_mm, c.y_mm, c.radius_mm)
            if t < best and z_mm <= c.height_mm:
                best, which = t, i
        n = len(self.cylinders)
        for i, p in enumerate(self.panels):
            t = _ray_segment(x_mm, y_mm, dx, dy, p)
            if t < best and p.z0_mm <= z_mm <= p.z1_mm:
                best, which = t, n + i
        return best, which


#: Light maps by geometry (see Scene._lit); bounded, oldest dropped first.
_LIGHTMAPS: dict[tuple, np.ndarray] = {}
_LIGHTMAP_CACHE_SIZE: int = 64


def _cyl_key(c: Cylinder) -> tuple:
    return ("cyl", c.x_mm, c.y_mm, c.radius_mm, c.height_mm, c.seam_deg)


def _ray_circle(x: float, y: float, dx: float, dy: float, cx: float, cy: float,
                r: float) -> float:
    wx, wy = cx - x, cy - y
    tca = wx * dx + wy * dy
    d2 = wx * wx + wy * wy - tca * tca
    if d2 > r * r:
        return math.inf
    t = tca - math.sqrt(r * r - d2)
    return t if t > 1e-9 else math.inf


def _ray_segment(x: float, y: float, dx: float, dy: float, p: Panel) -> float:
    ex, ey = p.x1_mm - p.x0_mm, p.y1_mm - p.y0_mm
    den = dx * ey - dy * ex
    if abs(den) < 1e-12:
        return math.inf
    wx, wy = p.x0_mm - x, p.y0_mm - y
    t = (wx * ey - wy * ex) / den
    s = (wx * dy - wy * dx) / den
    return t if (t > 1e-9 and 0.0 <= s <= 1.0) else math.inf


def _room_exit(room: Room, x: float, y: float, dx: float, dy: float) -> float:
    tx = ((room.x1_mm - x) / dx if dx > 0 else (room.x0_mm - x) / dx) if dx != 0 else math.inf
    ty = ((room.y1_mm - y) / dy if dy > 0 else (room.y0_mm - y) / dy) if dy != 0 else math.inf
    return min(tx, ty)


# ====================================================================== compiled form
#: A lit surface of :class:`CompiledScene`: level-0 radiance (rows = v, cols = u), whether it
#: wraps along u (cylinders), its size (u, v) in mm.
_Surface = tuple[np.ndarray, bool, tuple[float, float]]


def _cylinder_surfaces(scene: Scene) -> list[_Surface]:
    """The lit surfaces of the scene's cylinders (u from the seam, v up)."""
    out: list[_Surface] = []
    for cyl in scene.cylinders:
        rad = cyl.radius_mm
        seam = math.radians(cyl.seam_deg)

        def cyl_points(u, v, cyl=cyl, rad=rad, seam=seam):
            phi = seam + u / rad
            n = np.stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)], axis=1)
            p = np.stack([cyl.x_mm + rad * n[:, 0], cyl.y_mm + rad * n[:, 1], v], axis=1)
            return p + 0.01 * n, n
        size = (2.0 * math.pi * rad, cyl.height_mm)
        out.append((scene._lit(cyl.albedo, size, cyl_points, scene.lightmap_mm["cylinder"],
                               cyl.ambient_gain, exclude=cyl, geometry_key=_cyl_key(cyl)),
                    True, size))
    return out


def _panel_surfaces(scene: Scene) -> list[_Surface]:
    """The lit surfaces of the scene's panels (u from p0 to p1, v up from z0)."""
    out: list[_Surface] = []
    for pan in scene.panels:
        ex, ey = pan.x1_mm - pan.x0_mm, pan.y1_mm - pan.y0_mm
        ln = math.hypot(ex, ey)
        nx, ny = ey / ln, -ex / ln           # right-hand side of p0 -> p1

        def pan_points(u, v, pan=pan, ex=ex, ey=ey, ln=ln, nx=nx, ny=ny):
            p = np.stack([pan.x0_mm + u / ln * ex + 0.01 * nx,
                          pan.y0_mm + u / ln * ey + 0.01 * ny, pan.z0_mm + v], axis=1)
            n = np.tile([nx, ny, 0.0], (len(u), 1))
            return p, n
        size = (ln, pan.z1_mm - pan.z0_mm)
        out.append((scene._lit(pan.albedo, size, pan_points, scene.lightmap_mm["panel"],
                               pan.ambient_gain, geometry_key=(
                                   "panel", pan.x0_mm, pan.y0_mm, pan.x1_mm,
                                   pan.y1_mm, pan.z0_mm, pan.z1_mm)),
                    False, size))
    return out


def _room_surfaces(scene: Scene) -> list[_Surface]:
    """The lit surfaces of the room: the four walls (south, east, north, west), the floor."""
    room = scene.room
    out: list[_Surface] = []
    # Walls: south (y0, u along +x), east (x1, u along +y), north (y1), west (x0).
    wall_defs = [
        (lambda u, v: (room.x0_mm + u, np.full_like(u, room.y0_mm), v), (0.0, 1.0)),
        (lambda u, v: (np.full_like(u, room.x1_mm), room.y0_mm + u, v), (-1.0, 0.0)),
        (lambda u, v: (room.x0_mm + u, np.full_like(u, room.y1_mm), v), (0.0, -1.0)),
        (lambda u, v: (np.full_like(u, room.x0_mm), room.y0_mm + u, v), (1.0, 0.0)),
    ]
    wx, wy = room.x1_mm - room.x0_mm, room.y1_mm - room.y0_mm
    box = (room.x0_mm, room.x1_mm, room.y0_mm, room.y1_mm, room.height_mm)
    for i, (alb, (fn, (nx, ny)), length) in enumerate(zip(room.walls, wall_defs,
                                                          (wx, wy, wx, wy))):
        def wall_points(u, v, fn=fn, nx=nx, ny=ny):
            x, y, z = fn(u, v)
            return (np.stack([x + nx, y + ny, z], axis=1),
                    np.tile([nx, ny, 0.0], (len(u), 1)))
        size = (length, room.height_mm)
        out.append((scene._lit(alb, size, wall_points, scene.lightmap_mm["wall"], 1.0,
                               geometry_key=("wall", i) + box), False, size))

    def floor_points(u, v):
        p = np.stack([room.x0_mm + u, room.y0_mm + v, np.full_like(u, 1.0)], axis=1)
        return p, np.tile([0.0, 0.0, 1.0], (len(u), 1))
    size = (wx, wy)
    out.append((scene._lit(room.floor, size, floor_points, scene.lightmap_mm["floor"], 1.0,
                           geometry_key=("floor",) + box), False, size))
    return out


#: Number of mip levels kept at most (level k has texels 2**k times the base).
MAX_LEVELS: int = 12


class CompiledScene:
    """Packed, mip-mapped radiance textures and primitive tables of a :class:`Scene`.

    All mip levels of all surfaces live in one flat array (``texels``, complex64: the value
    and, as the imaginary part, the difference to the next column's); each level is stored
    column-major (``index = base + col * stride + row``) so that a column of image samples,
    which walks up a vertical surface, reads contiguous memory. Each level has one padding row
    on top (a copy of its last row) so the exact top edge needs no clamping; wrapping
    (cylinder) levels repeat column 0 after their last column, for linear interpolation
    along ``u``. Index 0 holds the ceiling radiance.

    Surface ids: cylinders first, then panels, then the four walls, then the floor. The
    floor's levels carry a one-texel border (see ``_pack``).
    """

    def __init__(self, scene: Scene) -> None:
        # No reference back to the scene: Scene.compiled holds this object, and a cycle
        # would keep tens of megabytes alive until the cyclic garbage collector runs.
        self.name = scene.name
        self._ceiling = float(scene.room.ceiling_radiance)
        self.n_cylinders = len(scene.cylinders)
        self.n_panels = len(scene.panels)
        self.wall_ids = np.arange(4) + self.n_cylinders + self.n_panels
        self.floor_id = int(self.wall_ids[-1] + 1)
        # in surface-id order (lighting them in this order as well)
        surfaces = _cylinder_surfaces(scene) + _panel_surfaces(scene) + _room_surfaces(scene)
        textures = [t for t, _, _ in surfaces]
        wrap_u = [w for _, w, _ in surfaces]
        sizes_mm = [size for _, _, size in surfaces]
        self._pack(textures, wrap_u, sizes_mm)
        self._tables(scene)
        self.max_radiance = float(max(t.max() for t in textures))

    # ------------------------------------------------------------------ packing
    def _pack(self, textures: list[np.ndarray], wrap_u: list[bool],
              sizes_mm: list[tuple[float, float]]) -> None:
        n_s = len(textures)
        levels: list[list[np.ndarray]] = []
        for tex in textures:
            lv = [np.ascontiguousarray(tex, dtype=np.float32)]
            while len(lv) < MAX_LEVELS and max(lv[-1].shape) > 2:
                h, w = lv[-1].shape
                nh, nw = max(1, (h + 1) // 2), max(1, (w + 1) // 2)
                # INTER_AREA: the box average of the level below (a proper mip reduction).
                lv.append(cv2.resize(lv[-1], (nw, nh), interpolation=cv2.INTER_AREA))
            levels.append(lv)
        n_l = max(len(lv) for lv in levels)
        base = np.zeros((n_s, n_l), np.int64)
        stride = np.zeros((n_s, n_l), np.int64)
        cols = np.zeros((n_s, n_l), np.int64)
        rows = np.zeros((n_s, n_l), np.int64)
        tu = np.zeros((n_s, n_l))
        tv = np.zeros((n_s, n_l))
        chunks: list[np.ndarray] = [np.array([0.0, 0.0], np.float32)]  # [ceiling, guard]
        deltas: list[np.ndarray] = [np.zeros(2, np.float32)]
        offset = 2
        for s, lv in enumerate(levels):
            # The floor gets a one-texel border (edge copies) at every level, so that its
            # lookups need no clamping: the renderer adds 1 to both floor indices.
            border = 1 if s == self.floor_id else 0
            for k, img in enumerate(lv):
                h, w = img.shape
                if border:
                    img = np.pad(img, 1, mode="edge")
                padded = np.concatenate([img, img[-1:]], axis=0)      # one row on top
                if wrap_u[s]:         # column 0 again after the last: linear u wraps
                    padded = np.concatenate([padded, padded[:, :1]], axis=1)
                by_col = np.ascontiguousarray(padded.T)
                chunks.append(by_col.ravel())
                # Difference to the next column (0 after the last), for the renderer's
                # linear interpolation along u with a single lookup.
                deltas.append((np.concatenate([by_col[1:], by_col[-1:]]) - by_col).ravel())
                base[s, k], stride[s, k], cols[s, k], rows[s, k] = (
                    offset, padded.shape[0], w, h)
                tu[s, k] = sizes_mm[s][0] / w
                tv[s, k] = sizes_mm[s][1] / h
                offset += padded.size
            for k in range(len(lv), n_l):          # coarser than the coarsest: reuse it
                base[s, k], stride[s, k], cols[s, k], rows[s, k] = (
                    base[s, k - 1], stride[s, k - 1], cols[s, k - 1], rows[s, k - 1])
                tu[s, k], tv[s, k] = tu[s, k - 1], tv[s, k - 1]
        texels = np.empty(offset, np.complex64)
        texels.real = np.concatenate(chunks)
        texels.imag = np.concatenate(deltas)
        texels.real[0] = np.float32(self._ceiling)
        #: Every texel as ``value + 1j * (next column's value - value)``.
        self.texels = texels
        #: The texel values alone (a view).
        self.flat = texels.real
        self.base, self.stride, self.cols, self.rows = base, stride, cols, rows
        self.texel_u, self.texel_v = tu, tv
        self.texel0 = np.minimum(tu[:, 0], tv[:, 0])
        self.n_levels = np.array([len(lv) for lv in levels])
        self.wrap_u = np.array(wrap_u)
        #: Per (surface * n_levels + level): base, stride, cols - 1, 1 / texel_u, 1 / texel_v.
        self.level_params = np.stack([base.ravel(), stride.ravel(), cols.ravel() - 1,
                                      1.0 / tu.ravel(), 1.0 / tv.ravel()], axis=1)

    def _tables(self, scene: Scene) -> None:
        cyl = scene.cylinders
        self.cyl = np.array([[c.x_mm, c.y_mm, c.radius_mm, c.height_mm, math.radians(c.seam_deg)]
                             for c in cyl], dtype=np.float64).reshape(-1, 5)
        pan = scene.panels
        rows = []
        for p in pan:
            ex, ey = p.x1_mm - p.x0_mm, p.y1_mm - p.y0_mm
            rows.append([p.x0_mm, p.y0_mm, ex, ey, p.z0_mm, p.z1_mm])
        self.pan = np.array(rows, dtype=np.float64).reshape(-1, 6)
        # Per object (cylinders then panels): z range.
        self.obj_z0 = np.concatenate([np.zeros(len(cyl)), self.pan[:, 4]])
        self.obj_z1 = np.concatenate([self.cyl[:, 3], self.pan[:, 5]])
        r = scene.room
        self.room_box = (r.x0_mm, r.x1_mm, r.y0_mm, r.y1_mm, r.height_mm)

    @property
    def n_objects(self) -> int:
        return self.n_cylinders + self.n_panels

    @property
    def nbytes(self) -> int:
        return int(self.texels.nbytes)

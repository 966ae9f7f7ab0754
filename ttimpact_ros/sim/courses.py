"""Random courses for the closed-loop avoidance benchmark (``ttimpact avoid``,
:mod:`ttimpact_ros.evaluate.closed_loop.benchmark`): pure scene generation, no evaluation.

Every world is a rectangular room built from the simulator's primitives
(:class:`~ttimpact_ros.sim.scene.Room`, :class:`~ttimpact_ros.sim.scene.Cylinder`,
:class:`~ttimpact_ros.sim.scene.Panel`, :class:`~ttimpact_ros.sim.scene.AreaLight`) with a
start pose at the origin facing ``+x`` and a goal ``goal_mm`` straight ahead. The straight
line from start to goal always collides (:func:`line_clearance_mm` < 0 for the benchmark's
robot body, checked when the world is built), so a robot that only drives to its goal crashes.
The benchmark takes them from the world table (:data:`~.world_table.WORLDS` ``"random"``).

Kinds (``index % 3``, so any 3 consecutive worlds hold one of each):

* ``posts``: 5-10 posts (radius 50-200 mm, 1.2-3 m tall) scattered over the room, the first
  one on the line;
* ``wall``: a partition across the line (one end 0.5-1.5 m past the line, the other
  1.2-2.5 m, so the short way round is on a random side), plus 2-4 posts;
* ``corridor``: two long walls 1.4-2.2 m apart along the line with one post on the line
  inside and sometimes a second one beside it.

Textures: each obstacle draws a family from :data:`TEXTURE_FAMILIES`: ``bark`` (the paper's
tree skin, a printed photograph; :func:`~ttimpact_ros.sim.textures.bark_skin`), ``photo``
(a mirror-tiled photograph at a random scale; :func:`~ttimpact_ros.sim.textures.photo_albedo`),
``fabric`` (the paper's hanging cloth at a random reflectance;
:func:`~ttimpact_ros.sim.textures.fabric_albedo`) or ``uniform`` (one flat reflectance: no
texture, so no optic flow but at its silhouette -- the hard case for any flow method;
drawn less often). The room's walls and floor are photographs.

Lighting: ceiling fixtures on a grid (2.5-3.5 m pitch, 2.8-4 m high), in a single row along
the line, or sparse (every other fixture of the grid); ambient 0.1-0.35; overall brightness
0.5-1.4 of the reference (the reference surface then gets that irradiance), so the sensor's
shot noise changes from world to world.

Reproducibility: world ``index`` of seed ``seed`` draws everything from
``numpy.random.default_rng([seed, index, 12])`` -- a world does not depend on how many
worlds are made, and the same (seed, index) gives the same world (tested).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from .clearance import clearance_mm, segment_distance, surface_distances
from .motion import Pose2D
from .scene import AreaLight, Cylinder, Panel, Room, Scene, irradiance
from .textures import (PHOTOS, AlbedoMap, bark_skin, fabric_albedo, photo_albedo,
                       uniform_albedo)

__all__ = [
    "GOAL_MM", "QUICK_GOAL_MM", "TEXTURE_FAMILIES", "TEXTURE_WEIGHTS", "WORLD_KINDS",
    "AvoidWorld", "even_lights", "line_clearance_mm", "make_world", "make_worlds",
    "nearest_surface", "post_ahead_world",
]

#: World kinds, in the order ``index % 3`` picks them.
WORLD_KINDS: tuple[str, ...] = ("posts", "wall", "corridor")
#: Obstacle texture families and how often each is drawn.
TEXTURE_FAMILIES: tuple[str, ...] = ("bark", "photo", "fabric", "uniform")
TEXTURE_WEIGHTS: tuple[float, ...] = (0.3, 0.35, 0.25, 0.1)
#: Start-to-goal distance (mm) of a benchmark world and of a ``--quick`` one.
GOAL_MM: float = 6000.0
QUICK_GOAL_MM: float = 3000.0
#: Robot body radius (mm) the "line collides" guarantee is made for (the benchmark's default).
LINE_BODY_RADIUS_MM: float = 150.0
#: Camera height (mm): the working camera's, where obstacles must reach to be seen.
CAMERA_HEIGHT_MM: float = 350.0


@dataclass(frozen=True, eq=False)
class AvoidWorld:
    """One benchmark world: the scene, start pose, goal and what was drawn.

    ``textures`` names each obstacle's texture family (cylinders first, then panels, as in
    the scene), ``lighting`` the lighting draw.
    """

    seed: int
    index: int
    kind: str
    scene: Scene
    start: Pose2D
    goal_xy_mm: tuple[float, float]
    textures: tuple[str, ...]
    lighting: dict[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return f"{self.kind}-s{self.seed}-w{self.index}"

    @property
    def noise_seed(self) -> int:
        """Sensor-noise seed of this world's frames."""
        return int(self.seed) * 1000 + int(self.index)

    def to_dict(self) -> dict[str, Any]:
        s = self.scene
        r = s.room
        return {
            "name": self.name, "seed": self.seed, "index": self.index, "kind": self.kind,
            "start": {"x_mm": self.start.x_mm, "y_mm": self.start.y_mm,
                      "heading_rad": self.start.heading_rad},
            "goal_mm": list(self.goal_xy_mm),
            "room_mm": [r.x0_mm, r.x1_mm, r.y0_mm, r.y1_mm],
            "cylinders": [{"x_mm": round(c.x_mm, 1), "y_mm": round(c.y_mm, 1),
                           "radius_mm": round(c.radius_mm, 1), "height_mm": round(c.height_mm),
                           "name": c.name} for c in s.cylinders],
            "panels": [{"p0_mm": [round(p.x0_mm, 1), round(p.y0_mm, 1)],
                        "p1_mm": [round(p.x1_mm, 1), round(p.y1_mm, 1)], "name": p.name}
                       for p in s.panels],
            "textures": list(self.textures), "lighting": dict(self.lighting),
        }


# ============================================================================ geometry of a course
def nearest_surface(world: "AvoidWorld", x_mm: float, y_mm: float) -> tuple[str, str]:
    """``(name, texture family)`` of the surface nearest to a point (what a collision there
    hit): an obstacle's name (``post<i>``, ``panel<i>``) and its family
    (:data:`TEXTURE_FAMILIES`), or ``("room", "photo")`` for the room's walls."""
    s = world.scene
    d = surface_distances(s, np.asarray(float(x_mm)), np.asarray(float(y_mm)))
    # AvoidWorld.textures: cylinders first, then panels -- the order of the distances after
    # the room's
    labels = [("room", "photo")] + [(o.name, f) for o, f in
                                    zip((*s.cylinders, *s.panels), world.textures)]
    return labels[int(np.argmin([float(v) for v in d]))]


def line_clearance_mm(world: "AvoidWorld", *, step_mm: float = 10.0) -> float:
    """Smallest :func:`~.clearance.clearance_mm` along the straight line from start to goal."""
    x0, y0 = world.start.x_mm, world.start.y_mm
    gx, gy = world.goal_xy_mm
    n = max(2, int(math.hypot(gx - x0, gy - y0) / step_mm) + 1)
    s = np.linspace(0.0, 1.0, n)
    return float(np.min(clearance_mm(world.scene, x0 + s * (gx - x0), y0 + s * (gy - y0))))


# ============================================================================ textures
def _family(rng: np.random.Generator) -> str:
    return str(rng.choice(TEXTURE_FAMILIES, p=TEXTURE_WEIGHTS))


def _surface_texture(family: str, rng: np.random.Generator, size_mm: tuple[float, float],
                     *, wrap: bool) -> AlbedoMap:
    """An albedo map of ``family`` covering ``size_mm`` (width, height); ``wrap``: around a
    cylinder (``size_mm[0]`` is its circumference)."""
    w, h = float(size_mm[0]), float(size_mm[1])
    if family == "bark":
        name = str(rng.choice(("gravel", "grass")))
        pw = float(rng.uniform(250.0, 450.0))
        if wrap:
            return bark_skin(circumference_mm=w, height_mm=h, texel_mm=4.0, photo_name=name,
                             print_mm=(pw, pw * 1.4))
        # a flat "bark" board: the same print tiled over a panel
        return photo_albedo(name, size_mm=(w, h), tile_mm=(pw, pw * 1.4), texel_mm=4.0,
                            reflectance=(0.04, 0.8))
    if family == "photo":
        name = str(rng.choice(PHOTOS))
        tile = float(rng.uniform(300.0, 1200.0))
        lo = float(rng.uniform(0.03, 0.1))
        hi = float(rng.uniform(0.4, 0.8))
        return photo_albedo(name, size_mm=(w, h), tile_mm=(tile, tile), texel_mm=5.0,
                            reflectance=(lo, hi))
    if family == "fabric":
        return fabric_albedo(float(rng.uniform(0.08, 0.8)), rng, size_mm=(w, h), texel_mm=8.0)
    if family == "uniform":
        return uniform_albedo(float(rng.uniform(0.1, 0.7)), size_mm=(w, h), texel_mm=20.0)
    raise ValueError(f"unknown texture family {family!r} (known: {', '.join(TEXTURE_FAMILIES)})")


def _room(rng: np.random.Generator, x0: float, x1: float, y0: float, y1: float,
          height: float) -> Room:
    wx, wy = x1 - x0, y1 - y0
    walls = []
    for k, size in enumerate(((wx, height), (wy, height), (wx, height), (wy, height))):
        name = str(rng.choice(PHOTOS))
        tile = float(rng.uniform(800.0, 2000.0))
        walls.append(photo_albedo(name, size_mm=size, tile_mm=(tile, tile), texel_mm=10.0,
                                  reflectance=(0.05, float(rng.uniform(0.4, 0.6))),
                                  offset_px=(7 * k, 13 * k)))
    floor = photo_albedo("moon", size_mm=(wx, wy), tile_mm=(2000, 2000), texel_mm=10.0,
                         reflectance=(0.04, 0.30))
    return Room(x0, x1, y0, y1, height, tuple(walls), floor, ceiling_radiance=0.3)


def _lights(rng: np.random.Generator, room: Room) -> tuple[tuple[AreaLight, ...], dict]:
    pitch = float(rng.uniform(2500.0, 3500.0))
    z = float(rng.uniform(2800.0, min(4000.0, room.height_mm - 100.0)))
    pattern = str(rng.choice(("grid", "row", "sparse")))
    xs = np.arange(room.x0_mm + pitch / 2, room.x1_mm, pitch)
    ys = np.arange(room.y0_mm + pitch / 2, room.y1_mm, pitch)
    if pattern == "row":
        pts = [(x, float(rng.uniform(-500.0, 500.0))) for x in xs]
    else:
        pts = [(x, y) for i, x in enumerate(xs) for j, y in enumerate(ys)
               if pattern == "grid" or (i + j) % 2 == 0]
    lights = tuple(AreaLight(float(x), float(y), z, samples_per_side=2) for x, y in pts)
    info = {"pattern": pattern, "fixtures": len(lights), "pitch_mm": round(pitch),
            "height_mm": round(z), "ambient": round(float(rng.uniform(0.1, 0.35)), 3),
            "brightness": round(float(rng.uniform(0.5, 1.4)), 3)}
    return lights, info


# ============================================================================ layouts
def _free(x: float, y: float, rad: float, placed: Sequence[tuple[float, float, float]],
          panels: Sequence[Panel], gap_mm: float) -> bool:
    """Whether a post at (x, y) of radius ``rad`` keeps ``gap_mm`` from the others."""
    if any(math.hypot(x - px, y - py) < rad + pr + gap_mm for px, py, pr in placed):
        return False
    return all(float(segment_distance(np.array(x), np.array(y), p)) >= rad + gap_mm
               for p in panels)


def _place_posts(rng: np.random.Generator, n: int, *, x_range: tuple[float, float],
                 y_range: tuple[float, float], placed: list[tuple[float, float, float]],
                 panels: Sequence[Panel], goal: float,
                 radius: tuple[float, float] = (50.0, 200.0), gap_mm: float = 500.0) -> None:
    tries = 0
    target = len(placed) + n
    while len(placed) < target and tries < 2000:
        tries += 1
        rad = float(rng.uniform(*radius))
        x = float(rng.uniform(*x_range))
        y = float(rng.uniform(*y_range))
        # keep the start and the goal free: the robot must be able to begin and arrive
        if min(math.hypot(x, y), math.hypot(x - goal, y)) < rad + 600.0:
            continue
        if _free(x, y, rad, placed, panels, gap_mm):
            placed.append((x, y, rad))


def _layout(kind: str, rng: np.random.Generator, goal: float
            ) -> tuple[list[tuple[float, float, float]], list[tuple[float, float, float, float]],
                       float]:
    """Posts ``(x, y, r)``, panel segments ``(x0, y0, x1, y1)`` and the room's half width."""
    half = float(rng.uniform(2000.0, 3000.0))
    posts: list[tuple[float, float, float]] = []
    segs: list[tuple[float, float, float, float]] = []
    lo, hi = 0.25 * goal, 0.7 * goal            # where the blocking obstacle stands
    if kind == "posts":
        posts.append((float(rng.uniform(lo, hi)), float(rng.uniform(-60.0, 60.0)),
                      float(rng.uniform(80.0, 200.0))))
        _place_posts(rng, int(rng.integers(4, 10)), x_range=(800.0, goal - 300.0),
                     y_range=(-half + 500.0, half - 500.0), placed=posts, panels=(), goal=goal)
    elif kind == "wall":
        xw = float(rng.uniform(lo, hi))
        side = 1.0 if rng.random() < 0.5 else -1.0
        short = float(rng.uniform(500.0, 1500.0))
        long_ = float(min(rng.uniform(1200.0, 2500.0), half - 600.0))
        y_a, y_b = side * short, -side * long_
        segs.append((xw, y_a, xw, y_b))
        wall = [Panel(xw, y_a, xw, y_b, 0.0, 2000.0, uniform_albedo(0.5, size_mm=(1, 1),
                                                                     texel_mm=1.0))]
        _place_posts(rng, int(rng.integers(2, 5)), x_range=(800.0, goal - 300.0),
                     y_range=(-half + 500.0, half - 500.0), placed=posts, panels=wall, goal=goal)
    elif kind == "corridor":
        w2 = float(rng.uniform(700.0, 1100.0))
        x_a, x_b = 600.0, goal - 600.0
        segs += [(x_a, w2, x_b, w2), (x_b, -w2, x_a, -w2)]
        r0 = float(rng.uniform(70.0, min(180.0, w2 - 500.0)))
        posts.append((float(rng.uniform(lo, hi)), float(rng.uniform(-50.0, 50.0)), r0))
        if rng.random() < 0.5:
            walls = [Panel(*s, 0.0, 2000.0, uniform_albedo(0.5, size_mm=(1, 1), texel_mm=1.0))
                     for s in segs]
            _place_posts(rng, 1, x_range=(x_a + 500.0, x_b - 500.0),
                         y_range=(-w2 + 200.0, w2 - 200.0), placed=posts, panels=walls, goal=goal,
                         radius=(50.0, 120.0), gap_mm=350.0)
    else:
        raise ValueError(f"unknown world kind {kind!r} (known: {', '.join(WORLD_KINDS)})")
    return posts, segs, half


# ============================================================================ worlds
def make_world(seed: int, index: int, *, goal_mm: float = GOAL_MM,
               shadows: bool = True) -> AvoidWorld:
    """World ``index`` of ``seed`` (module docstring); kind ``WORLD_KINDS[index % 3]``.

    Raises ``RuntimeError`` if no layout whose straight line collides is found (it always
    is: the blocking obstacle is on the line by construction).
    """
    if not goal_mm >= 1500.0:
        raise ValueError(f"goal_mm must be >= 1500, got {goal_mm}")
    if index < 0:
        raise ValueError(f"world index must be >= 0, got {index}")
    kind = WORLD_KINDS[int(index) % len(WORLD_KINDS)]
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, int(index), 12])
    posts, segs, half = _layout(kind, rng, goal_mm)
    height = float(rng.uniform(3000.0, 5000.0))
    room = _room(rng, -1500.0, goal_mm + 1500.0, -half, half, height)
    families: list[str] = []
    cylinders = []
    for i, (x, y, r) in enumerate(posts):
        fam = _family(rng)
        h = float(rng.uniform(1200.0, 3000.0))
        skin = _surface_texture(fam, rng, (2.0 * math.pi * r, h), wrap=True)
        cylinders.append(Cylinder(x, y, r, h, skin, seam_deg=float(rng.uniform(0.0, 360.0)),
                                  name=f"post{i}"))
        families.append(fam)
    panels = []
    for i, (x0, y0, x1, y1) in enumerate(segs):
        fam = _family(rng)
        h = float(rng.uniform(1500.0, 2500.0))
        tex = _surface_texture(fam, rng, (math.hypot(x1 - x0, y1 - y0), h), wrap=False)
        panels.append(Panel(x0, y0, x1, y1, 0.0, h, tex, name=f"panel{i}"))
        families.append(fam)
    lights, info = _lights(rng, room)
    ref = irradiance(np.array([[goal_mm / 2.0, room.y0_mm + 0.01, CAMERA_HEIGHT_MM]]),
                     np.array([[0.0, 1.0, 0.0]]), lights)[0]
    scene = Scene(room=room, cylinders=tuple(cylinders), panels=tuple(panels), lights=lights,
                  ambient=info["ambient"], irradiance_scale=info["brightness"] / ref,
                  shadows=shadows,
                  lightmap_mm={"cylinder": 20.0, "panel": 20.0, "wall": 250.0, "floor": 100.0},
                  name=f"avoid-{kind}(seed={seed}, index={index})")
    world = AvoidWorld(int(seed), int(index), kind, scene, Pose2D(0.0, 0.0, 0.0),
                       (float(goal_mm), 0.0), tuple(families), info)
    if not line_clearance_mm(world) < LINE_BODY_RADIUS_MM:
        raise RuntimeError(f"world {world.name}: the straight line does not collide")
    return world


def even_lights(room: Room, ys_mm: Sequence[float], ref_x_mm: float
                ) -> tuple[tuple[AreaLight, ...], float]:
    """Ceiling fixtures 3 m high every 3 m along ``x`` (from 1.5 m inside the room) in rows
    at ``ys_mm``, and the irradiance they give the south wall at ``ref_x_mm`` and the camera's
    height (the reference a scene's ``irradiance_scale`` divides by)."""
    lights = tuple(AreaLight(float(x), float(y), 3000.0, samples_per_side=2)
                   for x in np.arange(room.x0_mm + 1500.0, room.x1_mm, 3000.0)
                   for y in ys_mm)
    ref = irradiance(np.array([[ref_x_mm, room.y0_mm + 0.01, CAMERA_HEIGHT_MM]]),
                     np.array([[0.0, 1.0, 0.0]]), lights)[0]
    return lights, float(ref)


def post_ahead_world(*, post_x_mm: float = 2000.0, post_y_mm: float = 0.0,
                     radius_mm: float = 100.0, goal_mm: float = 4000.0,
                     seed: int = 0) -> AvoidWorld:
    """A sanity world: one bark-textured post on (or beside) the straight line to the goal in
    an otherwise empty, evenly lit room (kind ``post_ahead``; the benchmark's tests)."""
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, 99, 12])
    room = _room(rng, -1500.0, goal_mm + 1500.0, -2500.0, 2500.0, 3500.0)
    h = 2500.0
    skin = bark_skin(circumference_mm=2.0 * math.pi * radius_mm, height_mm=h, texel_mm=4.0)
    post = Cylinder(float(post_x_mm), float(post_y_mm), float(radius_mm), h, skin,
                    seam_deg=180.0, name="post0")
    lights, ref = even_lights(room, (-1250.0, 1250.0), goal_mm / 2.0)
    scene = Scene(room=room, cylinders=(post,), lights=lights, ambient=0.2,
                  irradiance_scale=1.0 / ref, shadows=False,
                  lightmap_mm={"cylinder": 20.0, "panel": 20.0, "wall": 250.0, "floor": 100.0},
                  name="avoid-post-ahead")
    return AvoidWorld(int(seed), 0, "post_ahead", scene, Pose2D(0.0, 0.0, 0.0),
                      (float(goal_mm), 0.0), ("bark",),
                      {"pattern": "grid", "fixtures": len(lights), "ambient": 0.2,
                       "brightness": 1.0})


def make_worlds(n: int, seed: int = 0, *, goal_mm: float = GOAL_MM, start: int = 0,
                shadows: bool = True) -> list[AvoidWorld]:
    """Worlds ``start .. start + n - 1`` of ``seed`` (:func:`make_world`)."""
    if n < 1:
        raise ValueError(f"need at least one world, got {n}")
    return [make_world(seed, i, goal_mm=goal_mm, shadows=shadows)
            for i in range(start, start + n)]

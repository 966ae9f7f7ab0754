"""Ready-made worlds: the paper's rail set-up and a robot circuit past textured posts.

:func:`paper_scene` reproduces Figs. 1-2 and Tables 1-2 of the paper: a 90 mm pipe, 1200 mm
tall, wrapped in a grey bark print, standing on the floor directly under a ceiling fixture,
with a fabric background hanging right behind it (its face at ``L + 45`` mm from the rail, the
pipe's back touching it) and the lab around. The world is anchored to the target (the paper's
target and background "remained stationary for all testing" and the rail was moved), so one
lit scene per background serves every distance: the rail runs along ``y = -L``.

:func:`posts_world` and :func:`posts_trajectory` give the camera node's live demo: a stadium
loop past posts of various widths at various distances on both sides.

:func:`corridor_world` / :func:`corridor_trajectory` and :func:`hall_world` /
:func:`hall_trajectory` are the closed-loop accuracy worlds (``ttimpact accuracy``,
:mod:`ttimpact_ros.evaluate.closed_loop.runs`): a long corridor between two textured walls,
driven on a slight diagonal so the two perpendicular ranges sweep through the seconds that
matter, and a large hall with a few obstacles far apart beside a loop. Their trajectories
stand still first and last (:class:`ttimpact_ros.sim.motion.StartStop`). The world table
(:mod:`.world_table`) names them for the runs and the camera node.

Background reflectance (Table 2): the relative intensities were measured by the paper's own
monochrome camera and normalised so black is 0 and white 1. A linear camera sees radiance
proportional to reflectance under the same light, so the inverse is linear:
``rho = FABRIC_BLACK + I * (FABRIC_WHITE - FABRIC_BLACK)``, with the black and white fabric
reflectances of ordinary dyed cotton (3 % and 85 %). The black fabric is therefore dark but
not zero, as in the paper's recordings.
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from .motion import StadiumLoop, StartStop, WaypointTrajectory
from .scene import AreaLight, Cylinder, Panel, Room, Scene, irradiance
from .textures import bark_skin, fabric_albedo, photo_albedo, uniform_albedo

__all__ = [
    "CORRIDOR", "FABRIC_BLACK", "FABRIC_WHITE", "HALL_LOOP", "HALL_OBSTACLES", "HALL_SIZE_MM",
    "PAPER_GEOMETRY",
    "background_reflectance", "corridor_line", "corridor_line_s", "corridor_trajectory",
    "corridor_world", "hall_loop", "hall_trajectory", "hall_world", "paper_scene",
    "posts_trajectory", "posts_world",
]

#: Reflectance of the black and the white fabric (Table 2 intensities 0 and 1).
FABRIC_BLACK: float = 0.03
FABRIC_WHITE: float = 0.85

#: The paper's physical set-up (mm): Table 1, 3.1, 3.4.
PAPER_GEOMETRY: dict[str, float] = {
    "camera_height_mm": 350.0,        # H, Table 1
    "target_radius_mm": 45.0,         # 90 mm PVC pipe
    "target_height_mm": 1200.0,       # 1200 mm sections
    "background_gap_mm": 45.0,        # background at L + 45 mm: touching the pipe's back
    "travel_mm": 2600.0,              # encoded linear travel of the x-axis
    "target_x_mm": 1500.0,            # target along the rail from the start (see experiment)
    "fabric_width_mm": 4000.0,        # covers the whole rail run with 0.5 m to spare
    "fabric_height_mm": 2000.0,
    "fixture_height_mm": 2600.0,
    "fixture_pitch_mm": 1200.0,
}

#: How much brighter the target's ambient light gets per unit background reflectance (the
#: paper's Fig. 11a: "a white background is more reflective of environmental lighting").
TARGET_BOUNCE_GAIN: float = 1.0


def background_reflectance(intensity: float) -> float:
    """Fabric reflectance for a Table 2 relative intensity in [0, 1] (module docstring)."""
    if not 0.0 <= intensity <= 1.0:
        raise ValueError(f"background relative intensity {intensity} must be in [0, 1]")
    return FABRIC_BLACK + intensity * (FABRIC_WHITE - FABRIC_BLACK)


def _paper_lights(x_t: float, y_t: float) -> tuple[AreaLight, ...]:
    """Ceiling fixtures on a 1200 mm grid with one directly above the target (3.1)."""
    g = PAPER_GEOMETRY
    pitch = g["fixture_pitch_mm"]
    return tuple(AreaLight(x_t + i * pitch, y_t + j * pitch, g["fixture_height_mm"])
                 for j in (0, -1, -2) for i in (-2, -1, 0, 1, 2))


@lru_cache(maxsize=2)
def paper_scene(background_intensity: float, *, seed: int = 0, target: str = "bark",
                background: str = "fabric", shadows: bool = True,
                target_x_mm: float = PAPER_GEOMETRY["target_x_mm"]) -> Scene:
    """The paper's set-up for one background (cached: the last two are kept).

    The target's axis is at ``(target_x_mm, 0)``; the background's face at ``y = 45``; a rail
    at distance ``L`` runs along ``y = -L`` from ``x = 0`` (see
    :class:`ttimpact_ros.sim.experiment.RailRecording`).

    Parameters
    ----------
    background_intensity : float
        Table 2 relative intensity, 0 (black) .. 1 (white).
    seed : int
        Seeds the fabric's folds and blotches (same seed -> same fabric).
    target : {"bark", "uniform"}
        ``"uniform"`` replaces the bark print by a flat 0.25 reflectance (tests measure the
        target's silhouette with it).
    background : {"fabric", "uniform"}
        ``"uniform"`` removes the fabric's ripples.
    shadows : bool
        Bake the target's shadows (the paper's overhead lighting).
    target_x_mm : float
        Target position along the rail from the rail's start (mm).
    """
    g = PAPER_GEOMETRY
    rho = background_reflectance(float(background_intensity))
    x_t, y_t = float(target_x_mm), 0.0
    r, h = g["target_radius_mm"], g["target_height_mm"]
    if target == "bark":
        skin = bark_skin(circumference_mm=2.0 * math.pi * r, height_mm=h)
    elif target == "uniform":
        skin = uniform_albedo(0.25, size_mm=(2.0 * math.pi * r, h), texel_mm=2.0)
    else:
        raise ValueError(f"target must be 'bark' or 'uniform', got {target!r}")
    fw, fh = g["fabric_width_mm"], g["fabric_height_mm"]
    if background == "fabric":
        rng = np.random.default_rng([int(seed), 2022])
        cloth = fabric_albedo(rho, rng, size_mm=(fw, fh), texel_mm=4.0)
    elif background == "uniform":
        cloth = uniform_albedo(rho, size_mm=(fw, fh), texel_mm=20.0)
    else:
        raise ValueError(f"background must be 'fabric' or 'uniform', got {background!r}")
    y_bg = y_t + g["background_gap_mm"]
    pipe = Cylinder(x_t, y_t, r, h, skin, seam_deg=90.0,
                    ambient_gain=1.0 + TARGET_BOUNCE_GAIN * rho, name="target")
    fabric = Panel(x_t - fw / 2, y_bg, x_t + fw / 2, y_bg, 0.0, fh, cloth, name="background")
    # The lab: walls at least 1.1 m from every fixture (no hot spots), 5 m high so the
    # ceiling stays out of the +38 deg field of view almost everywhere.
    room = _lab_room(x0=-2500.0, x1=x_t + 3500.0, y0=-3500.0, y1=1000.0, height=5000.0)
    lights = _paper_lights(x_t, y_t)
    # Normalise so the unshadowed fabric at the camera's height receives irradiance 1.
    ref = irradiance(np.array([[x_t + 700.0, y_bg - 0.01, g["camera_height_mm"]]]),
                     np.array([[0.0, -1.0, 0.0]]), lights)[0]
    return Scene(room=room, cylinders=(pipe,), panels=(fabric,), lights=lights, ambient=0.15,
                 irradiance_scale=1.0 / ref, shadows=shadows,
                 name=f"paper(I={background_intensity:g})")


def _lab_room(*, x0: float, x1: float, y0: float, y1: float, height: float) -> Room:
    """A lab: brick and rough-plaster walls, a concrete-like floor (bundled photographs)."""
    wx, wy = x1 - x0, y1 - y0
    walls = (
        photo_albedo("brick", size_mm=(wx, height), tile_mm=(1200, 1200), texel_mm=10.0,
                     reflectance=(0.05, 0.55)),
        photo_albedo("gravel", size_mm=(wy, height), tile_mm=(1500, 1500), texel_mm=10.0,
                     reflectance=(0.10, 0.60)),
        photo_albedo("brick", size_mm=(wx, height), tile_mm=(1000, 1000), texel_mm=10.0,
                     reflectance=(0.05, 0.50), offset_px=(37, 53)),
        photo_albedo("grass", size_mm=(wy, height), tile_mm=(1500, 1500), texel_mm=10.0,
                     reflectance=(0.05, 0.50)),
    )
    floor = photo_albedo("moon", size_mm=(wx, wy), tile_mm=(2000, 2000), texel_mm=10.0,
                         reflectance=(0.04, 0.30))
    return Room(x0, x1, y0, y1, height, walls, floor, ceiling_radiance=0.3)


# ====================================================================== posts world
#: The demo loop: 6 m straights, 1.5 m radius, 250 mm/s (below eq. 14's limit for posts
#: >= 0.3 m away at 100 fps: 0.3 m * 100 * tan(1 deg) = 524 mm/s).
POSTS_LOOP = StadiumLoop(straight_mm=6000.0, radius_mm=1500.0, velocity_mm_s=250.0)


def posts_trajectory(velocity_mm_s: float = POSTS_LOOP.velocity_mm_s) -> StadiumLoop:
    """The endless loop of :func:`posts_world` at ``velocity_mm_s`` (mm/s)."""
    L = POSTS_LOOP
    return StadiumLoop(L.straight_mm, L.radius_mm, float(velocity_mm_s), L.x0_mm, L.y0_mm)


def _distance_to_loop(x: float, y: float, loop: StadiumLoop) -> float:
    """Distance (mm) from a point to the loop's centre line."""
    L, R = loop.straight_mm, loop.radius_mm
    cx = min(max(x, loop.x0_mm), loop.x0_mm + L)
    cy = loop.y0_mm + R
    d = math.hypot(x - cx, y - cy)
    if loop.x0_mm <= x <= loop.x0_mm + L:
        return abs(abs(y - cy) - R)
    return abs(d - R)


@lru_cache(maxsize=4)
def posts_world(seed: int = 0, *, n_posts: int = 14, shadows: bool = True) -> Scene:
    """A hall with textured posts beside the :func:`posts_trajectory` loop (cached).

    Posts (radius 40-120 mm, height 1.5-3 m, bark or grass prints at random scales) stand
    inside and outside the loop at 0.3-2 m from the path; the loop's straights are pure
    translations like the paper's rail, with the inside of the loop on the camera's LEFT.

    Parameters
    ----------
    seed : int
        Post positions, sizes and textures.
    n_posts : int
        Number of posts.
    shadows : bool
        Bake the posts' shadows (slower to build).
    """
    rng = np.random.default_rng([int(seed), 5])
    loop = POSTS_LOOP
    posts: list[Cylinder] = []
    tries = 0
    while len(posts) < n_posts:
        tries += 1
        if tries > 10000:
            raise RuntimeError("could not place the posts")
        x = rng.uniform(loop.x0_mm - 1000.0, loop.x0_mm + loop.straight_mm + 1000.0)
        y = rng.uniform(loop.y0_mm - 2000.0, loop.y0_mm + 2 * loop.radius_mm + 2000.0)
        rad = rng.uniform(40.0, 120.0)
        gap = _distance_to_loop(x, y, loop) - rad
        if not 300.0 <= gap <= 2000.0:
            continue
        if any(math.hypot(x - p.x_mm, y - p.y_mm) < rad + p.radius_mm + 400.0 for p in posts):
            continue
        height = rng.uniform(1500.0, 3000.0)
        name = ("gravel", "grass")[int(rng.integers(2))]
        w = rng.uniform(250.0, 450.0)
        skin = bark_skin(circumference_mm=2.0 * math.pi * rad, height_mm=height, texel_mm=2.0,
                         photo_name=name, print_mm=(w, w * 1.4))
        posts.append(Cylinder(x, y, rad, height, skin, seam_deg=float(rng.uniform(0, 360)),
                              name=f"post{len(posts)}"))
    room = _lab_room(x0=loop.x0_mm - 4000.0, x1=loop.x0_mm + loop.straight_mm + 4000.0,
                     y0=loop.y0_mm - 4000.0, y1=loop.y0_mm + 2 * loop.radius_mm + 4000.0,
                     height=6000.0)
    lights = tuple(AreaLight(x, y, 3500.0, samples_per_side=2)
                   for x in np.arange(room.x0_mm + 2000.0, room.x1_mm - 1000.0, 3000.0)
                   for y in np.arange(room.y0_mm + 2000.0, room.y1_mm - 1000.0, 3000.0))
    ref = irradiance(np.array([[loop.x0_mm + loop.straight_mm / 2, loop.y0_mm, 350.0]]),
                     np.array([[0.0, -1.0, 0.0]]), lights)[0]
    return Scene(room=room, cylinders=tuple(posts), panels=(), lights=lights, ambient=0.2,
                 irradiance_scale=1.0 / ref, shadows=shadows,
                 lightmap_mm={"cylinder": 20.0, "panel": 20.0, "wall": 250.0, "floor": 100.0},
                 name=f"posts(seed={seed})")


# ====================================================================== corridor
#: The corridor (mm): the room's two long walls are the corridor's walls, ``y = -width/2``
#: (RIGHT when driving along ``+x``) and ``y = +width/2`` (LEFT). The drive starts at
#: ``start_x_mm`` with the camera ``start_y_mm`` off the centre line and runs straight for
#: ``sweep_mm``, drifting towards the left wall by ``drift_mm`` (4.6 deg): the left range
#: falls from 1050 to 450 mm and the right one rises from 450 to 1050 mm, so at 250 mm/s the
#: perpendicular times to impact sweep 4.2 s -> 1.8 s and 1.8 s -> 4.2 s, inside the
#: [1, 6] s band and across the 2 s warning level.
CORRIDOR: dict[str, float] = {
    "length_mm": 30000.0,
    "width_mm": 1500.0,
    "height_mm": 2600.0,
    "start_x_mm": 2000.0,
    "start_y_mm": -300.0,
    "sweep_mm": 7500.0,
    "drift_mm": 600.0,
}


@lru_cache(maxsize=2)
def corridor_world() -> Scene:
    """A 30 m long, 1.5 m wide, 2.6 m high corridor with textured walls (cached).

    The long walls carry a brick photograph (left, ``y = +750``) and a gravel photograph
    (right, ``y = -750``), tiled at about a metre; the end walls are brick and grass, the floor
    the ``moon`` photograph, all from scikit-image's bundled images. Ceiling fixtures every
    2.5 m along the centre line; no obstacles, so the ground truth at the LEFT and RIGHT
    perpendiculars is the wall's range.
    """
    c = CORRIDOR
    x0, x1 = 0.0, c["length_mm"]
    y0, y1 = -c["width_mm"] / 2.0, c["width_mm"] / 2.0
    h = c["height_mm"]
    wx, wy = x1 - x0, y1 - y0
    walls = (
        photo_albedo("gravel", size_mm=(wx, h), tile_mm=(900, 900), texel_mm=8.0,
                     reflectance=(0.06, 0.60)),
        photo_albedo("brick", size_mm=(wy, h), tile_mm=(1200, 1200), texel_mm=10.0,
                     reflectance=(0.05, 0.50)),
        photo_albedo("brick", size_mm=(wx, h), tile_mm=(1000, 1000), texel_mm=8.0,
                     reflectance=(0.05, 0.55), offset_px=(21, 40)),
        photo_albedo("grass", size_mm=(wy, h), tile_mm=(1200, 1200), texel_mm=10.0,
                     reflectance=(0.05, 0.50)),
    )
    floor = photo_albedo("moon", size_mm=(wx, wy), tile_mm=(1500, 1500), texel_mm=10.0,
                         reflectance=(0.04, 0.30))
    room = Room(x0, x1, y0, y1, h, walls, floor, ceiling_radiance=0.3)
    lights = tuple(AreaLight(x, 0.0, h - 100.0, size_x_mm=600.0, size_y_mm=300.0,
                             samples_per_side=2)
                   for x in np.arange(x0 + 1250.0, x1, 2500.0))
    ref = irradiance(np.array([[x0 + wx / 2, y1 - 0.01, 350.0]]),
                     np.array([[0.0, -1.0, 0.0]]), lights)[0]
    return Scene(room=room, lights=lights, ambient=0.2, irradiance_scale=1.0 / ref,
                 shadows=False, lightmap_mm={"cylinder": 20.0, "panel": 20.0, "wall": 100.0,
                                             "floor": 100.0},
                 name="corridor")


def corridor_line_s(velocity_mm_s: float = 250.0) -> float:
    """How long (s) the drive along the corridor's line lasts at ``velocity_mm_s``."""
    c = CORRIDOR
    return math.hypot(c["sweep_mm"], c["drift_mm"]) / float(velocity_mm_s)


def corridor_line(velocity_mm_s: float = 250.0) -> WaypointTrajectory:
    """The corridor's line (:data:`CORRIDOR`: ``sweep_mm`` long from ``(start_x_mm,
    start_y_mm)``, ``drift_mm`` to the left over it: pure translation) at ``velocity_mm_s``,
    :func:`corridor_line_s` long."""
    c = CORRIDOR
    v = float(velocity_mm_s)
    if not v > 0:
        raise ValueError(f"corridor velocity must be > 0 mm/s, got {velocity_mm_s}")
    heading = math.atan2(c["drift_mm"], c["sweep_mm"])
    return WaypointTrajectory([0.0, corridor_line_s(v)],
                              [c["start_x_mm"], c["start_x_mm"] + c["sweep_mm"]],
                              [c["start_y_mm"], c["start_y_mm"] + c["drift_mm"]],
                              [heading, heading])


def corridor_trajectory(velocity_mm_s: float = 250.0, *, still_s: float = 5.0,
                        drive_s: float | None = None, end_still_s: float = 2.0) -> StartStop:
    """Still, then a straight drive down :func:`corridor_world` drifting left, then still.

    The drive follows :func:`corridor_line` at ``velocity_mm_s`` for ``drive_s`` seconds
    (default: the whole line, 30 s at 250 mm/s); ``ValueError`` for a drive longer than the
    line.
    """
    line = corridor_line(velocity_mm_s)
    v = float(velocity_mm_s)
    line_s = corridor_line_s(v)
    drive = line_s if drive_s is None else float(drive_s)
    if drive > line_s + 1e-9:
        raise ValueError(f"a {drive:g} s corridor drive at {v:g} mm/s is longer than the "
                         f"corridor's line ({line_s:.1f} s at that speed)")
    return StartStop(line, still_s=still_s, drive_s=drive, end_still_s=end_still_s)


# ====================================================================== hall
#: The hall's loop (mm): 6 m straights, 2 m radius, starting 3 m from the south wall of a
#: 20 m x 14 m hall; anticlockwise, so the inside of the loop is on the camera's LEFT.
HALL_LOOP = StadiumLoop(straight_mm=6000.0, radius_mm=2000.0, velocity_mm_s=250.0,
                        x0_mm=5000.0, y0_mm=3000.0)
#: Obstacles beside the loop, far apart: (arc length along the loop from its start (mm),
#: side (+1 LEFT, -1 RIGHT), gap from the path to the surface (mm), kind, size (mm): a
#: cylinder's radius or a partition's length). The partition stands parallel to the path.
#: At 250 mm/s the two close posts on the LEFT pass at 1.8 s and 1.6 s (below the 2 s
#: warning level), the others at 2.8-4.8 s; the last is reached only by drives beyond 30 s.
HALL_OBSTACLES: tuple[tuple[float, int, float, str, float], ...] = (
    (1200.0, +1, 450.0, "cylinder", 300.0),
    (3000.0, -1, 700.0, "cylinder", 400.0),
    (4800.0, +1, 1200.0, "partition", 1500.0),
    (6900.0, +1, 400.0, "cylinder", 250.0),
    (9000.0, -1, 900.0, "cylinder", 350.0),
)
#: The hall's extent (mm): x, y, height.
HALL_SIZE_MM: tuple[float, float, float] = (20000.0, 14000.0, 5000.0)


@lru_cache(maxsize=2)
def hall_world(*, shadows: bool = True) -> Scene:
    """A 20 m x 14 m x 5 m hall with a few obstacles far apart beside :data:`HALL_LOOP` (cached).

    Obstacles (:data:`HALL_OBSTACLES`): four posts (radius 250-400 mm, 2.5 m tall, gravel or
    grass prints) and one 1.5 m partition (a brick print, 2 m tall), 0.4-1.2 m from the path
    and about 2 m apart along it; the hall's walls (the lab's photographs) are 3-11 m away
    from the path, so most of the time nothing is close.

    Parameters
    ----------
    shadows : bool
        Bake the posts' shadows.
    """
    loop = HALL_LOOP
    cylinders: list[Cylinder] = []
    panels: list[Panel] = []
    for i, (s, side, gap, kind, size) in enumerate(HALL_OBSTACLES):
        p = loop.pose(s / loop.velocity_mm_s)
        nx, ny = -math.sin(p.heading_rad) * side, math.cos(p.heading_rad) * side
        if kind == "cylinder":
            d = gap + size
            name = ("gravel", "grass")[i % 2]
            skin = bark_skin(circumference_mm=2.0 * math.pi * size, height_mm=2500.0,
                             texel_mm=2.0, photo_name=name, print_mm=(350.0, 490.0))
            cylinders.append(Cylinder(p.x_mm + d * nx, p.y_mm + d * ny, size, 2500.0, skin,
                                      seam_deg=math.degrees(math.atan2(ny, nx)),
                                      name=f"post{i}"))
        else:
            tx, ty = math.cos(p.heading_rad), math.sin(p.heading_rad)
            cx, cy = p.x_mm + gap * nx, p.y_mm + gap * ny
            tex = photo_albedo("brick", size_mm=(size, 2000.0), tile_mm=(800, 800),
                               texel_mm=4.0, reflectance=(0.05, 0.55))
            panels.append(Panel(cx - tx * size / 2, cy - ty * size / 2, cx + tx * size / 2,
                                cy + ty * size / 2, 0.0, 2000.0, tex, name=f"partition{i}"))
    wx, wy, h = HALL_SIZE_MM
    room = _lab_room(x0=0.0, x1=wx, y0=0.0, y1=wy, height=h)
    lights = tuple(AreaLight(x, y, 4000.0, samples_per_side=2)
                   for x in np.arange(2000.0, wx - 1000.0, 3000.0)
                   for y in np.arange(2000.0, wy - 1000.0, 3000.0))
    ref = irradiance(np.array([[loop.x0_mm + loop.straight_mm / 2, 0.01, 350.0]]),
                     np.array([[0.0, 1.0, 0.0]]), lights)[0]
    return Scene(room=room, cylinders=tuple(cylinders), panels=tuple(panels), lights=lights,
                 ambient=0.2, irradiance_scale=1.0 / ref, shadows=shadows,
                 lightmap_mm={"cylinder": 20.0, "panel": 20.0, "wall": 250.0, "floor": 100.0},
                 name="hall")


def hall_loop(velocity_mm_s: float = 250.0) -> StadiumLoop:
    """:data:`HALL_LOOP` at ``velocity_mm_s``."""
    loop = HALL_LOOP
    return StadiumLoop(loop.straight_mm, loop.radius_mm, float(velocity_mm_s), loop.x0_mm,
                       loop.y0_mm)


def hall_trajectory(velocity_mm_s: float = 250.0, *, still_s: float = 5.0,
                    drive_s: float = 30.0, end_still_s: float = 2.0) -> StartStop:
    """Still, then :data:`HALL_LOOP` from its start at ``velocity_mm_s`` for ``drive_s``
    seconds (the first straight, then into the turn), then still."""
    return StartStop(hall_loop(velocity_mm_s), still_s=still_s, drive_s=drive_s,
                     end_still_s=end_still_s)

"""Ready-made worlds: the paper's rail set-up and a robot circuit past textured posts.

:func:`paper_scene` reproduces Figs. 1-2 and Tables 1-2 of the paper: a 90 mm pipe, 1200 mm
tall, wrapped in a grey bark print, standing on the floor directly under a ceiling fixture,
with a fabric background hanging right behind it (its face at ``L + 45`` mm from the rail, the
pipe's back touching it) and the lab around. The world is anchored to the target (the paper's
target and background "remained stationary for all testing" and the rail was moved), so one
lit scene per background serves every distance: the rail runs along ``y = -L``.

:func:`posts_world` and :func:`posts_trajectory` give the camera node's live demo: a stadium
loop past posts of various widths at various distances on both sides.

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

from .motion import StadiumLoop
from .scene import AreaLight, Cylinder, Panel, Room, Scene, irradiance
from .textures import bark_skin, fabric_albedo, photo_albedo, uniform_albedo

__all__ = [
    "FABRIC_BLACK", "FABRIC_WHITE", "PAPER_GEOMETRY", "background_reflectance", "paper_scene",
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

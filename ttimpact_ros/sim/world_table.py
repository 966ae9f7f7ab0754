"""The world table: every named simulated world, what kind it is and how it is built.

Two kinds:

* ``drive`` (:class:`DriveWorld`): a scene and a scripted path through it; the closed-loop
  accuracy runs and calibration drives (``ttimpact accuracy``, ``ttimpact calibrate
  --closed-loop``) stand still, follow the path, and stand still again
  (:meth:`DriveWorld.drive`), and the camera node's simulator follows it without end. The
  ground truth is the path's geometry: ``L / v`` along each field's azimuth
  (:func:`~.simulation.perpendicular_tti`).
* ``course`` (:class:`CourseWorld`): a start pose and a goal in a scene, driven by a
  controller (the avoidance benchmark, ``ttimpact avoid``); ``course(seed, index, goal_mm)``
  builds world ``index`` of ``seed``. The ground truth is the scene's geometry: the ranges
  (:meth:`~.scene.Scene.range_at`) and the body's clearance (:mod:`.clearance`).

Adding a world is one builder function plus one entry here (docs/architecture.md, "Adding a
world").
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

from .courses import AvoidWorld, make_world, post_ahead_world
from .motion import StartStop, Trajectory
from .scene import Scene
from .worlds import (POSTS_LOOP, corridor_line, corridor_line_s, corridor_world, hall_loop,
                     hall_world, posts_trajectory, posts_world)

__all__ = ["BENCHMARK_WORLD", "LIVE_WORLD", "CourseWorld", "DriveWorld", "WORLDS", "course_world",
           "drive_world", "world_kinds"]


@dataclass(frozen=True)
class DriveWorld:
    """A scene and a scripted path through it (kind ``drive``).

    ``scene_of(seed)`` builds the scene (``seeded``: the seed picks its layout, and a run's
    name carries it); ``path_of(speed_mm_s)`` the moving part of a drive from its start;
    ``path_s_of(speed_mm_s)`` how long that path lasts (None: endless, a loop).
    """

    scene_of: Callable[[int], Scene]
    path_of: Callable[[float], Trajectory]
    path_s_of: Callable[[float], float] | None = None
    seeded: bool = False
    speed_mm_s: float = 250.0

    kind = "drive"

    def scene(self, seed: int = 0) -> Scene:
        return self.scene_of(seed)

    def path(self, speed_mm_s: float | None = None) -> Trajectory:
        """The path at ``speed_mm_s`` (default :attr:`speed_mm_s`)."""
        return self.path_of(self.speed_mm_s if speed_mm_s is None else speed_mm_s)

    def drive(self, speed_mm_s: float, *, still_s: float, drive_s: float,
              end_still_s: float) -> StartStop:
        """Still for ``still_s``, the path for ``drive_s`` (cut to a finite path's end), still
        for ``end_still_s``."""
        if self.path_s_of is not None:
            drive_s = float(min(drive_s, self.path_s_of(speed_mm_s)))
        return StartStop(self.path_of(speed_mm_s), still_s=still_s, drive_s=drive_s,
                         end_still_s=end_still_s)


@dataclass(frozen=True)
class CourseWorld:
    """Courses from a start to a goal (kind ``course``): ``course_of(seed, index,
    goal_mm=...)`` builds world ``index`` of ``seed``."""

    course_of: Callable[..., AvoidWorld]

    kind = "course"

    def course(self, seed: int, index: int, **kw: Any) -> AvoidWorld:
        return self.course_of(seed, index, **kw)


def _post_ahead(seed: int, index: int, **kw: Any) -> AvoidWorld:
    # one fixed layout: the index draws nothing
    return post_ahead_world(seed=seed, **kw)


#: Name -> world. ``posts``: the live demo's loop past textured posts (one layout per seed);
#: ``corridor`` and ``hall``: the accuracy worlds; ``random``: the benchmark's random courses
#: (:mod:`.courses`); ``post_ahead``: one post on the way to the goal (a sanity course).
WORLDS: dict[str, DriveWorld | CourseWorld] = {
    "posts": DriveWorld(posts_world, posts_trajectory, seeded=True,
                        speed_mm_s=POSTS_LOOP.velocity_mm_s),
    "corridor": DriveWorld(lambda seed: corridor_world(), corridor_line, corridor_line_s),
    "hall": DriveWorld(lambda seed: hall_world(), hall_loop),
    "random": CourseWorld(make_world),
    "post_ahead": CourseWorld(_post_ahead),
}
#: The benchmark's courses.
BENCHMARK_WORLD = "random"
#: The camera node's simulated world (``sim_spec`` ``posts``): the live demo's loop.
LIVE_WORLD = "posts"


def world_kinds(kind: str) -> list[str]:
    """The names of the worlds of ``kind`` (``drive`` or ``course``), in table order."""
    return [n for n, w in WORLDS.items() if w.kind == kind]


def drive_world(name: str) -> DriveWorld:
    """The drive world ``name``; ``ValueError`` naming the known ones otherwise."""
    world = WORLDS.get(name)
    if not isinstance(world, DriveWorld):
        raise ValueError(f"unknown world {name!r} (known: {', '.join(world_kinds('drive'))})")
    return world


def course_world(name: str) -> CourseWorld:
    """The course world ``name``; ``ValueError`` naming the known ones otherwise."""
    world = WORLDS.get(name)
    if not isinstance(world, CourseWorld):
        raise ValueError(f"unknown course {name!r} (known: {', '.join(world_kinds('course'))})")
    return world

"""Simulated camera world: scenes, renderer, sensor, motion and the paper's rail experiment.

Pure numpy (plus OpenCV/SciPy/scikit-image's bundled photographs); importable without rclpy.

Public API::

    from ttimpact_ros import sim
    scene = sim.paper_scene(0.476)                      # Table 2 intensity (orange)
    cam = sim.PanoramicCamera()                         # 36 x 180, 350 mm, 2 deg acceptance
    img = cam.render(scene, sim.Pose2D(1500.0, -200.0)) # float32 radiance (36, 180)
    raw = sim.SensorModel().expose(img, sim.frame_rng(seed, k), t_s=t)  # uint16, 12-bit
    x = sim.to_linear(raw)                              # float32 in [0, 1] for the pipeline

    rec = sim.RailRecording.from_entry(sim.TABLE3[0], sim.BACKGROUNDS[-1])
    for f in rec.simulation():                          # streamed frame by frame
        f.index, f.t_s, f.raw
    rec.metadata()                                      # clip, crossing frame, still ranges

    world = sim.posts_world(seed=0); loop = sim.posts_trajectory()
    camera = sim.SimCamera(world)                       # closed loop: capture(pose, t, k)
    sim.perpendicular_tti(world, loop, t)               # ground truth L / v at LEFT

    hall = sim.hall_world(); run = sim.hall_trajectory(250.0)  # still, drive, still
    sim.perpendicular_tti(hall, run, t, side_deg=-90.0)  # L / v at RIGHT (inf while still)

Modules: :mod:`.textures`, :mod:`.scene` (primitives, lighting), :mod:`.world_table` (every
named world: ``WORLDS``), :mod:`.worlds` (ready-made worlds), :mod:`.courses` (the avoidance
benchmark's random courses), :mod:`.clearance` (distance to the nearest surface),
:mod:`.camera` (renderers), :mod:`.sensor`, :mod:`.motion`, :mod:`.simulation` (streaming),
:mod:`.experiment` (Tables 1-3, grids), :mod:`.render_bench`.
"""
from .camera import AnnularCamera, PanoramicCamera
from .experiment import (BACKGROUNDS, DATASET_FPS, TABLE3, TTI_VALUES, Background, GridEntry,
                         RailRecording, background_by_name, grid, paper_grid, quick_grid,
                         rail_velocity)
from .motion import Pose2D, RailProfile, StadiumLoop, StartStop, Trajectory, WaypointTrajectory
from .scene import AreaLight, Cylinder, Panel, Room, Scene
from .worlds import (corridor_trajectory, corridor_world, hall_trajectory, hall_world,
                     paper_scene, posts_trajectory, posts_world)
from .sensor import SensorModel, frame_rng, to_linear
from .simulation import SimCamera, SimFrame, Simulation, perpendicular_tti

__all__ = [
    "AnnularCamera", "AreaLight", "BACKGROUNDS", "Background", "Cylinder", "DATASET_FPS",
    "GridEntry", "Panel", "PanoramicCamera", "Pose2D", "RailProfile", "RailRecording", "Room",
    "Scene", "SensorModel", "SimCamera", "SimFrame", "Simulation", "StadiumLoop", "StartStop",
    "TABLE3", "TTI_VALUES", "Trajectory", "WaypointTrajectory", "background_by_name",
    "corridor_trajectory", "corridor_world", "frame_rng", "grid", "hall_trajectory",
    "hall_world", "paper_grid", "paper_scene", "perpendicular_tti", "posts_trajectory",
    "posts_world", "quick_grid", "rail_velocity", "to_linear",
]

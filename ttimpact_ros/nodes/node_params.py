"""The camera, replay and unwrap nodes' own parameters, in the form of the core schema (no rclpy
import). The processor's are :mod:`ttimpact_ros.processing.processor_schema`; all go through
:mod:`.param_bridge` into ROS parameter descriptors and through ``ttimpact params`` into the docs.
"""
from __future__ import annotations

from dataclasses import dataclass

from ttimpact_ros.io.topics import DEFAULT_FRAME_ID, ESTIMATE_TOPIC, IMU_TOPIC, ODOM_TOPIC
from ttimpact_ros.processing.avoidance import AvoidanceConfig
from ttimpact_ros.processing.local_planner import CONTROLLERS, PlannerConfig
from ttimpact_ros.processing.obstacle_memory import MemoryConfig
from ttimpact_ros.processing.processor_schema import NodeParam
from ttimpact_ros.processing.processor_schema import bool_param as _b
from ttimpact_ros.processing.processor_schema import choice_param as _c
from ttimpact_ros.processing.processor_schema import float_param as _f
from ttimpact_ros.processing.processor_schema import int_param as _i
from ttimpact_ros.processing.processor_schema import string_param as _s

CAMERA_PARAMS: tuple[NodeParam, ...] = (
    _s("device", "",
       "OpenCV/V4L2 device: index ('0') or path ('/dev/video0'); '' = the simulator",
       read_only=True),
    _s("frame_id", DEFAULT_FRAME_ID, "frame_id of the published images: a body-like frame at "
       "the lens (x along azimuth 0, y left, z up; REP-103), not an optical frame"),
    _f("rate_hz", 100.0, 0.1, 1000.0, "Hz", "frame rate (simulator and device request)",
       read_only=True),
    _i("width", 0, 0, 8192, "px", "device frame width request (0 = device default)",
       read_only=True),
    _i("height", 0, 0, 8192, "px", "device frame height request (0 = device default)",
       read_only=True),
    _i("bits", 12, 8, 16, "bit", "significant bits of the published mono16 data",
       read_only=True),
    _f("retry_period_s", 1.0, 0.05, 60.0, "s",
       "period between attempts to (re)open a lost or missing device"),
    _b("autostart", True,
       "configure and activate at start-up (false: wait for lifecycle transitions)",
       read_only=True),
    _c("sim_output", "panoramic", ("panoramic", "annular"),
       "simulator output: 36 x 180 panorama, or full-resolution annular sensor frames",
       read_only=True),
    _s("sim_spec", "posts",
       "simulator when device is '': 'posts' (a robot looping past textured posts) or a "
       "'sim:...' frame-source spec (e.g. 'sim:rail', the paper's rail run)",
       read_only=True),
    _c("sim_motion", "loop", ("loop", "cmd_vel"),
       "simulator 'posts': 'loop' drives the robot round its loop; 'cmd_vel' drives it as a "
       "unicycle from geometry_msgs/Twist on cmd_vel (linear.x, angular.z; it stops when "
       "no command is newer than cmd_vel_timeout_s)", read_only=True),
    _f("cmd_vel_timeout_s", 0.5, 0.01, 60.0, "s",
       "sim_motion 'cmd_vel': a command older than this stops the robot"),
    _f("sim_max_speed_m_s", 1.0, 0.0, 10.0, "m/s",
       "sim_motion 'cmd_vel': forward speed limit (commands are clipped to [0, this])"),
    _f("sim_max_yaw_rate_rad_s", 2.0, 0.0, 20.0, "rad/s",
       "sim_motion 'cmd_vel': yaw-rate limit (commands are clipped to +-this)"),
    _f("sim_robot_radius_m", 0.1, 0.0, 10.0, "m",
       "sim_motion 'cmd_vel': a step closer than this to a surface is a contact (the robot "
       "does not translate; counted in the diagnostics)"),
    _s("sim_odom_topic", "",
       "simulator 'posts': publish the robot's true motion as nav_msgs/Odometry on this topic "
       "(pose in the world frame 'sim_world', twist in the camera frame; '' = none)",
       read_only=True),
    _s("sim_imu_topic", IMU_TOPIC,
       "simulator 'posts': publish a simulated gyro on the robot as sensor_msgs/Imu on this "
       "topic, one sample per frame (angular velocity only; 0.5 deg/s yaw bias, 0.005 "
       "rad/s/sqrt(Hz) white noise: sim/imu.py; frame_id the camera's, the IMU aligned "
       "with it; '' = none)", read_only=True),
)



@dataclass(frozen=True)
class CameraSettings:
    """The camera node's parameters (:data:`CAMERA_PARAMS`, one field each, same names),
    typed; a new snapshot is taken at the frame boundary after a live change."""

    device: str
    frame_id: str
    rate_hz: float
    width: int
    height: int
    bits: int
    retry_period_s: float
    autostart: bool
    sim_output: str
    sim_spec: str
    sim_motion: str
    cmd_vel_timeout_s: float
    sim_max_speed_m_s: float
    sim_max_yaw_rate_rad_s: float
    sim_robot_radius_m: float
    sim_odom_topic: str
    sim_imu_topic: str


REPLAY_PARAMS: tuple[NodeParam, ...] = (
    _s("source", "", "frame source: binary recording, bag directory/file or video",
       read_only=True),
    _s("bag_topic", "", "image topic to read from a bag ('' = the only image topic)",
       read_only=True),
    _s("frame_id", "", "frame_id of the published images ('' = the source's, else "
       f"'{DEFAULT_FRAME_ID}')"),
    _c("pace", "rate", ("rate", "max", "lockstep"),
       "'rate': recorded rate x rate_factor; 'max': as fast as possible; 'lockstep': each "
       "frame after the processor's estimate for the previous one (as fast as it takes them)"),
    _f("rate_factor", 1.0, 1e-3, 1e3, "", "playback speed relative to the recording (pace "
       "'rate')"),
    _s("lockstep_topic", ESTIMATE_TOPIC, "estimate topic acknowledged in pace 'lockstep'",
       read_only=True),
    _f("lockstep_timeout_s", 1.0, 0.01, 60.0, "s",
       "pace 'lockstep': send the next frame anyway after this long without an estimate"),
    _b("loop", False, "start again at the end of the source"),
    _i("max_frames", 0, 0, 2**31 - 1, "", "stop after publishing this many frames, over all "
       "loops (0 = no limit)", read_only=True),
    _b("restamp", False,
       "stamp frames with the wall clock at publication instead of the recorded time"),
    _b("publish_clock", False, "publish /clock from the frame times (for use_sim_time)",
       read_only=True),
    _f("start_delay_s", 0.5, 0.0, 60.0, "s",
       "wait this long (and for a subscriber) before the first frame", read_only=True),
    _b("wait_for_subscriber", True, "do not publish before camera/image_raw has a subscriber",
       read_only=True),
    _b("shutdown_on_end", False, "exit (code 0) at the end of the source instead of idling",
       read_only=True),
)



@dataclass(frozen=True)
class ReplaySettings:
    """The replay node's parameters (:data:`REPLAY_PARAMS`, one field each, same names),
    typed; the node takes a new snapshot when a live change arrives, so a frame is published
    with one consistent set."""

    source: str
    bag_topic: str
    frame_id: str
    pace: str
    rate_factor: float
    lockstep_topic: str
    lockstep_timeout_s: float
    loop: bool
    max_frames: int
    restamp: bool
    publish_clock: bool
    start_delay_s: float
    wait_for_subscriber: bool
    shutdown_on_end: bool


UNWRAP_PARAMS: tuple[NodeParam, ...] = (
    _s("lens_file", "", "lens calibration YAML of the annular frames ('' = config/lens.yaml); "
       "give the processor's lens_file the same", read_only=True),
    _i("mono16_bits", 12, 8, 16, "bit",
       "significant bits of mono16 input (12: data in 0..4095, as the camera's 'bits'); data "
       "beyond them are counted as clipped"),
    _i("opencv_threads", 1, 0, 64, "",
       "OpenCV threads of this process (0 = OpenCV's default, one per core): on shared cores "
       "worker threads made the unwrap slower, not faster", read_only=True),
)


#: ``scan_node``: estimates + odometry -> LaserScan (:mod:`ttimpact_ros.processing.ranges`;
#: every ScanConfig field is a parameter of the same name).
SCAN_PARAMS: tuple[NodeParam, ...] = (
    _s("odom_topic", ODOM_TOPIC, "nav_msgs/Odometry input giving the forward speed ('' = "
       "none: every range NaN)", read_only=True),
    _s("frame_id", "", "frame_id of the scan ('' = the estimates' frame_id, the camera's)"),
    _c("convention", "rep103", ("rep103", "mavros"),
       "'rep103': beams counter-clockwise, +inf = nothing within range (REP-103/117: Nav2); "
       "'mavros': beams clockwise (FRD) and +inf as range_max + 1 cm, for MAVROS's "
       "obstacle_distance plugin -> PX4 OBSTACLE_DISTANCE (docs/integration.md)",
       read_only=True),
    _f("angle_increment_deg", 22.5, 0.1, 180.0, "deg",
       "beam spacing of the regular scan grid over the full circle (must divide 360; 22.5 = "
       "the default ring)"),
    _f("max_odom_age_s", 0.5, 0.001, 60.0, "s",
       "odometry farther than this from the image stamp gives NaN ranges"),
    _f("min_speed_m_s", 0.05, 1e-4, 100.0, "m/s",
       "forward speed below which every range is NaN (no translational flow)"),
    _f("range_max_m", 2.5, 0.01, 600.0, "m",
       "range_max of every scan, whatever the speed (consumers key a sensor by it): a range "
       "speed x seconds beyond it is +inf; choose <= cruise speed x max_tti_s"),
    _f("max_tti_s", 10.0, 0.01, 1e4, "s",
       "the processor's calibrated range (min(calibration.max_tti_s, the file's tti_range)): "
       "a longer or +inf estimate is +inf while speed x this >= range_max_m, else NaN"),
    _f("min_tti_s", 0.0, 0.0, 1e4, "s",
       "shorter estimates are -inf, too close to measure (0: none; range_min is 0)"),
    _f("max_sideslip_deg", 10.0, 0.0, 90.0, "deg",
       "lateral motion turning the direction of travel by more than this gives NaN ranges"),
    _f("max_rotation_flow_ratio", 0.5, 0.0, 1e6, "",
       "a beam whose rotational / translational flow ratio |yaw rate| tau / |sin(azimuth)| "
       "exceeds this is NaN"),
    _f("max_elevation_deg", 30.0, 0.0, 90.0, "deg",
       "receptive fields farther than this from the horizon are left out of the scan"),
    _f("min_confidence", 0.0, 0.0, 1.0, "", "estimates with lower confidence give NaN"),
    _f("camera_yaw_deg", 0.0, -180.0, 180.0, "deg",
       "the camera's mounting yaw in the odometry's body frame (0: azimuth 0 = body +x)"),
    _f("diagnostics_period_s", 1.0, 0.1, 60.0, "s", "period of /diagnostics", read_only=True),
)


def _avoid(name: str, low: float, high: float, unit: str, description: str) -> NodeParam:
    """An avoidance_node parameter whose default is :class:`AvoidanceConfig`'s."""
    return _f(name, getattr(AvoidanceConfig(), name), low, high, unit, description)


def _plan(name: str, low: float, high: float, unit: str, description: str) -> NodeParam:
    """An avoidance_node ``planner_*`` parameter whose default is :class:`PlannerConfig`'s."""
    return _f(f"planner_{name}", getattr(PlannerConfig(), name), low, high, unit, description)


def _mem(name: str, low: float, high: float, unit: str, description: str) -> NodeParam:
    """An avoidance_node ``memory_*`` parameter whose default is :class:`MemoryConfig`'s."""
    return _f(f"memory_{name}", getattr(MemoryConfig(), name), low, high, unit, description)


#: ``avoidance_node``: estimates -> cmd_vel (:mod:`ttimpact_ros.processing.avoidance`; every
#: AvoidanceConfig field is a parameter of the same name and default).
AVOIDANCE_PARAMS: tuple[NodeParam, ...] = (
    _avoid("cruise_speed_m_s", 0.0, 10.0, "m/s", "forward speed while all is CLEAR"),
    _avoid("monitor_speed_factor", 0.0, 1.0, "", "speed factor on MONITOR"),
    _avoid("warning_speed_factor", 0.0, 1.0, "",
           "speed factor on WARNING (<= monitor_speed_factor)"),
    _avoid("turn_rate_rad_s", 0.0, 20.0, "rad/s",
           "yaw rate on WARNING, away from the side with the shortest time"),
    _avoid("alert_turn_rate_rad_s", 0.0, 20.0, "rad/s",
           "yaw rate of the in-place turn on ALERT (0: stand still)"),
    _avoid("unknown_speed_factor", 0.0, 1.0, "",
           "speed factor when no considered field has a known level"),
    _avoid("turn_hysteresis_s", 0.0, 100.0, "s",
           "keep the previous turn direction unless the sides' shortest times differ by more"),
    _avoid("turn_commit_s", 0.0, 100.0, "s",
           "a turn commanded within this keeps its direction unless the side it turns towards "
           "holds a WARNING or ALERT nearer than anything on the other side (0: off)"),
    _avoid("stale_timeout_s", 0.001, 60.0, "s",
           "no estimates received for longer than this -> zero command (fail safe)"),
    _avoid("field_of_regard_deg", 0.0, 180.0, "deg",
           "receptive fields with |azimuth| <= this are considered"),
    _avoid("min_confidence", 0.0, 1.0, "", "estimates with lower confidence are ignored"),
    _f("rate_hz", 20.0, 0.5, 1000.0, "Hz", "cmd_vel publication rate", read_only=True),
    _c("controller", "reactive", CONTROLLERS,
       "reactive: the rules on each estimate set's levels; planner: steer around the "
       "obstacle memory's points (ranges speed x seconds moved by odometry; needs "
       "odom_topic)", read_only=True),
    _plan("body_radius_m", 0.0, 10.0, "m", "planner: the robot's radius"),
    _plan("margin_m", 0.0, 10.0, "m", "planner: clearance kept beyond the body"),
    _plan("horizon_m", 0.01, 100.0, "m", "planner: free distances are capped here"),
    _plan("clear_distance_m", 0.0, 100.0, "m",
          "planner: a heading whose corridor is free this far is acceptable (<= horizon)"),
    _plan("slow_distance_m", 0.0, 100.0, "m", "planner: full speed with this much room ahead"),
    _plan("stop_distance_m", 0.0, 100.0, "m",
          "planner: less room ahead -> stop and turn in place (< slow_distance_m)"),
    _plan("min_speed_factor", 0.0, 1.0, "",
          "planner: the slowest forward speed while not stopped, x cruise (a robot standing "
          "still measures no flow)"),
    _plan("min_weight", 1e-3, 1e4, "",
          "planner: summed point weight that blocks a corridor (a flicker is one point)"),
    _plan("heading_gain", 0.0, 100.0, "1/s", "planner: yaw rate per radian of heading error"),
    _plan("max_turn_rate_rad_s", 0.0, 20.0, "rad/s", "planner: the largest yaw rate"),
    _plan("turn_cost", 0.0, 100.0, "1/rad",
          "planner: cost per radian of change from the last heading (no dithering)"),
    _mem("decay_s", 0.01, 600.0, "s", "planner: a remembered point weighs exp(-age / this)"),
    _mem("max_age_s", 0.01, 600.0, "s", "planner: remembered points are forgotten after this"),
    _mem("max_range_m", 0.01, 100.0, "m", "planner: farther points are not remembered"),
    _f("memory_speed_lag_s", 0.225, 0.0, 10.0, "s",
       "planner: how late the estimates follow the speed (the processor's interp_tau_s plus "
       "half its interp_gap_frames): ranges are taken only while the odometry's speed and "
       "its low-pass over this agree within 15 %"),
    _b("enable_stamped_cmd_vel", False,
       "publish geometry_msgs/TwistStamped instead of Twist on cmd_vel (Jazzy's "
       "diff_drive_controller takes only TwistStamped; Nav2's parameter of the same name)",
       read_only=True),
    _s("cmd_vel_frame_id", "base_link",
       "enable_stamped_cmd_vel: header.frame_id of the commands, the base frame the twist is "
       "in (REP-105)"),
    _s("odom_topic", "", "nav_msgs/Odometry input ('' = none): its speed is reported in "
       "the diagnostics; with require_odometry, stale odometry stops the robot; the "
       "planner moves its memory by it",
       read_only=True),
    _b("require_odometry", False,
       "fail safe also when odometry is older than max_odom_age_s (needs odom_topic)"),
    _f("max_odom_age_s", 0.5, 0.001, 60.0, "s",
       "odometry received longer ago than this is stale"),
    _f("stall_timeout_s", 1.0, 0.0, 60.0, "s",
       "commanded forward (>= 0.05 m/s) while the odometry's speed stays under 0.02 m/s this "
       "long -> blocked: turn in place for stall_turn_s instead of pushing on (a stopped "
       "camera sees nothing approaching); needs odom_topic; 0 = off"),
    _f("stall_turn_s", 1.5, 0.0, 60.0, "s",
       "how long a blocked robot turns in place (at alert_turn_rate_rad_s) before driving on"),
    _f("diagnostics_period_s", 1.0, 0.1, 60.0, "s",
       "period of /diagnostics (also published at once on every state change)",
       read_only=True),
)

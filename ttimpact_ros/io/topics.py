"""The topic names and the default frame of the ttimpact interface: one definition for the
nodes (relative names, so a node's namespace applies), offline bags and the conversion tools
(absolute names, as a bag recorded from a node in the root namespace holds them)."""
from __future__ import annotations

#: Images in: the camera driver's or the replay node's output, the processor's input.
IMAGE_TOPIC = "camera/image_raw"
#: The 36 x 180 working image (32FC1 in [0, 1]) that ``unwrap_node`` makes of ``image_raw``
#: in the camera's process, input header copied; a processor in another process subscribes
#: to it by remapping (``-r camera/image_raw:=camera/image_panorama``).
PANORAMA_TOPIC = "camera/image_panorama"
#: Per-receptive-field estimates (``ttimpact_msgs/TimeToImpactArray``).
ESTIMATE_TOPIC = "tti/estimate"
#: The LPTC map (``sensor_msgs/Image`` 32FC1).
LPTC_TOPIC = "tti/lptc"
#: Prefix of the per-stage debug images (``tti/stages/<stage>``).
STAGES_TOPIC = "tti/stages"
#: ``diagnostic_msgs/DiagnosticArray`` (absolute by ROS convention).
DIAGNOSTICS_TOPIC = "/diagnostics"
#: ``sensor_msgs/LaserScan`` from the estimates and odometry (``scan_node``; one beam per
#: ring direction, REP-117 values): the input of Nav2's collision_monitor / costmaps.
SCAN_TOPIC = "tti/scan"
#: ``nav_msgs/Odometry`` in (``scan_node``, ``avoidance_node``; their ``odom_topic``
#: parameter): absolute, Nav2's default ``odom_topic``.
ODOM_TOPIC = "/odom"
#: ``sensor_msgs/Imu`` in (``processor_node``'s ``imu_topic``, rotation compensation) and out
#: of the simulator (``camera_node``'s ``sim_imu_topic``): absolute, the imu_tools default.
IMU_TOPIC = "/imu/data"
#: ``geometry_msgs/Twist`` (or ``TwistStamped``, ``enable_stamped_cmd_vel``) out of
#: ``avoidance_node``, into the base (or the simulated robot
#: of ``camera_node`` with ``sim_motion: cmd_vel``); relative, as Nav2's controller_server.
CMD_VEL_TOPIC = "cmd_vel"

#: The default ``header.frame_id`` of everything the package publishes or writes: images,
#: estimates and scans. A body-like frame at the lens's centre (REP-103): x along azimuth 0
#: (the heading), y along azimuth +90 deg (left), z up (elevation +90 deg). Not an
#: ``_optical`` frame: a panorama's pixels are azimuth and elevation about z, which this frame
#: describes directly, and a LaserScan's angles are about its z from its x. On a robot it is
#: a child of ``base_link`` (REP-105), by a static transform (docs/ros.md, Frames).
DEFAULT_FRAME_ID = "ttimpact_camera"


def absolute(topic: str) -> str:
    """``topic`` resolved in the root namespace (``tti/estimate`` -> ``/tti/estimate``)."""
    return topic if topic.startswith("/") else "/" + topic

# Example: Nav2's collision_monitor (Jazzy) consuming ttimpact's /tti/scan (docs/integration.md).
#
#   camera -> processor_node -> tti/estimate -> scan_node (+ /odom) -> /tti/scan
#   controller -> cmd_vel_smoothed -> collision_monitor -> cmd_vel -> base
#
# Not generated, not loaded by anything in this package: copy it into your Nav2 parameters
# and adapt frames, topics and zones to your robot. Parameter names are Jazzy's
# (https://docs.nav2.org/configuration/packages/collision_monitor/configuring-collision-monitor-node.html;
# polygon points are a string "[[x, y], ...]" since Jazzy).
#
# What the scan holds (scan_node, convention rep103): one beam per receptive field of the
# ring, every 22.5 deg, in the camera's frame (frame_id of the estimates, "ttimpact_camera"
# by default: x along azimuth 0, y left, z up); range = forward speed x time to impact;
# range_min 0 and range_max = scan_node's range_max_m (2.5 m) in every scan. collision_monitor
# keeps the beams with range_min <= r <= range_max (nav2_collision_monitor/src/scan.cpp), so
# +inf (nothing within range_max) and NaN (unknown) add no points: keep the zones within
# range_max of the camera.
# It needs TF base_footprint -> ttimpact_camera (a static transform; the camera's mounting):
#   ros2 run tf2_ros static_transform_publisher --x 0.10 --z 0.35 \
#       --frame-id base_footprint --child-frame-id ttimpact_camera
#
# A monocular motion sensor cannot range while the robot stands: below scan_node's
# min_speed_m_s every beam is NaN, so a robot stopped by a "stop" zone sees the zone empty
# and moves again (stop-and-go, one step per detection). The "approach" model (time before
# collision from the robot's own speed) suits these data best: it slows before it stops. To
# remember obstacles while the robot stands, use a costmap (config/nav2_local_costmap.yaml).
collision_monitor:
  ros__parameters:
    base_frame_id: "base_footprint"
    odom_frame_id: "odom"
    cmd_vel_in_topic: "cmd_vel_smoothed"
    cmd_vel_out_topic: "cmd_vel"
    state_topic: "collision_monitor_state"
    transform_tolerance: 0.2
    # /tti/scan comes once per camera frame (100 Hz in the demo) and stops when the processor
    # stops (stale input): a timed-out source is what collision_monitor sees then.
    source_timeout: 0.5
    base_shift_correction: True
    stop_pub_timeout: 2.0
    polygons: ["FootprintApproach", "PolygonSlow"]
    FootprintApproach:
      type: "circle"
      radius: 0.25                 # the robot's footprint
      action_type: "approach"
      time_before_collision: 2.0   # s: keep the robot this far in time from the points
      simulation_time_step: 0.1
      min_points: 1                # one beam is one receptive field: a single reading counts
      visualize: True
      polygon_pub_topic: "polygon_approach"
      enabled: True
    PolygonSlow:
      type: "polygon"
      points: "[[0.8, 0.5], [0.8, -0.5], [-0.2, -0.5], [-0.2, 0.5]]"
      action_type: "slowdown"
      slowdown_ratio: 0.5
      min_points: 1
      visualize: True
      polygon_pub_topic: "polygon_slowdown"
      enabled: True
    observation_sources: ["tti_scan"]
    tti_scan:
      type: "scan"
      topic: "/tti/scan"
      enabled: True

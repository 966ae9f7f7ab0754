# Example: a rolling local costmap (Nav2 Jazzy) whose obstacle layer is fed from ttimpact's
# /tti/scan, to remember obstacles the robot has passed or stopped before (docs/integration.md,
# "Nav2: a costmap"). Not generated, not loaded by anything in this package: merge it into
# your Nav2 parameters and adapt frames, sizes and heights to your robot.
#
#   camera -> processor_node -> tti/estimate -> scan_node (+ /odom) -> /tti/scan
#     -> local_costmap (ObstacleLayer "tti_obstacle_layer") -> controller_server
#
# It needs TF odom -> base_link (the robot's odometry) and base_link -> ttimpact_camera (a
# static transform; the camera's mounting, x along azimuth 0, z up):
#   ros2 run tf2_ros static_transform_publisher --x 0.10 --z 0.35 \
#       --frame-id base_link --child-frame-id ttimpact_camera
#
# How Nav2 reads the scan (nav2_costmap_2d/plugins/obstacle_layer.cpp, laser_geometry):
# - a beam gives a point only when range_min <= r < range_max; NaN and -inf give none;
# - inf_is_valid: true rewrites +inf as range_max - 0.0001 m first, so a +inf beam becomes a
#   point at range_max; that point clears the cells along its ray (clearing, up to
#   raytrace_max_range) and is marked as an obstacle when it lies within obstacle_max_range.
#   With obstacle_max_range >= range_max every "nothing within range" beam would be a false
#   obstacle at range_max, a ring around the robot. Hence obstacle_max_range a little below
#   scan_node's range_max_m (2.5 m) and raytrace_max_range = range_max_m.
# - inf_is_valid: false would leave +inf beams out: nothing would clear an obstacle the
#   robot has driven past, until it leaves the rolling window.
# While the robot stands (slower than scan_node's min_speed_m_s) every beam is NaN: nothing is
# marked or cleared, and the costmap keeps what it saw while moving. That is the memory.
local_costmap:
  local_costmap:
    ros__parameters:
      update_frequency: 5.0
      publish_frequency: 2.0
      global_frame: odom
      robot_base_frame: base_link
      rolling_window: true
      width: 6                     # m: at least 2 x range_max_m, the camera at the centre
      height: 6
      resolution: 0.05
      robot_radius: 0.15
      track_unknown_space: false
      plugins: ["tti_obstacle_layer", "inflation_layer"]
      tti_obstacle_layer:
        plugin: "nav2_costmap_2d::ObstacleLayer"
        enabled: True
        footprint_clearing_enabled: True
        min_obstacle_height: 0.0
        max_obstacle_height: 2.0   # m, in odom: above the camera's height (the scan's plane)
        combination_method: 1
        observation_sources: tti_scan
        tti_scan:
          topic: /tti/scan
          data_type: "LaserScan"
          marking: True
          clearing: True           # raytrace: beams clear the cells they pass
          inf_is_valid: True       # +inf clears to range_max ...
          obstacle_max_range: 2.4  # ... and is not marked: below range_max_m (2.5 m)
          obstacle_min_range: 0.0
          raytrace_max_range: 2.5  # = range_max_m: a +inf beam clears its whole length
          raytrace_min_range: 0.0
          min_obstacle_height: 0.0 # the source's own height band (its defaults, 0 and 0,
          max_obstacle_height: 2.0 # would drop a scan taken above the floor)
          observation_persistence: 0.2   # s: every scan of one update period is used
          expected_update_rate: 0.5      # s: no scan for longer -> the costmap is not current
      inflation_layer:
        plugin: "nav2_costmap_2d::InflationLayer"
        cost_scaling_factor: 3.0
        inflation_radius: 0.35
      always_send_full_costmap: True

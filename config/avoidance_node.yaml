# Parameters of avoidance_node at their defaults. GENERATED from ttimpact_ros/nodes/node_params.py
# by `ttimpact params --write-config`; do not edit by hand.
# Use: avoidance_node --ros-args --params-file config/avoidance_node.yaml
avoidance_node:
  ros__parameters:
    # forward speed while all is CLEAR; [0, 10] m/s
    cruise_speed_m_s: 0.25
    # speed factor on MONITOR; [0, 1]
    monitor_speed_factor: 0.5
    # speed factor on WARNING (<= monitor_speed_factor); [0, 1]
    warning_speed_factor: 0.3
    # yaw rate on WARNING, away from the side with the shortest time; [0, 20] rad/s
    turn_rate_rad_s: 1.0
    # yaw rate of the in-place turn on ALERT (0: stand still); [0, 20] rad/s
    alert_turn_rate_rad_s: 1.0
    # speed factor when no considered field has a known level; [0, 1]
    unknown_speed_factor: 1.0
    # keep the previous turn direction unless the sides' shortest times differ by more; [0, 100] s
    turn_hysteresis_s: 0.0
    # a turn commanded within this keeps its direction unless the side it turns towards holds a WARNING or ALERT nearer than anything on the other side (0: off); [0, 100] s
    turn_commit_s: 0.0
    # no estimates received for longer than this -> zero command (fail safe); [0.001, 60] s
    stale_timeout_s: 0.3
    # receptive fields with |azimuth| <= this are considered; [0, 180] deg
    field_of_regard_deg: 112.5
    # estimates with lower confidence are ignored; [0, 1]
    min_confidence: 0.0
    # cmd_vel publication rate; [0.5, 1000] Hz (read-only)
    rate_hz: 20.0
    # reactive: the rules on each estimate set's levels; planner: steer around the obstacle memory's points (ranges speed x seconds moved by odometry; needs odom_topic); one of reactive, planner (read-only)
    controller: "reactive"
    # planner: the robot's radius; [0, 10] m
    planner_body_radius_m: 0.15
    # planner: clearance kept beyond the body; [0, 10] m
    planner_margin_m: 0.1
    # planner: free distances are capped here; [0.01, 100] m
    planner_horizon_m: 1.5
    # planner: a heading whose corridor is free this far is acceptable (<= horizon); [0, 100] m
    planner_clear_distance_m: 0.9
    # planner: full speed with this much room ahead; [0, 100] m
    planner_slow_distance_m: 0.7
    # planner: less room ahead -> stop and turn in place (< slow_distance_m); [0, 100] m
    planner_stop_distance_m: 0.25
    # planner: the slowest forward speed while not stopped, x cruise (a robot standing still measures no flow); [0, 1]
    planner_min_speed_factor: 0.3
    # planner: summed point weight that blocks a corridor (a flicker is one point); [0.001, 10000]
    planner_min_weight: 3.0
    # planner: yaw rate per radian of heading error; [0, 100] 1/s
    planner_heading_gain: 2.0
    # planner: the largest yaw rate; [0, 20] rad/s
    planner_max_turn_rate_rad_s: 1.0
    # planner: cost per radian of change from the last heading (no dithering); [0, 100] 1/rad
    planner_turn_cost: 0.3
    # planner: a remembered point weighs exp(-age / this); [0.01, 600] s
    memory_decay_s: 2.0
    # planner: remembered points are forgotten after this; [0.01, 600] s
    memory_max_age_s: 4.0
    # planner: farther points are not remembered; [0.01, 100] m
    memory_max_range_m: 2.0
    # planner: how late the estimates follow the speed (the processor's interp_tau_s plus half its interp_gap_frames): ranges are taken only while the odometry's speed and its low-pass over this agree within 15 %; [0, 10] s
    memory_speed_lag_s: 0.225
    # publish geometry_msgs/TwistStamped instead of Twist on cmd_vel (Jazzy's diff_drive_controller takes only TwistStamped; Nav2's parameter of the same name); bool (read-only)
    enable_stamped_cmd_vel: false
    # enable_stamped_cmd_vel: header.frame_id of the commands, the base frame the twist is in (REP-105); string
    cmd_vel_frame_id: "base_link"
    # nav_msgs/Odometry input ('' = none): its speed is reported in the diagnostics; with require_odometry, stale odometry stops the robot; the planner moves its memory by it; string (read-only)
    odom_topic: ""
    # fail safe also when odometry is older than max_odom_age_s (needs odom_topic); bool
    require_odometry: false
    # odometry received longer ago than this is stale; [0.001, 60] s
    max_odom_age_s: 0.5
    # commanded forward (>= 0.05 m/s) while the odometry's speed stays under 0.02 m/s this long -> blocked: turn in place for stall_turn_s instead of pushing on (a stopped camera sees nothing approaching); needs odom_topic; 0 = off; [0, 60] s
    stall_timeout_s: 1.0
    # how long a blocked robot turns in place (at alert_turn_rate_rad_s) before driving on; [0, 60] s
    stall_turn_s: 1.5
    # period of /diagnostics (also published at once on every state change); [0.1, 60] s (read-only)
    diagnostics_period_s: 1.0

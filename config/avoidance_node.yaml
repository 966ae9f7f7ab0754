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
    # no estimates received for longer than this -> zero command (fail safe); [0.001, 60] s
    stale_timeout_s: 0.3
    # receptive fields with |azimuth| <= this are considered; [0, 180] deg
    field_of_regard_deg: 112.5
    # estimates with lower confidence are ignored; [0, 1]
    min_confidence: 0.0
    # cmd_vel publication rate; [0.5, 1000] Hz (read-only)
    rate_hz: 20.0
    # publish geometry_msgs/TwistStamped instead of Twist on cmd_vel (Jazzy's diff_drive_controller takes only TwistStamped; Nav2's parameter of the same name); bool (read-only)
    enable_stamped_cmd_vel: false
    # enable_stamped_cmd_vel: header.frame_id of the commands, the base frame the twist is in (REP-105); string
    cmd_vel_frame_id: "base_link"
    # nav_msgs/Odometry input ('' = none): its speed is reported in the diagnostics; with require_odometry, stale odometry stops the robot; string (read-only)
    odom_topic: ""
    # fail safe also when odometry is older than max_odom_age_s (needs odom_topic); bool
    require_odometry: false
    # odometry received longer ago than this is stale; [0.001, 60] s
    max_odom_age_s: 0.5
    # period of /diagnostics (also published at once on every state change); [0.1, 60] s (read-only)
    diagnostics_period_s: 1.0

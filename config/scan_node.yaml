# Parameters of scan_node at their defaults. GENERATED from ttimpact_ros/nodes/node_params.py
# by `ttimpact params --write-config`; do not edit by hand.
# Use: scan_node --ros-args --params-file config/scan_node.yaml
scan_node:
  ros__parameters:
    # nav_msgs/Odometry input giving the forward speed ('' = none: every range NaN); string (read-only)
    odom_topic: "/odom"
    # frame_id of the scan ('' = the estimates' frame_id, the camera's); string
    frame_id: ""
    # 'rep103': beams counter-clockwise, +inf = nothing within range (REP-103/117: Nav2); 'mavros': beams clockwise (FRD) and +inf as range_max + 1 cm, for MAVROS's obstacle_distance plugin -> PX4 OBSTACLE_DISTANCE (docs/integration.md); one of rep103, mavros (read-only)
    convention: "rep103"
    # beam spacing of the regular scan grid over the full circle (must divide 360; 22.5 = the default ring); [0.1, 180] deg
    angle_increment_deg: 22.5
    # odometry farther than this from the image stamp gives NaN ranges; [0.001, 60] s
    max_odom_age_s: 0.5
    # forward speed below which every range is NaN (no translational flow); [0.0001, 100] m/s
    min_speed_m_s: 0.05
    # range_max of every scan, whatever the speed (consumers key a sensor by it): a range speed x seconds beyond it is +inf; choose <= cruise speed x max_tti_s; [0.01, 600] m
    range_max_m: 2.5
    # the processor's calibrated range (min(calibration.max_tti_s, the file's tti_range)): a longer or +inf estimate is +inf while speed x this >= range_max_m, else NaN; [0.01, 10000] s
    max_tti_s: 10.0
    # shorter estimates are -inf, too close to measure (0: none; range_min is 0); [0, 10000] s
    min_tti_s: 0.0
    # lateral motion turning the direction of travel by more than this gives NaN ranges; [0, 90] deg
    max_sideslip_deg: 10.0
    # a beam whose rotational / translational flow ratio |yaw rate| tau / |sin(azimuth)| exceeds this is NaN; [0, 1e+06]
    max_rotation_flow_ratio: 0.5
    # receptive fields farther than this from the horizon are left out of the scan; [0, 90] deg
    max_elevation_deg: 30.0
    # estimates with lower confidence give NaN; [0, 1]
    min_confidence: 0.0
    # the camera's mounting yaw in the odometry's body frame (0: azimuth 0 = body +x); [-180, 180] deg
    camera_yaw_deg: 0.0
    # period of /diagnostics; [0.1, 60] s (read-only)
    diagnostics_period_s: 1.0

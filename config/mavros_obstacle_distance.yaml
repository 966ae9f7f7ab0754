# Example: ttimpact -> MAVROS obstacle_distance plugin -> PX4 OBSTACLE_DISTANCE -> PX4's
# collision prevention (multicopter Position mode; docs/integration.md, "PX4"). Not generated,
# not loaded by this package.
#
#   processor_node -> tti/estimate -> scan_node (convention mavros) -> /mavros/obstacle/send
#   mavros (plugin "obstacle_distance", topic ~/send of its "obstacle" sub-node)
#     -> MAVLink OBSTACLE_DISTANCE -> PX4 CollisionPrevention (on when CP_DIST > 0)
#
# Run the scan node in MAVROS's layout, with the scan remapped to the plugin's topic and
# odometry from MAVROS's local position (scan_node takes twist.linear.x as the forward speed:
# check that your MAVROS publishes that twist in the body frame, child_frame_id):
#   scan_node --ros-args --params-file config/mavros_obstacle_distance.yaml \
#       -r tti/scan:=/mavros/obstacle/send
#
# What MAVROS does with a LaserScan (mavros_extras/src/plugins/obstacle_distance.cpp):
#   distances[i] = uint16(ranges[i] * 100) cm for the first ranges.size() <= 72 elements,
#   the rest UINT16_MAX; NaN, negative and >= UINT16_MAX cm (+inf too) -> UINT16_MAX
#   (unknown); increment_f = angle_increment in degrees; angle_offset = angle_min in degrees;
#   min/max_distance = range_min/range_max in cm; frame = mav_frame below.
# What PX4 does with it (src/lib/collision_prevention/CollisionPrevention.cpp): its bin at a
#   degrees clockwise from the front takes element ceil(wrap_360(a - angle_offset) /
#   increment); a reading >= max_distance is "no obstacle", UINT16_MAX "unknown".
# scan_node's convention "mavros" fits that: 16 beams clockwise, angle_offset -168.75 (half a
# beam past the rear) and the rear beam repeated as element 16, so that every PX4 bin reads
# the nearest beam; nothing-within-range as max_distance + 1 (not UINT16_MAX).
#
# Read this before flying:
# - Collision prevention is on only for CP_DIST > 0 (the default, -1, is off; 0 is off too).
# - With no bin holding data PX4 zeroes the setpoint ("No obstacle data, not moving...")
#   whatever CP_GO_NO_DATA says. This sensor holds no data while the vehicle is slower than
#   min_speed_m_s (no flow, no range: every element UINT16_MAX), and a bin not refreshed for
#   0.5 s is unknown again. With this scan as PX4's only source, a hovering vehicle can
#   therefore never start, and one that slows below min_speed_m_s stops and cannot start
#   again. Give PX4 a second source that holds data at a hover (a DISTANCE_SENSOR
#   rangefinder, not up- or down-facing: best one looking forward, where this sensor never has
#   data), or keep CP_DIST <= 0 and avoid obstacles in your own offboard controller
#   (docs/integration.md lists the choices).
# - CP_GO_NO_DATA 1 only allows motion into bins that never held data: a bin this scan has
#   filled once and that is unknown now blocks motion towards it whatever CP_GO_NO_DATA.
# - PX4 identifies a sensor by max_distance: keep range_max_m constant (it is a parameter,
#   not the speed times the calibrated time). PX4 also caps the speed towards every bin with
#   data, "no obstacle" bins included, so that the vehicle can stop within max_distance -
#   CP_DIST: range_max_m is the horizon the vehicle flies by.
scan_node:
  ros__parameters:
    convention: "mavros"
    frame_id: "ttimpact_camera_frd"        # MAVROS ignores it; the name says: clockwise (FRD)
    odom_topic: "/mavros/local_position/odom"
    max_odom_age_s: 0.5
    min_speed_m_s: 0.2                     # m/s: below it every bin is unknown
    max_tti_s: 10.0                        # the processor's calibrated range
    range_max_m: 4.0                       # max_distance 400 cm; a clear bin needs >= 0.4 m/s

/mavros/**/obstacle:
  ros__parameters:
    mav_frame: "BODY_FRD"                  # vehicle-front aligned (the plugin's default: GLOBAL)

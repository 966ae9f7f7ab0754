cmake_minimum_required(VERSION 3.8)
project(ttimpact_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)

# The same .msg files are registered in the rosbags typestore for offline bags
# (ttimpact_ros.io.typestore): keep them the single definition.
rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TimeToImpact.msg"
  "msg/TimeToImpactArray.msg"
  DEPENDENCIES std_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

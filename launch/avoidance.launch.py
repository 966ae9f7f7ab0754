"""Processor + ``scan_node`` + ``avoidance_node``, for a robot whose own camera driver
publishes the images: the included ``processor.launch.py`` reads ``image_topic`` and
publishes ``tti/estimate``; ``scan_node`` turns the estimates and odometry into the
LaserScan ``tti/scan`` (Nav2, MAVROS -> PX4); ``avoidance_node`` drives ``cmd_vel`` from the
estimates (an example controller, fail safe).

    ros2 launch ttimpact_ros avoidance.launch.py image_topic:=/camera/image_raw
    ros2 launch ttimpact_ros avoidance.launch.py namespace:=robot1 \\
        scan_params_file:=/path/to/my_scan.yaml

Each parameter file reaches its node in any namespace. Arguments: docs/launch.md.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription, OpaqueFunction
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution, ThisLaunchFileDir
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

from ttimpact_ros.nodes.launch_params import params_file_for_any_namespace


def _consumers(context):
    namespace = LaunchConfiguration("namespace").perform(context)
    scan = params_file_for_any_namespace(LaunchConfiguration("scan_params_file").perform(context))
    avoidance = params_file_for_any_namespace(
        LaunchConfiguration("avoidance_params_file").perform(context))
    return [
        Node(package="ttimpact_ros", executable="scan_node", namespace=namespace,
             parameters=[scan], output="screen"),
        Node(package="ttimpact_ros", executable="avoidance_node", namespace=namespace,
             parameters=[avoidance], output="screen"),
    ]


def _config(name):
    return PathJoinSubstitution([FindPackageShare("ttimpact_ros"), "config", name])


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument(
            "scan_params_file", default_value=_config("scan_node.yaml"),
            description="parameter file of scan_node (default: its defaults; odometry on "
                        "/odom, REP-103 beams for Nav2)"),
        DeclareLaunchArgument(
            "avoidance_params_file", default_value=_config("avoidance_node.yaml"),
            description="parameter file of avoidance_node (default: its defaults)"),
        IncludeLaunchDescription(PythonLaunchDescriptionSource(
            PathJoinSubstitution([ThisLaunchFileDir(), "processor.launch.py"]))),
        OpaqueFunction(function=_consumers),
    ])

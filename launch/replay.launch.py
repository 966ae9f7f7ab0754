"""Replay + processor: ``replay_node`` plays a recording, bag or video on
``camera/image_raw``; ``processor_node`` turns it into ``tti/estimate``.

    ros2 launch ttimpact_ros replay.launch.py source:=/path/to/bag_directory
    ros2 launch ttimpact_ros replay.launch.py source:=run.mcap namespace:=robot1 \\
        params_file:=/path/to/my_params.yaml

``params_file`` may hold ``replay_node:`` (pace, loop, bag_topic, ...) and
``processor_node:`` sections; it reaches the nodes in any namespace. Arguments:
docs/launch.md.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

from ttimpact_ros.nodes.launch_params import params_file_for_any_namespace


def _nodes(context):
    namespace = LaunchConfiguration("namespace").perform(context)
    params = params_file_for_any_namespace(LaunchConfiguration("params_file").perform(context))
    source = LaunchConfiguration("source").perform(context)
    return [
        Node(package="ttimpact_ros", executable="replay_node", namespace=namespace,
             parameters=[params, {"source": ParameterValue(source, value_type=str)}],
             output="screen"),
        Node(package="ttimpact_ros", executable="processor_node", namespace=namespace,
             parameters=[params], output="screen"),
    ]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument(
            "source",
            description="what to play (required): a bag directory or file (.db3, .mcap), a "
                        "binary recording or a video"),
        DeclareLaunchArgument(
            "namespace", default_value="",
            description="namespace of both nodes and their relative topics ('' = none)"),
        DeclareLaunchArgument(
            "params_file",
            default_value=PathJoinSubstitution(
                [FindPackageShare("ttimpact_ros"), "config", "processor_interpolation.yaml"]),
            description="parameter file of replay_node and processor_node (default: the "
                        "processor's defaults spelt out, #5 with the interpolation readout)"),
        OpaqueFunction(function=_nodes),
    ])

"""Replay + processor: ``replay_node`` plays a recording, bag or video on ``image_topic``;
the included ``processor.launch.py`` turns it into ``tti/estimate``.

    ros2 launch ttimpact_ros replay.launch.py source:=/path/to/bag_directory
    ros2 launch ttimpact_ros replay.launch.py source:=run.mcap namespace:=robot1 \\
        params_file:=/path/to/my_params.yaml

``params_file`` takes ``replay_node:`` (pace, loop, bag_topic, ...) and ``processor_node:``
sections and reaches the nodes in any namespace. Arguments: docs/launch.md.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription, OpaqueFunction
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution, ThisLaunchFileDir
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from ttimpact_ros.nodes.launch_params import params_file_for_any_namespace


def _replay(context):
    source = LaunchConfiguration("source").perform(context)
    return [Node(package="ttimpact_ros", executable="replay_node",
                 namespace=LaunchConfiguration("namespace").perform(context),
                 parameters=[
                     params_file_for_any_namespace(
                         LaunchConfiguration("params_file").perform(context)),
                     {"source": ParameterValue(source, value_type=str)}],
                 remappings=[("camera/image_raw",
                              LaunchConfiguration("image_topic").perform(context))],
                 output="screen")]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument(
            "source",
            description="what to play (required): a bag directory or file (.db3, .mcap), a "
                        "binary recording or a video"),
        IncludeLaunchDescription(PythonLaunchDescriptionSource(
            PathJoinSubstitution([ThisLaunchFileDir(), "processor.launch.py"]))),
        OpaqueFunction(function=_replay),
    ])

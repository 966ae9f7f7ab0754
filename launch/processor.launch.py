"""The processor alone: ``processor_node`` reads ``image_topic`` -- your camera driver's
images -- and publishes ``tti/estimate`` and ``/diagnostics``. ``camera.launch.py``,
``replay.launch.py`` and ``avoidance.launch.py`` include it and add their nodes.

    ros2 launch ttimpact_ros processor.launch.py image_topic:=/camera/image_raw
    ros2 launch ttimpact_ros processor.launch.py namespace:=robot1 \\
        params_file:=/path/to/my_params.yaml

``params_file`` reaches the node in any namespace. Arguments: docs/launch.md.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

from ttimpact_ros.nodes.launch_params import params_file_for_any_namespace


def _processor(context):
    params = params_file_for_any_namespace(LaunchConfiguration("params_file").perform(context))
    return [Node(package="ttimpact_ros", executable="processor_node",
                 namespace=LaunchConfiguration("namespace").perform(context),
                 parameters=[params], output="screen",
                 remappings=[("camera/image_raw",
                              LaunchConfiguration("image_topic").perform(context))])]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument(
            "namespace", default_value="",
            description="namespace of the nodes and their relative topics ('' = none)"),
        DeclareLaunchArgument(
            "params_file",
            default_value=PathJoinSubstitution(
                [FindPackageShare("ttimpact_ros"), "config", "processor_interpolation.yaml"]),
            description="parameter file of the nodes, a section each (processor_node:, "
                        "camera_node:, replay_node:); default: the processor's defaults "
                        "spelt out, #5 with the interpolation readout"),
        DeclareLaunchArgument(
            "image_topic", default_value="camera/image_raw",
            description="the image topic the processor reads (and a camera or replay "
                        "launched with it publishes); a relative name resolves in namespace"),
        OpaqueFunction(function=_processor),
    ])

"""Camera + processor: ``camera_node`` (a V4L2/OpenCV device, or the simulator) publishes
``camera/image_raw``; ``processor_node`` turns it into ``tti/estimate``.

    ros2 launch ttimpact_ros camera.launch.py
    ros2 launch ttimpact_ros camera.launch.py namespace:=robot1 device:=/dev/video0 \\
        params_file:=/path/to/my_params.yaml

``params_file`` may hold ``camera_node:`` and ``processor_node:`` sections; it reaches the
nodes in any namespace. Arguments: docs/launch.md.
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
    device = LaunchConfiguration("device").perform(context)
    camera_params = [params, {"device": ParameterValue(device, value_type=str)}] if device \
        else [params]
    return [
        Node(package="ttimpact_ros", executable="camera_node", namespace=namespace,
             parameters=camera_params, output="screen"),
        Node(package="ttimpact_ros", executable="processor_node", namespace=namespace,
             parameters=[params], output="screen"),
    ]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument(
            "namespace", default_value="",
            description="namespace of both nodes and their relative topics ('' = none)"),
        DeclareLaunchArgument(
            "params_file",
            default_value=PathJoinSubstitution(
                [FindPackageShare("ttimpact_ros"), "config", "processor_interpolation.yaml"]),
            description="parameter file of camera_node and processor_node (default: the "
                        "processor's defaults spelt out, #5 with the interpolation readout)"),
        DeclareLaunchArgument(
            "device", default_value="",
            description="camera device, index ('0') or path ('/dev/video0'); '' = the "
                        "params file's, else the simulator"),
        OpaqueFunction(function=_nodes),
    ])

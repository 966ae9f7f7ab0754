"""Camera + processor: ``camera_node`` (a V4L2/OpenCV device, or the simulator) publishes
``image_topic``; the included ``processor.launch.py`` turns it into ``tti/estimate``.

    ros2 launch ttimpact_ros camera.launch.py
    ros2 launch ttimpact_ros camera.launch.py namespace:=robot1 device:=/dev/video0 \\
        params_file:=/path/to/my_params.yaml

``params_file`` takes ``camera_node:`` and ``processor_node:`` sections and reaches the
nodes in any namespace. Arguments: docs/launch.md.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription, OpaqueFunction
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution, ThisLaunchFileDir
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

from ttimpact_ros.nodes.launch_params import params_file_for_any_namespace


def _camera(context):
    params = [params_file_for_any_namespace(LaunchConfiguration("params_file").perform(context))]
    device = LaunchConfiguration("device").perform(context)
    if device:
        params.append({"device": ParameterValue(device, value_type=str)})
    return [Node(package="ttimpact_ros", executable="camera_node",
                 namespace=LaunchConfiguration("namespace").perform(context),
                 parameters=params, output="screen",
                 remappings=[("camera/image_raw",
                              LaunchConfiguration("image_topic").perform(context))])]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument(
            "device", default_value="",
            description="camera device, index ('0') or path ('/dev/video0'); '' = the "
                        "params file's, else the simulator"),
        IncludeLaunchDescription(PythonLaunchDescriptionSource(
            PathJoinSubstitution([ThisLaunchFileDir(), "processor.launch.py"]))),
        OpaqueFunction(function=_camera),
    ])

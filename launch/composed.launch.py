"""The composed process, ``ttimpact_composed``: camera (or replay) and processor in one
process on one executor, frames handed over without serialisation -- for full-resolution
annular cameras, whose frames cost tens of ms to cross a process boundary.

    ros2 launch ttimpact_ros composed.launch.py
    ros2 launch ttimpact_ros composed.launch.py device:=/dev/video0 namespace:=robot1
    ros2 launch ttimpact_ros composed.launch.py replay:=true source:=/path/to/bag_directory

The nodes keep their names (``camera_node`` or ``replay_node``, and ``processor_node``), so
``params_file`` takes the same sections as for the separate processes; it reaches the nodes
in any namespace. Arguments: docs/launch.md.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

from ttimpact_ros.nodes.launch_params import params_file_for_any_namespace


def _process(context):
    replay = LaunchConfiguration("replay").perform(context) == "true"
    source = LaunchConfiguration("source").perform(context)
    device = LaunchConfiguration("device").perform(context)
    if replay and not source:
        raise RuntimeError("composed.launch.py: replay:=true needs source:=<bag, recording "
                           "or video>")
    params = [params_file_for_any_namespace(LaunchConfiguration("params_file").perform(context))]
    if replay:
        params.append({"source": ParameterValue(source, value_type=str)})
    elif device:
        params.append({"device": ParameterValue(device, value_type=str)})
    return [Node(package="ttimpact_ros", executable="ttimpact_composed",
                 namespace=LaunchConfiguration("namespace").perform(context),
                 arguments=["--replay"] if replay else [], parameters=params, output="screen")]


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument(
            "namespace", default_value="",
            description="namespace of the process's nodes and their relative topics ('' = "
                        "none)"),
        DeclareLaunchArgument(
            "params_file",
            default_value=PathJoinSubstitution(
                [FindPackageShare("ttimpact_ros"), "config", "processor_interpolation.yaml"]),
            description="parameter file of the composed nodes, sections camera_node / "
                        "replay_node and processor_node (default: the processor's defaults "
                        "spelt out, #5 with the interpolation readout)"),
        DeclareLaunchArgument(
            "replay", default_value="false", choices=["true", "false"],
            description="compose replay_node (playing source) instead of camera_node"),
        DeclareLaunchArgument(
            "source", default_value="",
            description="with replay:=true, what to play: a bag directory or file, a binary "
                        "recording or a video"),
        DeclareLaunchArgument(
            "device", default_value="",
            description="camera device, index ('0') or path ('/dev/video0'); '' = the "
                        "params file's, else the simulator"),
        OpaqueFunction(function=_process),
    ])

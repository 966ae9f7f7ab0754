<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>ttimpact_ros</name>
  <version>0.1.0</version>
  <description>Insect-inspired, contrast-independent time-to-impact estimation from a 360 degree
    annular camera (Skelton, Finn and Brinkworth 2022): photoreceptor, lamina, elaborated
    Hassenstein-Reichardt EMD, medulla-lobula interneurons, LPTC pooling and receptive fields.</description>
  <maintainer email="maintainers@ttimpact.invalid">ttimpact_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>ttimpact_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <!-- the launch files in launch/ -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>ros2launch</exec_depend>

  <!-- Python dependencies (pyproject.toml), by their rosdep keys (rosdistro's python.yaml) -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-skimage</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- optional: fused per-pixel kernels; the numpy path runs without -->
  <exec_depend>python3-numba</exec_depend>
  <!-- only on PyPI: rosdep installs it with pip -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- keys rosdistro does not define: ros/rosdep.yaml does (docs/workspace.md, "rosdep") -->
  <exec_depend>python3-cma-pip</exec_depend>
  <exec_depend>python3-lz4</exec_depend>
  <exec_depend>python3-backports-zstd-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

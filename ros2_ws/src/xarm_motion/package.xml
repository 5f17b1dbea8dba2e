<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>xarm_motion</name>
  <version>0.1.0</version>
  <description>Keyframe pose to Pinocchio IK to Ruckig time-optimal joint trajectory for the UFACTORY xArm.</description>
  <maintainer email="maintainers@gnfactor-ros.dev">GNFactor ROS maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>gnfactor_common</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>action_msgs</exec_depend>
  <exec_depend>control_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <!-- pin (Pinocchio) and ruckig: pip (requirements.txt) or ros-jazzy-pinocchio / pip ruckig on apt installs -->
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <!-- ros-jazzy-pinocchio (pip pin in requirements.txt) -->
  <exec_depend>pinocchio</exec_depend>
  <!-- pybullet_data: the default URDF of kinematics.default_urdf_path -->
  <exec_depend>python3-pybullet-pip</exec_depend>
  <!-- pip: ruckig; no rosdep key with the Python module (ros-jazzy-ruckig is the C++ library): requirements.txt -->

  <test_depend>python3-pytest</test_depend>
  <!-- gnfactor_lint: test/test_package_xml.py checks that this file declares every import -->
  <test_depend>gnfactor_lint</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

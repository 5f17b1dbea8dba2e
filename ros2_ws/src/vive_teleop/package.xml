<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>vive_teleop</name>
  <version>0.1.0</version>
  <description>VIVE-controller teleoperation of the xArm: the controller, its mapping to servo targets and keyframe marks, and its calibration.</description>
  <maintainer email="maintainers@gnfactor-ros.dev">GNFactor ROS maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <!-- the keyframe-mark payload on /gnfactor/episode/event -->
  <exec_depend>gnfactor_episodes</exec_depend>
  <!-- optional pip: openvr; only for device:=openvr (a real VIVE), pip install openvr==2.12.1401, see docs/teleop.md -->
  <exec_depend>xarm_motion</exec_depend>
  <exec_depend>gnfactor_common</exec_depend>
  <!-- openvr (pip, optional: only for device:=openvr with SteamVR) -->

  <test_depend>python3-pytest</test_depend>
  <!-- gnfactor_lint: test/test_package_xml.py checks that this file declares every import -->
  <test_depend>gnfactor_lint</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

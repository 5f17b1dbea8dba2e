<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>gnfactor_episodes</name>
  <version>0.1.0</version>
  <description>The episode dataset format: rosbag2 (MCAP) demonstration bags, their recorder, readers, keyframe events and the collection index.</description>
  <maintainer email="maintainers@gnfactor-ros.dev">GNFactor ROS maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- rosbags (pip only: requirements.txt) writes and reads the episode bags -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- the recorder node (record_node.py) -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>gnfactor_common</exec_depend>
  <!-- message packages of the recorded topics (record_node imports them by name) -->
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>action_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-numpy</test_depend>
  <!-- gnfactor_lint: test/test_package_xml.py checks that this file declares every import -->
  <test_depend>gnfactor_lint</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

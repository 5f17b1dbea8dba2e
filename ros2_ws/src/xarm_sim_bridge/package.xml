<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>xarm_sim_bridge</name>
  <version>0.1.0</version>
  <description>A pybullet xArm6 that looks to the ROS graph like the xArm driver and a RealSense camera, plus the simulated task suite.</description>
  <maintainer email="maintainers@gnfactor-ros.dev">GNFactor ROS maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>gnfactor_common</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>control_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>gnfactor_perception</exec_depend>
  <!-- xarm_motion: the in-process expert evaluator (xarm_sim_bridge.expert) plans with it -->
  <exec_depend>xarm_motion</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-opencv</exec_depend>
  <exec_depend>python3-pybullet-pip</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <!-- test_robot_model checks the TF model against Pinocchio's FK -->
  <test_depend>pinocchio</test_depend>
  <!-- gnfactor_lint: test/test_package_xml.py checks that this file declares every import -->
  <test_depend>gnfactor_lint</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

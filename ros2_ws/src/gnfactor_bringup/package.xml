<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>gnfactor_bringup</name>
  <version>0.1.0</version>
  <description>Configs, graph start-up, collection and evaluation commands for GNFactor on the xArm.</description>
  <maintainer email="maintainers@gnfactor-ros.dev">GNFactor ROS maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>gnfactor_common</exec_depend>
  <exec_depend>xarm_motion</exec_depend>
  <exec_depend>xarm_sim_bridge</exec_depend>
  <exec_depend>gnfactor_perception</exec_depend>
  <exec_depend>gnfactor_policy</exec_depend>
  <!-- collect_robot's vive and teleop nodes -->
  <exec_depend>vive_teleop</exec_depend>
  <!-- the recorder, the collection index, keyframe events -->
  <exec_depend>gnfactor_episodes</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>action_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- the launch files (apt ROS: ros2 launch); the pip set-up starts graphs with process_graph -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-pil</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <!-- gnfactor_lint: test/test_package_xml.py checks that this file declares every import -->
  <test_depend>gnfactor_lint</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

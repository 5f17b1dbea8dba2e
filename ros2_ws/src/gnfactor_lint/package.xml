<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>gnfactor_lint</name>
  <version>0.1.0</version>
  <description>Checks shared by the workspace's package tests (as ament_lint's are): package.xml declares every import; ruff (one config, installed here) finds nothing.</description>
  <maintainer email="maintainers@gnfactor-ros.dev">GNFactor ROS maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ament_index_python</exec_depend>
  <!-- pip: ruff; the linter and formatter ruff_check runs, pinned in requirements.txt: pip
       installs it in both set-ups (apt ROS: pip install ruff==that version) -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

# control_msgs for the pip set-up only (see ../README.md): the GripperCommand and
# FollowJointTrajectory subset of upstream control_msgs (jazzy), with the same type hashes.
cmake_minimum_required(VERSION 3.10)
project(control_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(action_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(trajectory_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  msg/GripperCommand.msg
  msg/JointComponentTolerance.msg
  msg/JointTolerance.msg
  action/FollowJointTrajectory.action
  action/GripperCommand.action
  DEPENDENCIES action_msgs builtin_interfaces std_msgs trajectory_msgs
)

# The wheels' include-path fix-up, shared by both packages (see that file).
include(${CMAKE_CURRENT_SOURCE_DIR}/../cmake/fix_wheel_include_dirs.cmake)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

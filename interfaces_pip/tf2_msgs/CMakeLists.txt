# tf2_msgs for the pip set-up only (see ../README.md): msg TFMessage of upstream tf2_msgs
# (jazzy), with the same type hash.
cmake_minimum_required(VERSION 3.10)
project(tf2_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  msg/TFMessage.msg
  DEPENDENCIES builtin_interfaces geometry_msgs
)

# The wheels' include-path fix-up, shared by both packages (see that file).
include(${CMAKE_CURRENT_SOURCE_DIR}/../cmake/fix_wheel_include_dirs.cmake)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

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

# The message wheels export their <pkg>__rosidl_generator_py targets with the Python and NumPy
# include folders of the machine that built the wheels; CMake refuses a target that includes a
# non-existent path. Point such targets at this machine's folders. Where every path exists
# (apt ROS, or wheels built here) nothing is changed.
get_directory_property(_imported IMPORTED_TARGETS)
foreach(_target IN LISTS _imported)
  if(NOT _target MATCHES "__rosidl_generator_py$")
    continue()
  endif()
  get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
  if(NOT _dirs)
    continue()
  endif()
  set(_kept)
  set(_missing FALSE)
  foreach(_dir IN LISTS _dirs)
    if(EXISTS "${_dir}")
      list(APPEND _kept "${_dir}")
    else()
      set(_missing TRUE)
    endif()
  endforeach()
  if(_missing)
    find_package(Python3 REQUIRED COMPONENTS Interpreter Development NumPy)
    list(APPEND _kept ${Python3_INCLUDE_DIRS} ${Python3_NumPy_INCLUDE_DIRS})
    list(REMOVE_DUPLICATES _kept)
    set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
  endif()
endforeach()

ament_export_dependencies(rosidl_default_runtime)
ament_package()

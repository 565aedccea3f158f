cmake_minimum_required(VERSION 3.8)
project(tf2_msgs)

# A ROS 2 that has tf2_msgs already (every stock Jazzy: /opt/ros/jazzy) keeps its own, the whole
# package with its services and actions: this one then builds and installs nothing, so nothing of
# it shadows the installed package. The test is the ament index of every prefix on AMENT_PREFIX_PATH
# but this package's own install prefix (an earlier build of this package is not "installed elsewhere").
get_filename_component(_apc_own_prefix "${CMAKE_INSTALL_PREFIX}" REALPATH)
string(REPLACE ":" ";" _apc_prefixes "$ENV{AMENT_PREFIX_PATH}")
foreach(_apc_prefix IN LISTS _apc_prefixes)
  get_filename_component(_apc_real "${_apc_prefix}" REALPATH)
  if(NOT _apc_real STREQUAL _apc_own_prefix
     AND EXISTS "${_apc_prefix}/share/ament_index/resource_index/packages/tf2_msgs")
    message(STATUS "tf2_msgs is installed in ${_apc_prefix}: using it, building nothing here")
    return()
  endif()
endforeach()

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(geometry_msgs REQUIRED)

# Only TFMessage: the one type the stack publishes (upstream also has TF2Error, FrameGraph and
# LookupTransform, for tf2_ros's buffer server, which the PyPI wheels do not have either).
rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/TFMessage.msg"
  DEPENDENCIES geometry_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

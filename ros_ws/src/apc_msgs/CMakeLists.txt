cmake_minimum_required(VERSION 3.8)
project(apc_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/ActuatorCommand.msg"
  "msg/ThrustFeedback.msg"
  "msg/DisturbanceEstimate.msg"
  "msg/SimGroundTruth.msg"
  "msg/MediumEstimate.msg"
  "srv/InjectFault.srv"
  "srv/SetDisturbance.srv"
  DEPENDENCIES std_msgs geometry_msgs
)

# Wheel-specific safety net (a no-op on a stock /opt/ros/jazzy install): the PyPI wheels'
# exported <pkg>::<pkg>__rosidl_generator_py targets can name include dirs of the wheel build
# machine (/opt/python/cp3XX-...). scripts/setup.sh rewrites those files; here any include dir
# of such an imported target that does not exist is dropped, so CMake does not fail on it.
if(NOT CMAKE_VERSION VERSION_LESS 3.21)
  get_directory_property(_apc_imported IMPORTED_TARGETS)
  foreach(_tgt IN LISTS _apc_imported)
    if(_tgt MATCHES "__rosidl_generator_py$")
      get_target_property(_dirs ${_tgt} INTERFACE_INCLUDE_DIRECTORIES)
      if(_dirs)
        set(_kept "")
        foreach(_d IN LISTS _dirs)
          if(EXISTS "${_d}" OR _d MATCHES "^\\$<")
            list(APPEND _kept "${_d}")
          endif()
        endforeach()
        if(NOT "${_kept}" STREQUAL "${_dirs}")
          set_target_properties(${_tgt} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
        endif()
      endif()
    endif()
  endforeach()
endif()

ament_export_dependencies(rosidl_default_runtime)
ament_package()

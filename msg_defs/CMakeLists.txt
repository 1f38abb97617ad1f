cmake_minimum_required(VERSION 3.21)  # 3.21: directory property IMPORTED_TARGETS (see below)
project(racecar_sim_interfaces)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(action_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/VehicleState.msg"
  "msg/VoltageSamples.msg"
  "msg/VoltageEstimate.msg"
  "msg/SensitivityReport.msg"
  "msg/OptimizerProgress.msg"
  "srv/OptimizeGearRatio.srv"
  "srv/RunFilter.srv"
  "action/OptimizeGearRatio.action"
  "action/RunFilter.action"
  DEPENDENCIES std_msgs builtin_interfaces action_msgs
)

# --- Tolerate CMake targets built on another machine (ROS 2 wheels from PyPI) -------------
# Some imported targets of the wheels (e.g. builtin_interfaces__rosidl_generator_py) record
# INTERFACE_INCLUDE_DIRECTORIES of the machine that built them (/opt/python/cp3xx-.../include,
# .../site-packages/numpy/_core/include). CMake's generate step fails on include paths that do
# not exist. Those targets are imported inside rosidl_generate_interfaces(), so this runs after
# it: drop non-existent include directories (generator expressions are kept as they are) and,
# where anything was dropped, add this interpreter's Python and NumPy include directories.
# On a normal ROS install every path exists and nothing changes.
get_directory_property(_rsi_imported_targets IMPORTED_TARGETS)
set(_rsi_dropped_any FALSE)
foreach(_rsi_target IN LISTS _rsi_imported_targets)
  get_target_property(_rsi_dirs ${_rsi_target} INTERFACE_INCLUDE_DIRECTORIES)
  if(NOT _rsi_dirs)
    continue()
  endif()
  set(_rsi_kept "")
  set(_rsi_dropped FALSE)
  foreach(_rsi_dir IN LISTS _rsi_dirs)
    if(_rsi_dir MATCHES "\\$<" OR EXISTS "${_rsi_dir}")
      list(APPEND _rsi_kept "${_rsi_dir}")
    else()
      message(STATUS "racecar_sim_interfaces: ${_rsi_target}: dropping missing include dir ${_rsi_dir}")
      set(_rsi_dropped TRUE)
    endif()
  endforeach()
  if(_rsi_dropped)
    if(NOT Python3_NumPy_FOUND)
      find_package(Python3 REQUIRED COMPONENTS Interpreter Development NumPy)
    endif()
    list(APPEND _rsi_kept ${Python3_INCLUDE_DIRS} ${Python3_NumPy_INCLUDE_DIRS})
    list(REMOVE_DUPLICATES _rsi_kept)
    set_target_properties(${_rsi_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_rsi_kept}")
    set(_rsi_dropped_any TRUE)
  endif()
endforeach()
if(_rsi_dropped_any)
  message(STATUS "racecar_sim_interfaces: fixed include dirs of imported targets "
    "(Python: ${Python3_INCLUDE_DIRS}; NumPy: ${Python3_NumPy_INCLUDE_DIRS})")
endif()
# -------------------------------------------------------------------------------------------

ament_export_dependencies(rosidl_default_runtime)
ament_package()

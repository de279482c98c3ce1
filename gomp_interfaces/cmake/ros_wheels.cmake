# Make a rosidl package build against the ros-jazzy-* wheels from PyPI.
#
# Included by CMakeLists.txt before any find_package(). In a regular ROS 2 installation (apt, source)
# both fixes find nothing to do, so the file is harmless there.
#
# 1. Prefixes. The wheels install their CMake packages under <prefix>/share, where <prefix> is the venv
#    (a colcon build in the venv) or pip's isolated build environment (`pip install ./gomp_interfaces`).
#    CMake has to find them (CMAKE_PREFIX_PATH) and so do the ament_index look-ups made at configure
#    time (ENV{AMENT_PREFIX_PATH}, else "No 'rosidl_typesupport_c' found").
# 2. Include directories. The exported `<pkg>::<pkg>__rosidl_generator_py` targets carry the Python and
#    NumPy include directories of the container the wheels were built in (/opt/python/...), which do
#    not exist here and fail the generate step: replace the missing ones with this Python's.

find_package(Python3 REQUIRED COMPONENTS Interpreter)

execute_process(
  COMMAND "${Python3_EXECUTABLE}" -c [=[
import importlib.util, os, site, sys
if importlib.util.find_spec("ros_wheels_bootstrapper") is None:
    sys.exit(0)
dirs = list(sys.path)
try:
    dirs += site.getsitepackages()
except AttributeError:
    pass
seen = []
for d in dirs:
    d = os.path.abspath(d)
    if os.path.basename(d) != "site-packages":
        continue
    prefix = os.path.dirname(os.path.dirname(os.path.dirname(d)))
    if os.path.isdir(os.path.join(prefix, "share", "ament_index")) and prefix not in seen:
        seen.append(prefix)
print(";".join(seen), end="")
]=]
  OUTPUT_VARIABLE _ros_wheel_prefixes
  RESULT_VARIABLE _ros_wheel_rc
)
if(NOT _ros_wheel_rc EQUAL 0)
  message(FATAL_ERROR "ros_wheels.cmake: could not query ${Python3_EXECUTABLE} for the ROS wheel prefixes")
endif()

foreach(_prefix IN LISTS _ros_wheel_prefixes)
  if(NOT _prefix IN_LIST CMAKE_PREFIX_PATH)
    list(APPEND CMAKE_PREFIX_PATH "${_prefix}")
  endif()
  if(DEFINED ENV{AMENT_PREFIX_PATH} AND NOT "$ENV{AMENT_PREFIX_PATH}" STREQUAL "")
    string(REPLACE ":" ";" _ament_list "$ENV{AMENT_PREFIX_PATH}")
    if(NOT _prefix IN_LIST _ament_list)
      set(ENV{AMENT_PREFIX_PATH} "$ENV{AMENT_PREFIX_PATH}:${_prefix}")
    endif()
  else()
    set(ENV{AMENT_PREFIX_PATH} "${_prefix}")
  endif()
endforeach()
if(_ros_wheel_prefixes)
  message(STATUS "ros_wheels.cmake: ROS wheel prefixes: ${_ros_wheel_prefixes}")
endif()

function(_ros_wheels_fix_generator_py_includes)
  get_property(_targets DIRECTORY "${CMAKE_CURRENT_SOURCE_DIR}" PROPERTY IMPORTED_TARGETS)
  set(_fixed "")
  foreach(_target IN LISTS _targets)
    if(NOT _target MATCHES "__rosidl_generator_py$")
      continue()
    endif()
    get_target_property(_dirs ${_target} INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT _dirs)
      continue()
    endif()
    set(_kept "")
    set(_missing FALSE)
    foreach(_dir IN LISTS _dirs)
      if(EXISTS "${_dir}" OR _dir MATCHES "^\\$<")
        list(APPEND _kept "${_dir}")
      else()
        set(_missing TRUE)
      endif()
    endforeach()
    if(_missing)
      if(NOT Python3_NumPy_FOUND)
        find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module NumPy)
      endif()
      list(APPEND _kept ${Python3_INCLUDE_DIRS} ${Python3_NumPy_INCLUDE_DIRS})
      list(REMOVE_DUPLICATES _kept)
      set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
      list(APPEND _fixed ${_target})
    endif()
  endforeach()
  if(_fixed)
    list(LENGTH _fixed _count)
    message(STATUS "ros_wheels.cmake: rewrote the include directories of ${_count} *__rosidl_generator_py targets")
  endif()
endfunction()

# The imported targets appear during find_package() and rosidl_generate_interfaces(): fix them once all
# exist, at the end of this directory, before CMake checks the paths at generate time.
cmake_language(DEFER DIRECTORY "${CMAKE_CURRENT_SOURCE_DIR}" CALL _ros_wheels_fix_generator_py_includes)

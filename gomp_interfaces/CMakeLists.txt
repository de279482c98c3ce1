cmake_minimum_required(VERSION 3.20)
project(gomp_interfaces NONE)
enable_language(C CXX)

# Building against the ros-jazzy-* wheels from PyPI (pip's isolated build or a colcon build in the
# venv) needs two fixes; both do nothing in a regular ROS installation. See cmake/ros_wheels.cmake.
include("${CMAKE_CURRENT_SOURCE_DIR}/cmake/ros_wheels.cmake")

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(sensor_msgs REQUIRED)
find_package(trajectory_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/CandidateResult.msg"
  "msg/PlanResult.msg"
  "srv/PlanPick.srv"
  DEPENDENCIES builtin_interfaces std_msgs geometry_msgs sensor_msgs trajectory_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

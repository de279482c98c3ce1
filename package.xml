<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypenamespace="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>gomp_ros</name>
  <version>0.9.16</version>
  <description>
    GOMP (grasp-optimized motion planning) for bin picking with a UR5: a ROS 2 Jazzy planning node that turns
    grasp candidates and a depth image into a fast, obstacle-free pick-to-place joint trajectory.
  </description>
  <maintainer email="gomp-maintainers@example.com">gomp_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS packages: in the venv they come from the ros-jazzy-* wheels (requirements/base.txt). -->
  <depend>rclpy</depend>
  <depend>builtin_interfaces</depend>
  <depend>std_msgs</depend>
  <depend>sensor_msgs</depend>
  <depend>geometry_msgs</depend>
  <depend>trajectory_msgs</depend>
  <depend>visualization_msgs</depend>
  <depend>diagnostic_msgs</depend>
  <depend>std_srvs</depend>
  <depend>gomp_interfaces</depend>

  <!-- Python libraries. -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <!-- the compiled loops of gomp_ros/kernels.py -->
  <exec_depend>python3-numba</exec_depend>
  <!-- OSQP, the second QP backend: no rosdep key is known for it; install `osqp` (1.x) with pip. The
       default backend PIQP (`piqp`) and the bag reader/writer (`rosbags`) are pip-only likewise. -->
  <exec_depend>python3-osqp</exec_depend>
  <!-- Kinematics: the ROS packages of pinocchio and example-robot-data (the UR5 URDF);
       on PyPI `pin` and `example-robot-data`. -->
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>example-robot-data</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <!-- Lint is ruff (ruff.toml at the root; `make lint`), from pip: there is no ament_ruff in Jazzy. -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

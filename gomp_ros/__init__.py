"""gomp_ros: GOMP grasp-optimized motion planning for bin picking, as a ROS 2 Jazzy node."""

__version__ = "0.5.6"

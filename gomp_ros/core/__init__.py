"""The planner itself, without ROS: imports nothing of ROS (no rclpy, messages or rosbags) and no other
gomp_ros layer (``test/test_layout.py``).

From a request to a checked trajectory: ``params``/``config`` (parameters), ``heightmap`` (depth -> height
map), ``robot``/``ik``/``collision``/``arm`` (the UR5, its spheres), ``obstacles`` (what each point must clear),
``posesets`` (the pick and place sets), ``qp``/``sqp`` (the SQP), ``timeopt`` (the horizon search),
``setbound`` (branch and bound's bound over the pose sets), ``planner`` (one candidate, end to end),
``check``/``robotcheck`` (the independent checks), ``baseline``, ``results``; ``kernels`` holds the compiled
inner loops, ``precompile`` caches them.
"""

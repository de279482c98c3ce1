"""The planner itself, without ROS: imports nothing of ROS (no rclpy, messages or rosbags) and no other
gomp_ros layer (``test/test_layout.py``).

From a request to a checked trajectory: ``params``/``config`` (parameters), ``heightmap`` (depth -> height
map), ``robot``/``ik``/``collision``/``arm`` (the UR5, its spheres), ``obstacles`` (what each point must clear),
``posesets`` (the pick and place sets), ``qp``/``sqp`` (the SQP), ``timeopt`` (the horizon search),
``setbound`` (branch and bound's bound over the pose sets), ``context`` (what a worker plans with),
``endpoints`` (the pose sets' IK branches, the pair a search starts from), ``held`` (the held object),
``guesses`` (initial paths, the baseline's vias), ``planner`` (one candidate, end to end), ``approach`` (the
whole pick's first motion),
``check``/``robotcheck`` (the independent checks), ``baseline``, ``results``; each layer's compiled inner loops
beside it (``heightmap_kernels``, ``obstacle_kernels``, ``robot_kernels``, ``ik_kernels``, ``arm_kernels``,
``robotcheck_kernels``, ``setbound_kernels``), ``precompile`` caches them.
"""

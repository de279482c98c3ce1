"""The ROS 2 side: ``node`` (``gomp_planner``), ``convert`` (messages in, core types out, and back: the one
place that knows message fields), ``rosmsg`` (message classes by name), ``ros_params`` (declared
parameters), ``inputs`` (the camera's subscriptions, matched to its publishers' QoS), ``transport`` (the
process's Fast DDS participant, under which large images arrive whole), ``markers`` (``~/markers``),
``health`` (what ``/diagnostics`` reports). May import ROS, the core and the pool (``test/test_layout.py``)."""

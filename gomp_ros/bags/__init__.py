"""ROS 2 bags: ``bagio`` (read and write with ``rosbags``, no ROS installation needed), ``player`` (a bag into
live topics), ``record`` (live topics into a bag). May import rclpy, the core and ``ros.rosmsg``
(``test/test_layout.py``)."""

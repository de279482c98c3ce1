"""A request's candidates across worker processes: ``pool`` (the workers, branch and bound, the answer's
check), ``waves`` (the order in which candidates warm-start each other), ``request`` (a request from inputs to
answer). Imports the core only, no ROS (``test/test_layout.py``)."""

"""Shared test set-up.

DDS traffic stays on this machine and on a domain of its own per run, also when pytest is started by hand
(`make test` sets both already; setdefault keeps its values).
"""

import os

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(os.getpid() % 100 + 1))

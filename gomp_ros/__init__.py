"""gomp_ros: GOMP grasp-optimized motion planning for bin picking, as a ROS 2 Jazzy node.

Layers, each a subpackage, each importing only layers above it in this list: core none, parallel core, ros
core and parallel, bags core and ros, scenegen core and bags, tools any (``test/test_layout.py``):

- ``core``: the planner itself, no ROS: request geometry, height map, obstacles, pose sets, QP/SQP, time
  search, branch and bound's bound, the independent checks, results, parameters;
- ``parallel``: the worker processes and a request across them (waves, branch and bound, the answer's check);
- ``ros``: the node and what only it needs (message conversion, parameters, markers, diagnostics);
- ``bags``: ROS 2 bags read and written with ``rosbags``, played and recorded live;
- ``scenegen``: generated scenes for tests and benchmarks (core and bags only);
- ``tools``: the commands (``gomp_replay``, ``make demo``, ``make bench``, ``make soak``) and plots.
"""

from __future__ import annotations


def _version() -> str:
    """The installed distribution's version (setup.py reads package.xml); package.xml itself when run from a
    source tree that was not installed."""
    import importlib.metadata
    import re
    from pathlib import Path

    try:
        return importlib.metadata.version("gomp_ros")
    except importlib.metadata.PackageNotFoundError:
        xml = Path(__file__).resolve().parents[1] / "package.xml"
        return re.search(r"<version>([^<]+)</version>", xml.read_text()).group(1)


__version__ = _version()

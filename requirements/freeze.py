"""Print `name==version` for every wheel installed in this environment: the body of constraints.txt.

Unlike `pip freeze`, it leaves out the egg-info copies that the ros-jazzy-* wheels carry inside them
(`rclpy 7.1.5` next to the wheel `ros-rclpy 7.1.6`), pip itself and this project's own packages.
"""

import importlib.metadata
import re
import sys

SKIP = {"pip", "gomp-interfaces", "gomp-ros"}


def main() -> int:
    pins: dict[str, str] = {}
    for dist in importlib.metadata.distributions():
        path = getattr(dist, "_path", None)
        if path is None or not str(path).endswith(".dist-info"):
            continue
        name = re.sub(r"[-_.]+", "-", dist.metadata["Name"]).lower()
        if name not in SKIP:
            pins[name] = dist.version
    for name in sorted(pins):
        print(f"{name}=={pins[name]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

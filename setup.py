"""ament_python package gomp_ros: the GOMP planning node and the offline replay tool."""

import re
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup

package_name = "gomp_ros"
# the version's one place is package.xml (what colcon and ros2 read); this, the interfaces' package.xml (a test
# keeps them equal) and gomp_ros.__version__ (the installed metadata) follow it
version = re.search(r"<version>([^<]+)</version>", (Path(__file__).parent / "package.xml").read_text()).group(1)

setup(
    name=package_name,
    version=version,
    packages=find_packages(include=[package_name, f"{package_name}.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{package_name}"]),
        (f"share/{package_name}", ["package.xml"]),
        (f"share/{package_name}/config", sorted(glob("config/*.yaml"))),
    ],
    install_requires=["setuptools"],
    package_data={f"{package_name}.core": ["data/*.npz"]},
    zip_safe=False,
    maintainer="gomp_ros maintainers",
    maintainer_email="gomp-maintainers@example.com",
    description="GOMP grasp-optimized motion planning for bin picking, as a ROS 2 Jazzy node",
    license="Apache-2.0",
    python_requires=">=3.11",
    entry_points={
        "console_scripts": [
            "gomp_planner = gomp_ros.ros.node:main",
            "gomp_replay = gomp_ros.tools.replay:main",
            "gomp_sim = gomp_ros.ros.sim:main",
        ],
    },
)

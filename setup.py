"""ament_python package: `colcon build` installs the nodes so `ros2 run gaca_ros <exe>` works,
and `pip install -e .` gives the same executables plus the `gaca` CLI in a virtualenv."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "gaca_ros"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=[PACKAGE, f"{PACKAGE}.*"]),
    package_data={PACKAGE: ["ros/runner/fastdds_memory.xml", "dashboard/static/*"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/launch", glob("launch/*.py")),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/msg_schemas", glob("msg_schemas/*.json")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="gaca_ros developers",
    maintainer_email="dev@gaca.ros",
    description="GACA decentralised multi-robot task allocation with ROS 2 nodes",
    license="Apache-2.0",
    python_requires=">=3.11",
    entry_points={
        "console_scripts": [
            "gaca = gaca_ros.cli:main",
            "robot = gaca_ros.ros.nodes.robot:main",
            "fault_robot = gaca_ros.ros.nodes.fault_robot:main",
            "coordinator = gaca_ros.ros.nodes.coordinator:main",
            "oracle = gaca_ros.ros.nodes.oracle:main",
            "fleet_robot = gaca_ros.ros.nodes.fleet_robot:main",
            "fleet_sim = gaca_ros.ros.nodes.fleet_sim:main",
            "task_feeder = gaca_ros.ros.nodes.task_feeder:main",
            "fleet_observer = gaca_ros.ros.nodes.fleet_observer:main",
        ],
    },
)

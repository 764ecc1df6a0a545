"""gaca_ros: decentralised multi-robot task allocation (GACA, CBBA) with ROS 2 nodes."""

__version__ = "0.1.0"

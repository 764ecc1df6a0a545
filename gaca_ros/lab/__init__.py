"""Experiments: runs over many worlds, executors, records, reports, online evaluation.

Pure (no rclpy): built on :mod:`gaca_ros.service`; the ROS transport plugs in from
:mod:`gaca_ros.ros.runner`. See ``docs/reproduction/``.
"""

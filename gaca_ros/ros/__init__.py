"""ROS 2 (rclpy) transport: robot, coordinator and oracle nodes, and fleet orchestration.

Only ``robot_node``, ``coordinator_node`` and ``oracle_node`` import rclpy; ``topics``,
``qos`` (names only until a profile is built), ``rounds`` and ``fleet`` stay importable
without a ROS installation so their logic is tested everywhere.
"""

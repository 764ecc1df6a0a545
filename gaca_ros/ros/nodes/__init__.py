"""ROS 2 nodes (rclpy): one module per executable, thin adapters over pure rules.

``robot``, ``fault_robot``, ``coordinator``, ``oracle`` run experiments; ``fleet_robot``,
``fleet_sim``, ``task_feeder``, ``fleet_observer`` run fleet mode (docs/fleet_mode.md);
``floor`` is the transport benchmark's node. Only this package imports rclpy.
"""

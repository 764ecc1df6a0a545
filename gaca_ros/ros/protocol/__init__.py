"""What the nodes agree on, pure (no rclpy): rounds, gates, parameters, topics, limits,
drop logging, fault plans, the simulated fleet's motion. Tested without ROS."""

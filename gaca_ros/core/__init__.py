"""Pure-Python core (numpy only, never rclpy): worlds, grouping, GACA, CBBA, simulator."""

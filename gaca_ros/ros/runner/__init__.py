"""Process orchestration (no rclpy): fleet specs, launch arguments, supervision, ROS domain
leases, private network namespaces, DDS memory profiles, and the runs built on them
(``experiment``: a scripted experiment over ROS; ``fleet_mode``: ``gaca fleet``)."""

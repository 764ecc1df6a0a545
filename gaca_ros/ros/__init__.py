"""ROS 2 transport, in three layers (see docs/architecture.md).

* :mod:`.protocol`: what nodes agree on (rounds, parameters, topics, limits, faults), pure.
* :mod:`.nodes`: one module per executable; the only rclpy code.
* :mod:`.runner`: process orchestration (specs, supervision, domains, network namespaces).

``protocol`` and ``runner`` stay importable without a ROS installation so their logic is
tested everywhere.
"""

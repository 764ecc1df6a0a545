"""The wire format: message kinds and schemas, the one codec, signing, fleet-mode messages.

Pure (no rclpy): every transport encodes and decodes through :mod:`.codec`, so ROS and
in-process runs exchange the same texts. See ``msg_schemas/README.md``.
"""

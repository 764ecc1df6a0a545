# Parameters of the `robot` node: the defaults it declares
# (gaca_ros.ros.protocol.params reads this file) and the file launch hands it. Descriptions
# and ranges: gaca_ros/ros/protocol/params.py.
# `/**` applies them to every robot node of a process (robot_ids runs several).
/**:
  ros__parameters:
    robot_id: 0
    robot_ids: []
    fleet_size: 20
    round_timeout: 3.0
    dropout_timeout: 6.0
    resend_period: 0.2
    max_agents: 1000
    max_tasks: 1000
    max_tasks_per_agent: 200
    max_message_bytes: 8388608
    keystore: ""

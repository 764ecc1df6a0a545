# Parameters of the `oracle` node: the defaults it declares
# (gaca_ros.ros.protocol.params reads this file) and the file launch hands it. Descriptions
# and ranges: gaca_ros/ros/protocol/params.py.
gaca_oracle:
  ros__parameters:
    solver: cbc
    time_limit: 60.0
    log_path: oracle.jsonl
    nice: 10
    answer_memory: 256
    keystore: ""
    max_agents: 1000
    max_tasks: 5000
    max_message_bytes: 8388608

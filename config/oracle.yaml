# Parameters of the `oracle` node (defaults; a test checks they match the node's own).
gaca_oracle:
  ros__parameters:
    solver: cbc
    time_limit: 60.0
    log_path: oracle.jsonl
    nice: 10
    max_agents: 1000
    max_tasks: 5000
    max_message_bytes: 8388608

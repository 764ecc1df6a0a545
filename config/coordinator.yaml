# Parameters of the `coordinator` node: the defaults it declares
# (gaca_ros.ros.protocol.params reads this file) and the file launch hands it. Descriptions
# and ranges: gaca_ros/ros/protocol/params.py.
gaca_coordinator:
  ros__parameters:
    worlds_file: ""
    protocol: paper
    per_size: 2
    per_cell: 1
    sizes: [5, 10, 15, 20]
    world_seed: 0
    algorithms: gaca
    topology: full
    loss: 0.0
    seed: 0
    max_rounds: 0
    out: results_ros.jsonl
    use_oracle: true
    expected_nodes: 0
    startup_timeout: 60.0
    world_timeout: 60.0
    oracle_timeout: 300.0
    summary_path: ""
    started_path: ""
    run_id: ""
    keystore: ""
    max_agents: 1000
    max_tasks: 5000
    max_message_bytes: 8388608

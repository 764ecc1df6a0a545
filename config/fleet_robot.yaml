# Parameters of `fleet_robot` (fleet mode): the defaults the node declares.
/**:
  ros__parameters:
    robot_id: 0
    robot_ids: []
    algorithm: gaca
    exchange: false
    pose_topic: pose
    pose_type: pose_stamped
    goal_tolerance: 0.05
    round_time: 0.05
    round_timeout: 2.0
    dropout_timeout: 2.0
    heartbeat: 0.5
    discovery_rounds: 2
    reallocate: true
    objective: distance
    speed: 1.0
    capabilities: []
    capacity: 0
    max_message_bytes: 8388608
    keystore: ''

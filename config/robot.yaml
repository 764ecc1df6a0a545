# Parameters of the `robot` node (defaults; a test checks they match the node's own).
# `/**` applies them to every robot node of a process (robot_ids runs several).
/**:
  ros__parameters:
    robot_id: 0
    robot_ids: []
    fleet_size: 20
    round_timeout: 3.0
    dropout_timeout: 6.0
    resend_period: 0.2
    inject_loss: 0.0
    inject_delay: 0.0
    inject_delay_seconds: 0.5
    inject_seed: 0
    kill_at_round: 0
    max_agents: 1000
    max_tasks: 5000
    max_message_bytes: 8388608

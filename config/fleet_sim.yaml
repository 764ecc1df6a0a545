# Parameters of `fleet_sim`, the simulated fleet: the defaults the node declares.
/**:
  ros__parameters:
    scenario_file: ''
    time_scale: 10.0
    clock_rate: 100.0
    pose_rate: 10.0
    stall_timeout: 1.0
    run_dir: ''
    robot_parameters: '{}'
    robots_per_process: 1
    start_margin: 0.2
    wait_timeout: 120.0

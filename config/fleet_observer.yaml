# Parameters of `fleet_observer`: the defaults the node declares.
/**:
  ros__parameters:
    scenario_file: ''
    events_path: observed.json
    bag_path: ''
    settle: 1.0
    deadline: 0.0
    serve: false
    ready_path: ''
    keystore: ''

# Parameters of `task_feeder`: the defaults the node declares.
/**:
  ros__parameters:
    scenario_file: ''
    cancel: ''
    keystore: ''

# Parameters of the power_source node (ros__parameters; SI units). Loaded with
# --params-file; every key is declared with its range by the node.
/**/power_source:
  ros__parameters:
    use_sim_time: true
    start_tolerance: 0.001  # m, how close to the path start the torch must be
    fault: false  # fault injection: a fault is active and arc on is refused
    state_rate: 10.0  # Hz, republish rate of arc_state (stand-alone)

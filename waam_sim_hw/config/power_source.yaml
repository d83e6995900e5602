# Parameters of the power_source node (ros__parameters; SI units). Loaded with
# --params-file; every key is declared with its range by the node.
/**/power_source:
  ros__parameters:
    use_sim_time: true
    start_tolerance: 0.001  # m, how close to the path start the torch must be
    fault: false  # fault injection: a fault is active and arc on is refused
    state_rate: 10.0  # Hz, republish rate of arc_state (stand-alone)
    control_rate: 10.0  # Hz, control periods per second: a process_command is due in each while the arc burns (stand-alone)
    command_watchdog: 5  # control periods in a row with the arc on and no process_command before the arc is turned off (stand-alone; inside cell_sim, cell_sim's command_watchdog applies)

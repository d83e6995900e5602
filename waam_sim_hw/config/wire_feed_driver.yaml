# Parameters of the wire_feed_driver node (ros__parameters; SI units). Loaded with
# --params-file; every key is declared with its range by the node.
/**/wire_feed_driver:
  ros__parameters:
    use_sim_time: true
    min_rate: 0.0212  # m/s, slowest wire feed the feeder applies
    max_rate: 0.1058  # m/s, fastest wire feed the feeder applies
    quantisation_step: 0.0001  # m/s, setpoint resolution (0: none)
    control_rate: 10.0  # Hz, rate of wire feed setpoints and reports
    reject_commands: false  # fault injection: ignore every command (hold)
    command_watchdog: 5  # control periods in a row with the arc on and no process_command before the wire is stopped (stand-alone; inside cell_sim, cell_sim's command_watchdog applies)

# Parameters of the robot_streaming node (ros__parameters; SI units). Loaded with
# --params-file; every key is declared with its range by the node.
/**/robot_streaming:
  ros__parameters:
    use_sim_time: true
    feedback_rate: 250.0  # Hz, rate of joint_states (the robot feedback)
    torch_state_rate: 50.0  # Hz, rate of torch_state (at most feedback_rate)
    path_length: 0.11  # m, layer path length L (a layer plan overrides it)
    max_speed: 0.05  # m/s, fastest torch speed the robot accepts
    acceleration: 0.5  # m/s^2, acceleration limit along the path
    tracking_time_constant: 0.05  # s, first-order speed tracking lag
    runout_length: 0.018  # m, travel past the path end (arc off) so the trailing scanner covers the layer end
    runout_speed: 0.01  # m/s, torch speed of the run-out
    frame_id: 'waam_base'  # frame of the streamed states
    control_rate: 10.0  # Hz, control periods per second: a process_command is due in each while the torch moves under a command (stand-alone)
    command_watchdog: 5  # control periods in a row without a process_command while the torch moves under one before the torch is stopped (stand-alone; inside cell_sim, cell_sim's command_watchdog applies)

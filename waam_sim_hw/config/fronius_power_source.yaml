# Parameters of the fronius_power_source node (ros__parameters; SI units). Loaded with
# --params-file; every key is declared with its range by the node. Host and port name
# the fake (fronius_fake); for a real TPS/i set its IP address and port 502, and check
# the register map (input_start, output_start, register_overrides) against the unit.
/**/fronius_power_source:
  ros__parameters:
    use_sim_time: false  # the power source runs on wall time
    host: '127.0.0.1'  # IP address or host name of the power source (Modbus TCP bus module of the robot interface)
    port: 1502  # TCP port of the Modbus server (502 on the unit; fronius_fake: 1502)
    unit_id: 1  # Modbus unit id
    poll_period: 0.02  # s, one exchange (write the input image, read the output image) per period
    connect_timeout: 0.5  # s, longest wait for a TCP connection
    response_timeout: 0.2  # s, a request not answered within this is a stale link (fault)
    reconnect_min: 0.5  # s, first wait before connecting again after a fault (doubles per failed attempt)
    reconnect_max: 5.0  # s, longest wait between connection attempts
    input_start: 0  # Modbus address of the first word of the input image (robot -> power source)
    output_start: 0  # Modbus address of the first word of the output image (power source -> robot)
    register_overrides: ''  # rows of the register map that differ from core/fronius.py: 'name=word;name=word.bit' (offsets in the image)
    working_mode: 8  # Working mode written with Robot ready (value table of the operating instructions)
    min_rate: 0.0212  # m/s, slowest wire feed setpoint sent (slower is refused)
    max_rate: 0.1058  # m/s, fastest wire feed setpoint sent (faster is refused)
    arc_timeout: 1.0  # s, Welding Start without Arc stable for this long: arc on refused
    arc_loss_timeout: 0.1  # s, Arc stable low for this long while the arc is on: arc lost (fault)
    heartbeat_timeout: 0.0  # s, Heartbeat Powersource unchanged for this long: stale process image (fault; 0: not checked)
    torch_interlock: true  # arc on only with the torch at rest at a layer start (torch_state)
    start_tolerance: 0.001  # m, how close to the path start the torch must be
    arc_off_at_path_end: true  # arc off when torch_state reports the path end (arc_state reason 'path end')
    state_rate: 10.0  # Hz, republish rate of arc_state
    control_rate: 10.0  # Hz, control periods per second: wire_feed_state at each boundary, a process_command due in each while the arc burns
    command_watchdog: 5  # control periods in a row with the arc on and no process_command before the arc is turned off
    lockstep: false  # boundaries from the commands (a simulated cell in lockstep): the one stamped t_k + T once the command stamped t_k has been in force lockstep_window s
    lockstep_window: 0.1  # s (wall), how long a command is in force before the boundary that closes its period (lockstep; 1/control_rate: the feeder at real time)

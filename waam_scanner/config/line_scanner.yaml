# Parameters of the line_scanner node (ros__parameters; SI units). Loaded with
# --params-file; every key is declared with its range by the node.
/**/line_scanner:
  ros__parameters:
    use_sim_time: true
    rate: 250.0  # Hz, line rate (stand-alone; in cell_sim the simulator sets it)
    trailing_offset: 0.015  # m, distance the laser line trails the torch
    n_points: 160  # points per laser line
    half_span: 0.012  # m, half the lateral field of view
    point_noise_std: 2e-05  # m, gaussian noise on every point
    dropout_probability: 0.01  # probability that a point has no return
    outlier_probability: 0.002  # probability that a point is a spike
    seed: 1  # seed of the scanner noise
    frame_id: 'line_scanner'  # frame of the laser line
    reliable: true  # publish reliably (the simulator does, so that no line is lost and builds are reproducible); a sensor stream is best effort otherwise
    test_wall_height: 0.0018  # m, stand-alone only: height of the static test wall
    test_wall_width: 0.0052  # m, stand-alone only: width of the static test wall
    fault: 'none'  # fault injection (tests): none, blackout, nan_heights, inf_points, empty, unsorted, oversized, duplicate, reorder
    fault_sequence: ''  # fault injection (tests): comma-separated faults, one per layer from fault_layer on ('': fault alone)
    fault_layer: 0  # layer of the injected fault
    fault_start: 3.0  # s after the first line of that layer
    fault_duration: 1.0  # s the fault lasts

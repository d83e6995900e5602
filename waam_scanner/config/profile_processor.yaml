# Parameters of the profile_processor node (ros__parameters; SI units). Loaded with
# --params-file; every key is declared with its range by the node.
/**/profile_processor:
  ros__parameters:
    use_sim_time: true
    control_rate: 10.0  # Hz, rate of bead_geometry (one per control period)
    min_valid_profiles: 5  # valid lines a period needs for a valid measurement
    max_points: 4096  # lines with more points are refused as oversized
    bin_width: 0.0005  # m, path bin of the recorded layer surface
    reliable_input: false  # subscribe to line_profile reliably (only matches a scanner that publishes reliably, as the simulator does)
    gap_warning: 0.2  # s, a longer pause between two lines of a layer is reported
    burst_limit: 100  # lines already queued that one callback works off after the line it was called for (0: one line per executor round)
    flush_delay: 0.2  # s, how long after a period ends its geometry is published when no newer line arrives

# Parameters of the build_sequencer node (ros__parameters; SI units). Loaded with
# --params-file; every key is declared with its range by the node.
/**/build_sequencer:
  ros__parameters:
    use_sim_time: true
    strategy: 'baseline'  # strategy when the goal names none
    length: 0.11  # m, wall length L
    target_width: 0.0052  # m, w*
    target_height: 0.05  # m, total wall height H
    layer_height: 0.0018  # m, nominal dh* per layer
    n_layers: 25  # layers to print at most (0: until the target height)
    dwell: 45.0  # s, inter-layer wait on the node clock
    grid_step: 0.0005  # m, path grid of the layer plan
    layer_reference_gain: 0.25  # share of the wall's lag behind the plan a layer's target height takes on each layer (0: the plan h^(i)*, the paper; 1: one layer height on top of the wall as laid; between: a lag the controller closes fades, one it cannot close moves the reference)
    edge_exclusion: 0.005  # m, excluded at each end for the *_ex SDs
    pause_sim_during_finetune: true  # hold the sim clock while fine-tuning (sim only)
    layer_timeout: 600.0  # s (wall), longest a layer may take before abort
    last_geometry_wait: 2.0  # s (wall), longest wait after a layer for the bead geometry of its last period before the layer is recorded without it
    service_timeout: 60.0  # s (wall), longest wait for a service answer
    finetune_layers: 2  # layers the fine-tuning uses
    state_file: ''  # JSON file where the build state is kept after every layer; a restarted sequencer given the same build_id resumes from it ("": off)
    control_rate: 10.0  # Hz, control periods per second (layer starts on a period boundary)
    stop_on_recorder_error: false  # abort the build when the bag recorder reports a write error (false: the build goes on, the recorder resumes in a new bag)
    end_program: 'off'  # end programs, the start program at every arc on and the crater fill at every arc off: off, fixed (start_factor and crater_fill_time at both ends) or learned layer to layer from the measured heights (core.ends)
    crater_fill_time: 0.0  # s, t_cf: the robot program holds the torch at the path end this long with the arc on before the run-out (the first layer's when learned)
    crater_fill_time_max: 3.0  # s, longest crater fill (the arc-on time at rest; 0: no crater fill)
    crater_fill_feed_ratio: 1.0  # v_W of the fill over the layer's last commanded v_W (the controller holds it at v_W,min or above)
    crater_fill_max_change: 0.5  # s, largest change of t_cf from one layer to the next at the same end
    start_factor: 1.0  # m_s, v_T multiplier at the arc-on point (> 1: less deposit at the start), the first layer's when learned
    start_factor_range: [0.5, 2.0]  # [min, max] of m_s (min <= 1 <= max)
    start_length: 0.008  # m, travel over which the multiplier returns to 1
    end_zone: 0.005  # m, length at each wall end the learner measures
    end_learning_gain: 0.5  # learning gain of the start program
    end_level_gain: 0.5  # share of an end's height step removed per layer
    start_factor_max_change: 0.15  # largest change of m_s from one layer to the next at the same end
    interpass_temperature: 0.0  # degC; > 0: the interpass wait (each layer after the first starts when the interpass_temperature reading at its start point is at or below this, and the goal's dwell is not used); 0: the fixed dwell
    interpass_dwell: [10.0, 300.0]  # s, [least, longest] wait between layers under the interpass wait

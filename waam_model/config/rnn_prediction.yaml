# Parameters of the rnn_prediction node (ros__parameters; SI units). Loaded with
# --params-file; every key is declared with its range by the node.
/**/rnn_prediction:
  ros__parameters:
    use_sim_time: true
    model_path: ''  # model file (.pt with its .json); "": the shipped size-16 RNN
    state_reset: 'layer_start'  # model state at arc on: zero (paper) or kept
    nominal_input: [0.0075, 0.0635]  # m/s, [v_T, v_W] assumed before the first command of a layer
    control_rate: 10.0  # Hz, control periods per second
    command_wait: 0.0  # s (wall), how long a boundary waits for the command of period k-1 before the state advances with the previous torch speed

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
    prediction_horizon: [1, 1]  # periods, [N_dh, N_w]: each output predicted N periods ahead with the input held ([1, 1]: one step, the paper; 0: from the model's step response)
    layer_start_input: 'model'  # input a layer starts from: the model inverted for the layer's mean targets, or nominal_input (the paper)
    input_min: [0.002, 0.0212]  # m/s, lower bounds of [v_T, v_W] for the layer start input (the controller's input_min)
    input_max: [0.015, 0.1058]  # m/s, upper bounds of [v_T, v_W] for the layer start input (the controller's input_max)
    layer_start_regularisation: 0.1  # weight of the distance from nominal_input (relative to the input box) against relative output errors when the layer start input is found (0: the exact inverse)
    max_layer_height_target: 0.004  # m, cap on the mean dh target the layer start input is found for (the controller's)

# The geometry controller tuned in simulation for the shipped size-16 RNN on the default
# simulated cell, as the paper tuned its parameters for its model. Every value of the
# paper's Table is kept (Lambda, rate limits, bounds, alpha, targets); the two settings the
# Table does not give are set here:
# - W = diag(1, 0.3): with W = I the one-step QP, which moves v_T much more than v_W,
#   follows the width, and the width answers v_T through the wall temperature with a lag of
#   ~2 s: the controller and the model ring (v_T swings 3.3 mm/s for ~15 s against the
#   model alone, `waam offline`) and the height is left to the baseline's drift. With the
#   width weighted 0.3 the loop settles in ~5 s and the height is what it regulates.
# - vpd_band = [5, 13] (v_W / v_T; u* has 8.5): without it a fine-tuned model that is
#   wrong far from u* can chase the height down to v_T = 2 mm/s at constant v_W, a VPD of
#   32 and an 8 mm wide bead (measured in one RNN-adaptive build, seed 1, when the adapter
#   fine-tuned every weight; it now fits the output offset by default, model_adapter.yaml).
# Use the folder with --params-dir, e.g.
#   waam experiment --params-dir install/waam_controller/share/waam_controller/config/tuned
# Measured figures: README, "Controller results".
# Parameters of the geometry_controller node (ros__parameters; SI units). Loaded with
# --params-file; every key is declared with its range by the node.
geometry_controller:
  ros__parameters:
    use_sim_time: true
    strategy: 'rnn'  # strategy used when the layer plan names none
    regularisation: [0.01, 0.1]  # Lambda = diag(l_vT, l_vW), dimensionless
    weights: [1.0, 0.3]  # W = diag(w_dh, w_w), dimensionless (tuned; the paper gives none)
    max_increment: [0.002, 0.00423]  # m/s, |u_k - u_{k-1}| limit per step
    input_min: [0.002, 0.0212]  # m/s, lower bounds of [v_T, v_W]
    input_max: [0.015, 0.1058]  # m/s, upper bounds of [v_T, v_W]
    step_size: 0.3  # alpha of u_k = u_{k-1} + alpha du
    control_rate: 10.0  # Hz, control periods per second
    target: [0.0018, 0.0052]  # m, nominal [dh*, w*] (the plan overrides w*)
    nominal_input: [0.0075, 0.0635]  # m/s, u* = [v_T*, v_W*]
    vpd_band: [5.0, 13.0]  # v_W/v_T band [min, max] kept by the QP ([0, 0]: off; tuned)
    fallback: 'hold'  # what a fault falls back to
    loglog_path: ''  # log-log coefficients (JSON); "": the shipped ones
    max_layer_height_target: 0.004  # m, cap on dh* per step
    prediction_timeout: 0.05  # s (wall), wait for the prediction of a period
    first_prediction_timeout: 1.0  # s (wall), period 0 of a layer, while a model is announced
    qp_max_iterations: 4000  # OSQP iteration cap per solve (a cap of 1 makes every solve end unsolved: fault injection)

# The geometry controller tuned in simulation for the shipped size-16 RNN (trained on the
# tall-wall campaign) on the default simulated cell, as the paper tuned its parameters for
# its model. Every value of the paper's Table is kept (Lambda, rate limits, bounds, alpha,
# targets); the one setting the Table does not give is set here:
# - W = diag(1, 2): with W = I the one-step QP trades the dh error against the w error, and
#   on the hot half of a 25-layer build, where the wall is short of height, it gives the
#   width away: from layer 13 the plain RNN slows to v_T ~ 4 mm/s and lays 7.6 mm beads
#   for w* = 5.2 mm (12 of 25 layers wider than 7 mm). With the width weighted 2 no layer
#   is wider than 7 mm, and in process (`waam offline`, seeds 0 / 1 / 2) the height SD
#   falls from 0.31 to 0.28-0.29 mm and the width SD from 0.37 to 0.20-0.22 mm; the wall
#   ends 41.1 mm high instead of 44.1 (target 45.0; the baseline 40.6).
# The VPD band stays off: with W = diag(1, 2) it added 0.015 mm of height SD (seed 0).
# (The previous tuned file, W = diag(1, 0.3) and a VPD band [5, 13], was chosen for the
# previous, cold-wall model; with the shipped model it widens 17 layers beyond 7 mm.)
# Use the folder with --params-dir, e.g.
#   waam experiment --params-dir install/waam_controller/share/waam_controller/config/tuned
# Measured figures: docs/RESULTS.md.
# Parameters of the geometry_controller node (ros__parameters; SI units). Loaded with
# --params-file; every key is declared with its range by the node.
/**/geometry_controller:
  ros__parameters:
    use_sim_time: true
    strategy: 'rnn'  # strategy used when the layer plan names none
    regularisation: [0.01, 0.1]  # Lambda = diag(l_vT, l_vW), dimensionless
    weights: [1.0, 2.0]  # W = diag(w_dh, w_w), dimensionless (tuned; the paper gives none)
    input_prior: [0.0, 0.0]  # rho = [rho_vT, rho_vW], mm^2: cost of an input one box width from nominal_input (0: off, the paper's QP)
    max_increment: [0.002, 0.00423]  # m/s, |u_k - u_{k-1}| limit per step
    input_min: [0.002, 0.0212]  # m/s, lower bounds of [v_T, v_W]
    input_max: [0.015, 0.1058]  # m/s, upper bounds of [v_T, v_W]
    step_size: 0.3  # alpha of u_k = u_{k-1} + alpha du
    control_rate: 10.0  # Hz, control periods per second
    target: [0.0018, 0.0052]  # m, nominal [dh*, w*] (the plan overrides w*)
    nominal_input: [0.0075, 0.0635]  # m/s, u* = [v_T*, v_W*]
    vpd_band: [0.0, 0.0]  # v_W/v_T band [min, max] kept by the QP ([0, 0]: off)
    fallback: 'hold'  # what a fault falls back to
    loglog_path: ''  # log-log coefficients (JSON); "": the shipped ones
    max_layer_height_target: 0.004  # m, cap on dh* per step
    prediction_timeout: 0.05  # s (wall), wait for the prediction of a period
    first_prediction_timeout: 1.0  # s (wall), period 0 of a layer, while a model is announced
    observer_gain: [0.0, 0.0]  # in-layer measurement feedback on [dh, w]: weight of each new bead_geometry in the model-error estimate (0: off, the paper's controller)
    feedforward_gain: 0.0  # rnn_adaptive: learning gain of the path correction profile per direction (0: off)
    feedforward_resolution: 0.002  # m, bin width of that profile
    feedforward_zone: 0.0  # m, learn the profile only this close to a wall end (0: the whole path)
    max_correction: [0.0015, 0.002]  # m, bound on each correction [dh, w]
    qp_max_iterations: 4000  # OSQP iteration cap per solve (a cap of 1 makes every solve end unsolved: fault injection)

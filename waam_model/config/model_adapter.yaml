# Parameters of the model_adapter node (ros__parameters; SI units). Loaded with
# --params-file; every key is declared with its range by the node.
/**/model_adapter:
  ros__parameters:
    use_sim_time: true
    model_path: ''  # initial model file; "": the shipped size-16 RNN
    version_dir: 'runs/models'  # folder where every fine-tuned version is kept
    n_layers: 2  # how many most recent layers to fine-tune on (build_sequencer finetune_layers asks for it per request)
    scope: 'offset'  # what fine-tuning changes: "offset" (the output offset d of y = C x + d), "output" (C and d) or "all" (every weight)
    regularisation: 200.0  # lambda of ||theta - theta_i||^2 (with the offset: the update is the layer mean residual times n / (n + lambda N); 200 takes about 0.5 % of it per layer, chosen on the plant panel: larger updates made the walls rougher)
    epochs: 150  # Adam steps per fine-tuning
    learning_rate: 0.003  # Adam learning rate
    holdout_fraction: 0.25  # fraction at the end of each layer held out for the acceptance test
    max_sensitivity_ratio: 2.0  # reject a version whose median input Jacobian over the layer differs in sign from the initial model's or by more than this factor (0: off)
    max_seconds: 20.0  # s, wall-time cap of one fine-tuning
    seed: 0  # seed of the fine-tuning
    threads: 1  # torch CPU threads

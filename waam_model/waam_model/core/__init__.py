"""ROS-free numeric core of waam_model: learned process models, training, fine-tuning,
the log-log baseline, model/data files and the NumPy per-tick predictor.

Units throughout: inputs ``[v_T, v_W]`` in m/s, outputs ``[dh, w]`` in m.
"""

import importlib

# Imported on first use (PEP 562), so that a node needing only the log-log model or the
# dataset helpers never imports torch (the controller's memory stays that of numpy).
# The fine-tuning function is `waam_model.core.finetune.finetune`: importing a submodule
# binds its name on the package, so a function of the same name cannot live here lazily.
_WHERE = {
    'Batch': 'training',
    'CSV_COLUMNS': 'dataset',
    'Dataset': 'dataset',
    'FineTuneResult': 'finetune',
    'LogLogModel': 'loglog',
    'ModelFileError': 'io',
    'OnlinePredictor': 'fastpath',
    'ProcessModel': 'models',
    'STRUCTURES': 'models',
    'Sequence': 'dataset',
    'TrainResult': 'training',
    'agreement': 'fastpath',
    'compute_normalisation': 'dataset',
    'constant_input_response': 'analysis',
    'evaluate': 'training',
    'fingerprint': 'dataset',
    'check_sequences': 'apply',
    'fit_sequences': 'loglog',
    'holdout_masks': 'finetune',
    'identity_normalisation': 'models',
    'load_dataset': 'dataset',
    'load_model': 'io',
    'make_model': 'models',
    'make_synthetic': 'dataset',
    'masked_mse': 'training',
    'model_paths': 'io',
    'pad_batch': 'dataset',
    'predict_sequences': 'training',
    'prepare_sequences': 'apply',
    'random_inputs': 'fastpath',
    'read_csv': 'dataset',
    'read_metadata': 'io',
    'regularisation_distance': 'finetune',
    'save_dataset': 'dataset',
    'save_model': 'io',
    'select': 'dataset',
    'settling_step': 'analysis',
    'simulate': 'models',
    'spectral_radius_along': 'analysis',
    'split_by_group': 'dataset',
    'split_keys': 'dataset',
    'state_norms': 'analysis',
    'synthetic_plant': 'dataset',
    'time_per_step': 'fastpath',
    'train': 'training',
    'write_csv': 'dataset',
}


def __getattr__(name):
    mod = _WHERE.get(name)
    if mod is None:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    value = getattr(importlib.import_module(f'.{mod}', __name__), name)
    globals()[name] = value
    return value


__all__ = [
    'agreement', 'Batch', 'check_sequences', 'compute_normalisation', 'constant_input_response', 'CSV_COLUMNS',
    'Dataset', 'evaluate', 'FineTuneResult', 'fingerprint', 'fit_sequences',
    'holdout_masks', 'identity_normalisation', 'load_dataset', 'load_model', 'LogLogModel',
    'make_model', 'make_synthetic', 'masked_mse', 'model_paths', 'ModelFileError',
    'OnlinePredictor', 'pad_batch', 'predict_sequences', 'prepare_sequences', 'ProcessModel',
    'random_inputs',
    'read_csv', 'read_metadata', 'regularisation_distance', 'save_dataset', 'save_model',
    'select', 'Sequence', 'settling_step', 'simulate', 'spectral_radius_along', 'split_by_group',
    'split_keys', 'state_norms', 'STRUCTURES', 'synthetic_plant', 'time_per_step', 'train',
    'TrainResult', 'write_csv',
]

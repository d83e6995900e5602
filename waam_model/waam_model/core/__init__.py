"""ROS-free numeric core of waam_model: learned process models, training, fine-tuning,
the log-log baseline, model/data files and the NumPy per-tick predictor.

Units throughout: inputs ``[v_T, v_W]`` in m/s, outputs ``[dh, w]`` in m.
"""

from .analysis import constant_input_response, settling_step, spectral_radius_along, state_norms
from .dataset import (compute_normalisation, CSV_COLUMNS, Dataset, fingerprint, load_dataset,
                      make_synthetic, pad_batch, read_csv, save_dataset, select, Sequence,
                      split_by_group, split_keys, synthetic_plant, write_csv)
from .fastpath import agreement, OnlinePredictor, random_inputs, time_per_step
from .finetune import finetune, FineTuneResult, holdout_masks, regularisation_distance
from .io import load_model, model_paths, ModelFileError, read_metadata, save_model
from .loglog import fit_sequences, LogLogModel
from .models import (identity_normalisation, make_model, ProcessModel, simulate,
                     STRUCTURES)
from .training import Batch, evaluate, masked_mse, predict_sequences, train, TrainResult

__all__ = [
    'agreement', 'Batch', 'compute_normalisation', 'constant_input_response', 'CSV_COLUMNS',
    'Dataset', 'evaluate', 'finetune', 'FineTuneResult', 'fingerprint', 'fit_sequences',
    'holdout_masks', 'identity_normalisation', 'load_dataset', 'load_model', 'LogLogModel',
    'make_model', 'make_synthetic', 'masked_mse', 'model_paths', 'ModelFileError',
    'OnlinePredictor', 'pad_batch', 'predict_sequences', 'ProcessModel', 'random_inputs',
    'read_csv', 'read_metadata', 'regularisation_distance', 'save_dataset', 'save_model',
    'select', 'Sequence', 'settling_step', 'simulate', 'spectral_radius_along', 'split_by_group',
    'split_keys', 'state_norms', 'STRUCTURES', 'synthetic_plant', 'time_per_step', 'train',
    'TrainResult', 'write_csv',
]

"""`waam train --closed-loop-check LAYERS`: a model judged by how it controls.

After training, the model builds a wall of LAYERS layers in process as RNN-adaptive on the
default plant with the installed settings (`waam_tools.offline.installed_params`), beside
the constant-input baseline and, for a model with context inputs, beside a model with the
paper's inputs (v_T, v_W) trained on the same split with the same settings. A context
model passes when its height SD and its width SD are each at most the paper-input
model's; a paper-input model when its height SD + width SD is below the baseline's. A
model that does not pass is written but marked not fit for control
(`control_check.fit_for_control` in its metadata), as one whose sensitivity signs fail.
Only a model of both outputs on both inputs (data of a simulated cell) can be checked so.
"""
from typing import Optional

from waam_model.core import compute_normalisation, make_model, train
from waam_model.core.context import PAPER_INPUTS

#: The plant of the check (`waam offline`'s default).
PLANT = 'waam_sim_hw.core.plant:ThinWallPlant'


def checkable(model) -> Optional[str]:
    """Why `model` cannot be checked in closed loop on the simulated cell, or None."""
    if not all(model.outputs_active) or not all(model.identified[:2]):
        return ('the closed-loop check needs a model of dh and w on v_T and v_W (data of '
                'the simulated cell): this one predicts %s from %s'
                % (', '.join(n for n, a in zip(('dh', 'w'), model.outputs_active) if a),
                   ', '.join(n for n, a in zip(('v_T', 'v_W'), model.identified) if a)))
    return None


def closed_loop_check(model, train_seqs, val_seqs, layers: int, train_options: dict,
                      loglog=None) -> dict:
    """The check's figures (SDs in m) and its verdict ``passed`` (False for a NaN SD: its
    comparisons fail); `train_options` are `core.training.train`'s keyword arguments for
    the paper-input model."""
    from waam_sim_hw.core.protocol import load_plant
    from waam_tools.core.closed_loop import simulate_build
    from waam_tools.offline import build_options, installed_params

    cfg, fb, popts = build_options(installed_params())

    def run(strategy, m):
        res = simulate_build(strategy, cfg, model=m, loglog=loglog, n_layers=layers, seed=0,
                             plant=load_plant(PLANT), feedback=fb, **popts)
        return {'height_sd': res.summary['mean_height_sd'],
                'width_sd': res.summary['mean_width_sd']}

    out = {'layers': int(layers), 'plant': PLANT, 'strategy': 'rnn_adaptive',
           'baseline': run('baseline', None), 'model': run('rnn_adaptive', model)}
    mine = out['model']
    if tuple(model.inputs) != tuple(PAPER_INPUTS):
        ref = make_model(model.structure, model.size,
                         compute_normalisation(train_seqs, PAPER_INPUTS),
                         seed=train_options.get('seed', 0), narx_hidden=model.narx_hidden,
                         inputs=PAPER_INPUTS)
        train(ref, train_seqs, val_seqs, **train_options)
        out['paper_inputs'] = other = run('rnn_adaptive', ref)
        out['passed'] = bool(mine['height_sd'] <= other['height_sd']
                             and mine['width_sd'] <= other['width_sd'])
        out['against'] = 'paper_inputs'
    else:
        base = out['baseline']
        out['passed'] = bool(mine['height_sd'] + mine['width_sd']
                             < base['height_sd'] + base['width_sd'])
        out['against'] = 'baseline'
    return out

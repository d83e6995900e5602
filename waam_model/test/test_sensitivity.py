"""Sensitivity signs: how often a model's d y / d u has the process's signs."""
import numpy as np
import pytest
import torch

from waam_model.core import compute_normalisation, make_model, make_synthetic, train
from waam_model.core.analysis import PRIOR_SIGNS, sensitivity_signs

torch.set_num_threads(1)


@pytest.fixture(scope='module')
def fitted():
    seqs = make_synthetic(16, 80, seed=3)
    model = make_model('rnn', 6, compute_normalisation(seqs), seed=0)
    train(model, seqs, epochs=300, lr=1e-2, progress=False)
    return model, make_synthetic(4, 80, seed=9)


def test_a_model_of_the_process_has_its_signs(fitted):
    model, val = fitted
    out = sensitivity_signs(model, val)
    assert out['samples'] == 4 * 80
    assert {'dh/v_T', 'dh/v_W', 'w/v_T', 'w/v_W'} <= set(out)
    assert out['dh/v_T'] > 0.95 and out['w/v_W'] > 0.95, out


def test_flipped_sensitivities_are_caught(fitted):
    """With the output layer negated every sensitivity flips: the shares become their
    complements and the model is not fit for control."""
    model, val = fitted
    good = sensitivity_signs(model, val)
    bad_model = model.copy()
    with torch.no_grad():
        bad_model.out.weight.neg_()
    bad = sensitivity_signs(bad_model, val)
    assert not bad['fit_for_control']
    for key in ('dh/v_T', 'dh/v_W', 'w/v_T', 'w/v_W'):
        assert bad[key] == pytest.approx(1.0 - good[key], abs=1e-9), key
    assert PRIOR_SIGNS.tolist() == [[-1.0, 1.0], [-1.0, 1.0]]


def test_an_input_the_model_did_not_identify_is_not_judged():
    seqs = make_synthetic(6, 60, seed=1)
    for q in seqs:
        q.u[:, 1] = 0.07
    model = make_model('rnn', 4, compute_normalisation(seqs), seed=0)
    out = sensitivity_signs(model, seqs)
    assert 'dh/v_W' not in out and 'w/v_W' not in out and 'dh/v_T' in out
    with pytest.raises(ValueError):
        sensitivity_signs(model, [])
    assert np.isfinite(out['dh/v_T'])

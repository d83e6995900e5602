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


@pytest.mark.parametrize('structure', ['rnn', 'gru'])
def test_the_training_jacobian_is_the_controllers(structure):
    """`input_jacobian_norm` (the sensitivity the prior trains) is the J the online
    predictor hands the QP, rescaled to normalised units."""
    from waam_model.core.fastpath import OnlinePredictor
    from waam_model.core.training import Batch
    seqs = make_synthetic(3, 30, seed=3)
    model = make_model(structure, 5, compute_normalisation(seqs), seed=1)
    batch = Batch(model, seqs)
    jac = model.input_jacobian_norm(batch.un, model.hidden_norm(batch.un)).detach().numpy()
    scale = model.u_std.numpy()[None, :2] / model.y_std.numpy()[:, None]
    pred = OnlinePredictor.from_model(model)
    q = seqs[2]
    pred.reset()
    for k in range(len(q)):
        _, j_si = pred.predict(q.u[k])
        pred.advance(q.u[k])
        np.testing.assert_allclose(j_si * scale, jac[2, k], atol=1e-6)


def test_the_prior_turns_a_wrong_sensitivity_around():
    """Data in which more wire lays a lower bead (the wrong sign): trained on the MSE alone
    the model learns d dh / d v_W < 0; with the prior it keeps the process's sign, and its
    penalty is then (near) zero."""
    from waam_model.core.training import Batch, sensitivity_penalty
    seqs = make_synthetic(12, 60, seed=5)
    for q in seqs:
        q.y[:, 0] = 2e-3 - 0.02 * (q.u[:, 1] - 0.05)     # dh falls with v_W
    norm = compute_normalisation(seqs)
    plain = make_model('rnn', 6, norm, seed=0)
    train(plain, seqs, epochs=300, lr=1e-2, progress=False)
    prior = make_model('rnn', 6, norm, seed=0)
    train(prior, seqs, epochs=300, lr=1e-2, progress=False, sensitivity_prior=100.0)
    assert sensitivity_signs(plain, seqs)['dh/v_W'] < 0.05
    assert sensitivity_signs(prior, seqs)['dh/v_W'] > 0.95
    batch = Batch(prior, seqs)
    with torch.no_grad():
        pen = [float(sensitivity_penalty(m, batch.un, m.hidden_norm(batch.un), batch))
               for m in (plain, prior)]
    assert pen[1] < 0.1 * pen[0], pen


def test_the_prior_is_refused_where_it_cannot_train():
    seqs = make_synthetic(2, 20, seed=1)
    for structure in ('lstm', 'narx'):
        model = make_model(structure, 3, compute_normalisation(seqs), seed=0)
        with pytest.raises(ValueError, match='sensitivity prior'):
            train(model, seqs, epochs=1, progress=False, sensitivity_prior=1.0)
    model = make_model('rnn', 3, compute_normalisation(seqs), seed=0)
    for bad in (-1.0, float('nan'), float('inf')):
        with pytest.raises(ValueError, match='sensitivity_prior'):
            train(model, seqs, epochs=1, progress=False, sensitivity_prior=bad)

"""Regularised adaptive fine-tuning with hold-out acceptance."""

from pathlib import Path
import sys

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from waam_model.core.finetune import finetune  # noqa: E402
from waam_model.core import (compute_normalisation, holdout_masks,  # noqa: E402
                             make_model, make_synthetic, regularisation_distance, Sequence,
                             train)

torch.set_num_threads(1)


@pytest.fixture(scope='module')
def pretrained():
    seqs = make_synthetic(12, 100, seed=0)
    m = make_model('rnn', 8, compute_normalisation(seqs), seed=0)
    train(m, seqs, epochs=150, lr=1e-2, progress=False)
    return m


@pytest.fixture(scope='module')
def drifted_layer():
    # the process has drifted: 15 % more deposit than in the offline data
    return make_synthetic(1, 150, seed=5, gain=1.15)


def _params(m):
    return [p.detach().clone() for p in m.parameters()]


def test_finetune_improves_and_is_accepted(pretrained, drifted_layer):
    before = _params(pretrained)
    res = finetune(pretrained, drifted_layer)
    print(f'\nfinetune: {res.reason}, {res.seconds:.3f} s, distance {res.distance:.3f}')
    assert res.accepted and res.model_new is not pretrained
    assert res.err_new < 0.5 * res.err_old
    assert res.fit_mse[-1] < 0.3 * res.fit_mse[0] and res.loss[-1] < res.loss[0]
    assert res.n_holdout > 0 and res.n_fit > 2 * res.n_holdout
    # the old model is untouched
    assert all(torch.equal(a, b) for a, b in zip(before, _params(pretrained)))
    assert res.distance == pytest.approx(regularisation_distance(res.model_new, pretrained))


def test_regulariser_shrinks_distance(pretrained, drifted_layer):
    dists = [finetune(pretrained, drifted_layer, lam=lam, epochs=60).distance
             for lam in (0.0, 1e-3, 1e-1, 10.0)]
    print('\ndistance vs lam:', ['%.4f' % d for d in dists])
    assert all(b <= a for a, b in zip(dists, dists[1:])), dists
    assert dists[-1] < 0.5 * dists[0]


def test_bad_update_is_rejected(pretrained, drifted_layer):
    q = drifted_layer[0]
    n_fit = int(holdout_masks([q], 0.25, len(q))[0].sum())
    y = q.y.copy()
    y[:n_fit] = 1.6 * y[:n_fit][::-1]  # mislabelled fit part, clean hold-out
    bad = Sequence(q.build, q.layer, q.direction, q.s, q.u, y)
    before = _params(pretrained)
    res = finetune(pretrained, [bad])
    assert not res.accepted and res.model_new is pretrained
    assert res.err_new > res.err_old and 'rejected' in res.reason
    assert res.candidate is not None and res.candidate is not pretrained
    assert all(torch.equal(a, b) for a, b in zip(before, _params(pretrained)))


def test_holdout_outputs_do_not_leak(pretrained, drifted_layer):
    q = drifted_layer[0]
    y = q.y.copy()
    y[-10:] *= 3.0  # change only held-out outputs
    other = Sequence(q.build, q.layer, q.direction, q.s, q.u, y)
    a = finetune(pretrained, [q], epochs=20)
    b = finetune(pretrained, [other], epochs=20)
    assert a.loss == b.loss and a.distance == b.distance
    assert a.err_old != b.err_old


def test_holdout_masks_tail():
    seqs = make_synthetic(3, 40)
    seqs.append(Sequence('x', 9, 1, [0.0], [[0.008, 0.07]], [[0.001, 0.005]]))
    fit, hold = holdout_masks(seqs, 0.25, 40)
    assert not np.any(fit & hold)
    assert fit[0, :30].all() and hold[0, 30:].all() and not hold[0, :30].any()
    assert fit[3, 0, 0] and not hold[3].any() and not fit[3, 1:].any()


def test_finetune_runs_every_epoch_size16_rnn():
    """All epochs run (no early stop without max_seconds). Its time is a benchmark figure
    (`waam bench`, finetune), not asserted here."""
    seqs = make_synthetic(4, 150, seed=1)
    m = make_model('rnn', 16, compute_normalisation(seqs), seed=0)
    res = finetune(m, seqs[1:2])
    print(f'\nfinetune size-16 RNN, 150 samples, {len(res.loss)} epochs: {res.seconds:.3f} s')
    assert len(res.loss) == len(res.fit_mse) == 100


def test_regularisation_distance():
    a = make_model('gru', 3, seed=0)
    b = make_model('gru', 3, seed=0)
    assert regularisation_distance(a, b) == 0.0
    with torch.no_grad():
        b.out.bias.add_(torch.tensor([3.0, 4.0]))
    assert regularisation_distance(a, b) == pytest.approx(5.0)
    with pytest.raises(ValueError):
        regularisation_distance(a, make_model('rnn', 3))


def test_argument_checks(pretrained, drifted_layer):
    with pytest.raises(ValueError):
        finetune(pretrained, [])
    with pytest.raises(ValueError):
        finetune(pretrained, drifted_layer, holdout_frac=1.0)
    with pytest.raises(ValueError):
        finetune(pretrained, drifted_layer, lam=-1.0)


def test_accepted_update_round_trips_as_new_version(tmp_path, pretrained, drifted_layer):
    from waam_model.core import fingerprint, load_model, OnlinePredictor, save_model
    res = finetune(pretrained, drifted_layer)
    assert res.accepted
    save_model(pretrained, tmp_path / 'v1', {'version': 1})
    save_model(res.model_new, tmp_path / 'v2',
               {'version': 2, 'parent_version': 1, 'data_fingerprint': fingerprint(drifted_layer),
                'metrics': {'holdout_mse_old': res.err_old, 'holdout_mse_new': res.err_new}})
    m2, meta = load_model(tmp_path / 'v2')
    assert meta['parent_version'] == 1 and meta['metrics']['holdout_mse_new'] == res.err_new
    u = drifted_layer[0].u
    y_a = OnlinePredictor.from_model(m2).simulate(u)
    y_b = OnlinePredictor.from_model(res.model_new).simulate(u)
    assert np.array_equal(y_a, y_b)


def test_median_sensitivity_is_the_one_step_input_jacobian(pretrained, drifted_layer):
    """The median over the layer of d yhat_k / d u_k at fixed state, against finite
    differences of the free-running model (a change of u_k alone changes yhat_k by J_k du)."""
    from waam_model.core import OnlinePredictor
    from waam_model.core.finetune import median_sensitivity
    u = drifted_layer[0].u
    pred = OnlinePredictor.from_model(pretrained)
    y0 = pred.simulate(u)
    eps = 1e-6
    fd = np.empty((len(u), 2, 2))
    for j in range(2):
        for k in range(len(u)):
            up = u.copy()
            up[k, j] += eps
            # only step k: the state after k is not looked at
            pred.reset()
            for i in range(k):
                pred.advance(up[i])
            fd[k, :, j] = (pred.predict(up[k])[0] - y0[k]) / eps
    got = median_sensitivity(pretrained, drifted_layer)
    assert got.shape == (2, 2)
    np.testing.assert_allclose(got, np.median(fd, axis=0), rtol=1e-3, atol=1e-9)
    assert np.all(np.abs(got) > 0)


def test_sensitivity_violations_sign_and_factor():
    from waam_model.core.finetune import sensitivity_violations
    ref = np.array([[-0.02, 0.003], [-0.03, 0.005]])
    assert sensitivity_violations(ref, ref, 2.0) == []
    assert sensitivity_violations(ref, ref * 1.9, 2.0) == []
    assert sensitivity_violations(ref, ref / 1.9, 2.0) == []
    bigger = ref.copy()
    bigger[1, 0] *= 2.5
    (msg,) = sensitivity_violations(ref, bigger, 2.0)
    assert msg.startswith('dw/dv_T') and '2.50 times' in msg
    flipped = ref.copy()
    flipped[0, 1] = -1e-5
    (msg,) = sensitivity_violations(ref, flipped, 100.0)
    assert msg.startswith('ddh/dv_W') and 'sign' in msg
    nan = ref.copy()
    nan[0, 0] = np.nan
    assert len(sensitivity_violations(ref, nan, 2.0)) == 1


def test_sensitivity_rule_rejects_a_candidate_the_hold_out_accepts(pretrained, drifted_layer):
    """Against a reference whose sensitivities have the other sign, a candidate that
    passes the hold-out test is rejected and the old model is kept; with the rule off, or
    against the model itself with a wide factor, the same update is accepted."""
    ref = pretrained.copy()
    with torch.no_grad():
        ref.out.weight.neg_()
    off = finetune(pretrained, drifted_layer)
    assert off.accepted and off.sensitivity_ref is None
    res = finetune(pretrained, drifted_layer, max_sensitivity_ratio=2.0, reference=ref)
    assert not res.accepted and res.model_new is pretrained
    assert res.err_new < res.err_old and 'sensitivities' in res.reason
    assert np.all(np.sign(res.sensitivity_ref) == -np.sign(res.sensitivity_new))
    wide = finetune(pretrained, drifted_layer, max_sensitivity_ratio=100.0)
    assert wide.accepted and wide.sensitivity_new.shape == (2, 2)
    np.testing.assert_allclose(wide.err_new, off.err_new)
    with pytest.raises(ValueError):
        finetune(pretrained, drifted_layer, max_sensitivity_ratio=0.5)


@pytest.mark.parametrize('structure', ['rnn', 'gru', 'lstm', 'narx'])
def test_offset_scope_changes_only_the_output_offset(structure, drifted_layer):
    """scope='offset' moves the output bias alone; for the recurrent structures the input
    Jacobian along the layer is then exactly the old model's, for the NARX (whose own
    predictions feed back) it stays close."""
    from waam_model.core.finetune import median_sensitivity
    seqs = make_synthetic(6, 80, seed=1)
    m = make_model(structure, 4, compute_normalisation(seqs), seed=0)
    train(m, seqs, epochs=40, lr=1e-2, progress=False)
    res = finetune(m, drifted_layer, scope='offset', lam=0.0, epochs=80, lr=1e-2)
    cand = res.candidate
    last = 'lin3.bias' if structure == 'narx' else 'out.bias'
    old, new = dict(m.named_parameters()), dict(cand.named_parameters())
    changed = {k for k in old if not torch.equal(old[k], new[k])}
    assert changed == {last}
    assert res.err_new < res.err_old
    j_old = median_sensitivity(m, drifted_layer)
    j_new = median_sensitivity(cand, drifted_layer)
    if structure == 'narx':
        np.testing.assert_allclose(j_new, j_old, atol=0.1 * np.abs(j_old).max())
    else:
        np.testing.assert_allclose(j_new, j_old, rtol=1e-6, atol=1e-12)
    with pytest.raises(ValueError):
        finetune(m, drifted_layer, scope='weights')


@pytest.mark.parametrize('lam', [0.0, 0.01, 1.0])
def test_offset_of_a_recurrent_model_is_the_minimum_of_the_loss(pretrained, drifted_layer, lam):
    """For rnn/gru/lstm the offset is solved exactly: the gradient of the fit loss with the
    regulariser is zero there, and a larger lam pulls it towards the old offset."""
    from waam_model.core.finetune import holdout_masks
    from waam_model.core.training import Batch, masked_mse
    res = finetune(pretrained, drifted_layer, scope='offset', lam=lam)
    cand = res.candidate
    assert res.loss[-1] < res.loss[0]
    batch = Batch(cand, drifted_layer)
    fit = holdout_masks(drifted_layer, 0.25, batch.un.shape[1])[0]
    fit_b = batch.with_mask(torch.as_tensor(fit, dtype=batch.mask.dtype))
    d0 = pretrained.out.bias.detach()
    bias = cand.out.bias
    loss = masked_mse(cand.forward_norm(batch.un), fit_b) + lam * ((bias - d0) ** 2).sum()
    (grad,) = torch.autograd.grad(loss, [bias])
    assert float(grad.abs().max()) < 1e-5
    assert float((bias.detach() - d0).abs().max()) > 1e-3
    if lam == 1.0:
        near = finetune(pretrained, drifted_layer, scope='offset', lam=0.0).candidate
        assert float((bias.detach() - d0).norm()) < float((near.out.bias.detach() - d0).norm())


@pytest.mark.parametrize('structure', ['gru', 'narx'])
def test_output_scope_changes_only_the_output_layer(structure, drifted_layer):
    """scope='output' moves the last layer's weight and bias, nothing else."""
    seqs = make_synthetic(6, 80, seed=1)
    m = make_model(structure, 4, compute_normalisation(seqs), seed=0)
    train(m, seqs, epochs=40, lr=1e-2, progress=False)
    res = finetune(m, drifted_layer, scope='output', lam=1e-3, epochs=80, lr=1e-2)
    last = 'lin3' if structure == 'narx' else 'out'
    old, new = dict(m.named_parameters()), dict(res.candidate.named_parameters())
    changed = {k for k in old if not torch.equal(old[k], new[k])}
    assert changed == {last + '.weight', last + '.bias'}
    assert res.err_new < res.err_old


@pytest.mark.parametrize('lam', [0.0, 0.01, 1.0])
def test_output_layer_of_a_recurrent_model_is_the_minimum_of_the_loss(pretrained,
                                                                      drifted_layer, lam):
    """For rnn/gru/lstm the output layer is a ridge regression solved exactly: the gradient of
    the fit loss with the regulariser is zero there, and a larger lam stays nearer the old
    layer."""
    from waam_model.core.training import Batch, masked_mse
    res = finetune(pretrained, drifted_layer, scope='output', lam=lam)
    cand = res.candidate
    assert res.loss[-1] < res.loss[0]
    batch = Batch(cand, drifted_layer)
    fit = holdout_masks(drifted_layer, 0.25, batch.un.shape[1])[0]
    fit_b = batch.with_mask(torch.as_tensor(fit, dtype=batch.mask.dtype))
    c0, d0 = pretrained.out.weight.detach(), pretrained.out.bias.detach()
    c, d = cand.out.weight, cand.out.bias
    loss = (masked_mse(cand.forward_norm(batch.un), fit_b)
            + lam * (((c - c0) ** 2).sum() + ((d - d0) ** 2).sum()))
    grads = torch.autograd.grad(loss, [c, d])
    assert max(float(g.abs().max()) for g in grads) < 1e-4
    assert res.distance > 1e-3
    if lam == 1.0:
        near = finetune(pretrained, drifted_layer, scope='output', lam=0.0)
        assert res.distance < near.distance

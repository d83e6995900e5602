"""Offline training (BPTT over padded, masked layers) and evaluation."""

from pathlib import Path
import sys

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from waam_model.core import (compute_normalisation, evaluate, make_model,  # noqa: E402
                             make_synthetic, OnlinePredictor, predict_sequences, Sequence,
                             split_by_group, STRUCTURES, train)

torch.set_num_threads(1)


@pytest.fixture(scope='module')
def data():
    seqs = make_synthetic(20, 60, seed=0, nan_frac=0.05)
    tr, va = split_by_group(seqs, val_frac=0.2, seed=0)
    return tr, va, compute_normalisation(tr)


@pytest.mark.parametrize('structure', STRUCTURES)
def test_each_structure_learns(data, structure):
    tr, va, norm = data
    m = make_model(structure, 8, norm, seed=0)
    before = evaluate(m, va)
    res = train(m, tr, va, epochs=100, lr=1e-2, progress=False, log_every=10)
    after = evaluate(m, va)
    print(f'\n{structure}: loss {res.train_loss[0]:.3f} -> {res.train_loss[-1]:.4f}, '
          f'val {before["mse_norm"]:.3f} -> {after["mse_norm"]:.4f} '
          f'(mae dh {after["mae_dh"] * 1e6:.0f} um, w {after["mae_w"] * 1e6:.0f} um), '
          f'{res.seconds:.2f} s')
    assert len(res.train_loss) == 100
    assert res.train_loss[-1] < 0.3 * res.train_loss[0]
    assert after['mse_norm'] < 0.3 * before['mse_norm']
    assert after['mse_norm'] == pytest.approx(min(res.val_mse), rel=1e-5)
    assert res.best_epoch == res.val_epochs[int(np.argmin(res.val_mse))]
    for key in ('mae_dh', 'mae_w', 'p95_dh', 'p95_w'):
        assert 0 < after[key] < 1e-3  # SI metres, sub-millimetre
    assert after['p95_dh'] >= after['mae_dh']


def test_deterministic_on_cpu(data):
    tr, va, norm = data
    hists = []
    for _ in range(2):
        m = make_model('rnn', 6, norm, seed=1)
        hists.append(train(m, tr, va, epochs=15, progress=False, seed=3, batch_size=5))
    assert hists[0].train_loss == hists[1].train_loss
    assert hists[0].val_mse == hists[1].val_mse


def test_no_validation_keeps_best_train(data):
    tr, _, norm = data
    m = make_model('gru', 4, norm, seed=0)
    res = train(m, tr, epochs=20, lr=1e-2, progress=True, log_every=5)
    assert res.val_mse == [] and res.best_loss <= min(res.train_loss) + 1e-12
    assert evaluate(m, tr)['mse_norm'] == pytest.approx(res.best_loss, rel=1e-5)


def test_narx_teacher_forcing(data):
    tr, va, norm = data
    m = make_model('narx', 3, norm, seed=0)
    res = train(m, tr, va, epochs=60, lr=1e-2, progress=False, teacher_forcing=True)
    assert res.train_loss[-1] < 0.3 * res.train_loss[0]
    assert np.isfinite(evaluate(m, va)['mse_norm'])


def test_padding_and_masking_match_single_sequences(data):
    tr, _, norm = data
    m = make_model('lstm', 5, norm, seed=0)
    # variable lengths: truncate some layers
    seqs = [Sequence(q.build, q.layer, q.direction, q.s[:n], q.u[:n], q.y[:n])
            for q, n in zip(tr[:4], (60, 17, 33, 1))]
    batched = predict_sequences(m, seqs)
    for q, yb in zip(seqs, batched):
        single = OnlinePredictor.from_model(m).simulate(q.u)
        assert yb.shape == (len(q), 2)
        assert np.allclose(yb, single, rtol=1e-5, atol=1e-9)
    # all-NaN layers and NaN cells do not break the loss
    nan_seq = Sequence('x', 0, 1, tr[0].s, tr[0].u, np.full_like(tr[0].y, np.nan))
    res = train(m, seqs + [nan_seq], epochs=3, progress=False)
    assert all(np.isfinite(res.train_loss))


def test_device_handling(data):
    tr, _, norm = data
    m = make_model('rnn', 3, norm, seed=0)
    res = train(m, tr[:3], epochs=2, progress=False, device='auto')
    assert res.device in ('cpu', 'cuda')
    assert m.u_mean.device.type == 'cpu'
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match='CUDA'):
            train(m, tr[:3], epochs=1, progress=False, device='cuda')


def test_bad_inputs(data):
    tr, _, norm = data
    m = make_model('rnn', 3, norm)
    with pytest.raises(ValueError):
        train(m, [], epochs=1, progress=False)
    with pytest.raises(ValueError):
        train(m, tr, epochs=0, progress=False)
    with pytest.raises(ValueError):
        evaluate(m, [])


def test_elman_bptt_gradients_match_autograd():
    from waam_model.core.models import ElmanBPTT
    torch.manual_seed(0)
    x = torch.randn(3, 9, 2, dtype=torch.float64, requires_grad=True)
    rnn = torch.nn.RNN(2, 4, batch_first=True).double()
    params = (rnn.weight_ih_l0, rnn.weight_hh_l0, rnn.bias_ih_l0, rnn.bias_hh_l0)
    assert torch.autograd.gradcheck(lambda x, *p: ElmanBPTT.apply(x, *p), (x, *params))
    g = torch.randn(3, 9, 4, dtype=torch.float64)
    h_ref, _ = rnn(x)
    ref = torch.autograd.grad((h_ref * g).sum(), (x, *params))
    mine = torch.autograd.grad((ElmanBPTT.apply(x, *params) * g).sum(), (x, *params))
    for a, b in zip(ref, mine):
        assert torch.allclose(a, b, rtol=1e-10, atol=1e-12)


def test_progress_into_a_file_is_a_few_frames_not_one_per_epoch(data, monkeypatch):
    """A bar written into a log (stderr not a terminal) redraws at most every
    PROGRESS_FILE_INTERVAL_S, so a short training writes its first and last frame only."""
    import io
    from waam_model.core import training
    tr, va, norm = data
    log = io.StringIO()
    monkeypatch.setattr(training.sys, 'stderr', log)
    m = make_model('rnn', 4, norm, seed=0)
    train(m, tr, va, epochs=300, lr=1e-2, progress=True, log_every=50)
    frames = log.getvalue().count('\r')
    assert 'train rnn' in log.getvalue()
    assert frames <= 4, frames

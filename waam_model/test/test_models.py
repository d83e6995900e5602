"""ProcessModel structure, the NumPy fast path (agreement, Jacobians, timing) and analysis."""

import ast
import copy
from pathlib import Path
import sys

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from waam_model.core import (constant_input_response, make_model, OnlinePredictor,  # noqa: E402
                             spectral_radius_along, state_norms, STRUCTURES)
from waam_model.core.fastpath import agreement, random_inputs, time_per_step  # noqa: E402

torch.set_num_threads(1)

NORM = {'u_mean': [0.008, 0.07], 'u_std': [0.002, 0.015],
        'y_mean': [0.0015, 0.005], 'y_std': [0.0004, 0.001]}
CORE = Path(__file__).resolve().parents[1] / 'waam_model' / 'core'


def test_core_imports_no_ros():
    for f in sorted(CORE.glob('*.py')):
        tree = ast.parse(f.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            for n in names:
                top = n.split('.')[0]
                assert top != 'rclpy' and not top.endswith('_msgs'), f'{f.name} imports {n}'


@pytest.mark.parametrize('structure', STRUCTURES)
def test_forward_shapes_and_units(structure):
    m = make_model(structure, 4, NORM, seed=0)
    u = torch.as_tensor(random_inputs(m, 30, 0), dtype=torch.float32)
    with torch.no_grad():
        y1 = m(u)
        yb = m(torch.stack([u, u]))
    assert y1.shape == (30, 2) and yb.shape == (2, 30, 2)
    assert torch.allclose(yb[0], y1) and torch.allclose(yb[1], y1)
    # outputs live around the SI output normalisation (m), not around 0
    assert abs(float(y1[:, 1].mean()) - NORM['y_mean'][1]) < 10 * NORM['y_std'][1]
    assert set(m.normalisation()) == {'u_mean', 'u_std', 'u_active', 'y_mean', 'y_std',
                                      'y_active'}
    assert {'u_mean', 'u_std', 'y_mean', 'y_std'} <= set(m.state_dict())


def test_make_model_seeded_and_rng_untouched():
    torch.manual_seed(123)
    before = torch.rand(1)
    torch.manual_seed(123)
    a = make_model('gru', 5, NORM, seed=7)
    after = torch.rand(1)
    assert torch.equal(before, after)
    b = make_model('gru', 5, NORM, seed=7)
    c = make_model('gru', 5, NORM, seed=8)
    for k, v in a.state_dict().items():
        assert torch.equal(v, b.state_dict()[k])
    assert not all(torch.equal(v, c.state_dict()[k]) for k, v in a.state_dict().items())


def test_invalid_arguments():
    with pytest.raises(ValueError):
        make_model('tcn', 4)
    with pytest.raises(ValueError):
        make_model('rnn', 0)
    with pytest.raises(ValueError):
        make_model('rnn', 4, norm={'u_mean': [0, 0], 'u_std': [0, 1],
                                   'y_mean': [0, 0], 'y_std': [1, 1]})


def test_narx_teacher_forcing_matches_simulation_on_own_outputs():
    m = make_model('narx', 3, NORM, seed=0).double()
    u = torch.as_tensor(random_inputs(m, 40, 1), dtype=torch.float64)
    y_sim = m(u)
    # feeding its own predictions as "measurements" must reproduce the free run
    y_tf = m(u, y_teacher=y_sim)
    assert torch.allclose(y_sim, y_tf, atol=1e-12)


@pytest.mark.parametrize('structure', STRUCTURES)
@pytest.mark.parametrize('size', [1, 3, 16])
def test_fastpath_agreement(structure, size):
    m = make_model(structure, size, NORM, seed=size)
    assert agreement(m, n_steps=200, seed=0) < 1e-6


def _torch_pred(ref, u_hist, u_cand):
    """C f(x_k, u_cand) + d with x_k reached by torch single steps over u_hist."""
    state = ref.initial_state(1)
    with torch.no_grad():
        for uk in u_hist:
            _, state = ref.step(torch.as_tensor(uk[None], dtype=torch.float64), state)
        y, _ = ref.step(torch.as_tensor(u_cand[None], dtype=torch.float64), state)
    return y[0].numpy()


@pytest.mark.parametrize('structure', STRUCTURES)
def test_jacobian_vs_finite_differences(structure):
    m = make_model(structure, 6, NORM, seed=3)
    ref = copy.deepcopy(m).double()
    u = random_inputs(m, 25, 2)
    p = OnlinePredictor.from_model(m)
    p.reset()
    for k in range(20):
        p.advance(u[k])
    u_prev = u[19]
    ybar, jac = p.predict(u_prev)
    assert np.allclose(ybar, _torch_pred(ref, u[:20], u_prev), rtol=0, atol=1e-12)
    jfd = np.zeros((2, 2))
    for j in range(2):
        h = 1e-5 * NORM['u_std'][j]
        e = np.zeros(2)
        e[j] = h
        jfd[:, j] = (_torch_pred(ref, u[:20], u_prev + e)
                     - _torch_pred(ref, u[:20], u_prev - e)) / (2 * h)
    rel = np.abs(jac - jfd).max() / np.abs(jfd).max()
    assert rel < 1e-4, (jac, jfd)
    # the controller's affine prediction for a small move
    du = np.array([1e-4, 1e-3])
    y_lin = ybar + jac @ du
    y_true = _torch_pred(ref, u[:20], u_prev + du)
    assert np.abs(y_lin - y_true).max() < 0.05 * np.abs(jac @ du).max()


@pytest.mark.parametrize('structure', STRUCTURES)
def test_state_jacobian_vs_finite_differences(structure):
    m = make_model(structure, 4, NORM, seed=4)
    p = OnlinePredictor.from_model(m)
    u = random_inputs(m, 15, 5)
    for k in range(12):
        p.advance(u[k])
    x = p.state
    a = p.state_jacobian(u[12])
    n_x = a.shape[0]
    afd = np.zeros_like(a)
    for j in range(n_x):
        out = []
        for sgn in (1.0, -1.0):
            xp = x.copy()
            xp[j] += sgn * 1e-6
            p.set_state(xp)
            p.advance(u[12])
            out.append(p.state[:n_x])
        afd[:, j] = (out[0] - out[1]) / 2e-6
    p.set_state(x)
    assert np.abs(a - afd).max() < 1e-6


def test_step_is_advance_then_predict_and_reset():
    m = make_model('rnn', 5, NORM, seed=0)
    p1 = OnlinePredictor.from_model(m)
    p2 = OnlinePredictor.from_model(m)
    u = random_inputs(m, 10, 0)
    for k in range(10):
        y1, j1 = p1.step(u[k])
        p2.advance(u[k])
        y2, j2 = p2.predict(u[k])
        assert np.allclose(y1, y2, rtol=1e-13, atol=0) and np.allclose(j1, j2, rtol=1e-13, atol=0)
    s = p1.state
    s[:] = 99.0
    assert not np.allclose(p1.state, 99.0)
    assert p1.state_norm() > 0
    p1.reset()
    assert p1.state_norm() == 0.0
    # predictor is a snapshot: later changes to the torch model do not leak in
    with torch.no_grad():
        m.out.bias.add_(1.0)
    p2.reset()
    p3 = OnlinePredictor.from_model(m)
    assert np.allclose(p3.predict(u[0])[0] - p2.predict(u[0])[0], np.array(NORM['y_std']))


@pytest.mark.parametrize('structure', STRUCTURES)
def test_step_timing_report(structure):
    m = make_model(structure, 16, NORM, seed=0)
    t = time_per_step(m, n_steps=1000)
    print(f'\n{structure}-16 per step: numpy {t["numpy_step_s"] * 1e6:.1f} us (with J), '
          f'torch {t["torch_step_s"] * 1e6:.1f} us (no J), x{t["speedup"]:.1f}')
    assert t['numpy_step_s'] < 1e-3  # generous sanity bound only


def test_spectral_radius_rnn_known():
    m = make_model('rnn', 4, NORM, seed=0)
    with torch.no_grad():
        m.rnn.weight_hh_l0.copy_(0.5 * torch.eye(4))
    u = random_inputs(m, 30, 0)
    rho = spectral_radius_along(m, u)
    assert rho.shape == (30,)
    assert np.all(rho <= 0.5 + 1e-12) and np.all(rho > 0.0)
    with torch.no_grad():
        m.rnn.weight_hh_l0.zero_()
    assert np.allclose(spectral_radius_along(m, u), 0.0)


@pytest.mark.parametrize('structure', STRUCTURES)
def test_analysis_functions(structure):
    m = make_model(structure, 3, NORM, seed=1)
    u = random_inputs(m, 25, 0)
    rho = spectral_radius_along(m, u)
    assert rho.shape == (25,) and np.all(np.isfinite(rho)) and np.all(rho >= 0)
    norms = state_norms(m, u)
    p = OnlinePredictor.from_model(m)
    p.advance(u[0])
    assert norms.shape == (25,) and np.isclose(norms[0], p.state_norm())
    y = constant_input_response(m, NORM['u_mean'], 40)
    assert y.shape == (40, 2)
    ysim = p.simulate(np.tile(NORM['u_mean'], (40, 1)))
    assert np.allclose(y, ysim, rtol=1e-5, atol=1e-9)

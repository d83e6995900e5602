# Copyright 2025 The WAAM closed-loop control authors.
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

import itertools
import os
import sys
from types import SimpleNamespace

import numpy as np
import pytest

# Source checkout: make the package importable without an install.
sys.path.insert(0, os.path.abspath(os.path.join(os.path.dirname(__file__), '..')))

from waam_controller.core.qp import (  # noqa: E402
    box_increment_bounds, ControllerConfig, OK_STATUSES, OneStepQP)

# A plausible Jacobian at the nominal point, s: dh and w fall with v_T, rise with v_W.
J_NOM = np.array([[-0.24, 0.028], [-0.35, 0.041]])
U_NOM = np.array([0.0075, 0.0635])
Y_NOM = np.array([0.0018, 0.0052])


def grid_optimum(cfg, ybar, J, y_target, u_prev, n=401):
    """Brute force over an n x n grid of the feasible increment box; returns (cost, du)."""
    du_max = np.asarray(cfg.du_max)
    lo, hi = box_increment_bounds(np.asarray(u_prev), du_max, np.asarray(cfg.u_min),
                                  np.asarray(cfg.u_max))
    g0 = np.linspace(lo[0], hi[0], n)
    g1 = np.linspace(lo[1], hi[1], n)
    D0, D1 = np.meshgrid(g0, g1, indexing='ij')
    du = np.stack([D0.ravel(), D1.ravel()], axis=1)
    r = du @ np.asarray(J).T + (np.asarray(ybar) - np.asarray(y_target))
    W2 = np.asarray(cfg.weights) ** 2
    cost = (r ** 2 * W2).sum(axis=1) + (du ** 2 * np.asarray(cfg.lam)).sum(axis=1)
    # the input prior: rho_i ((u_i - u*_i) / box width_i)^2 in mm^2, so in SI rho_i 1e-6 ...
    width = np.asarray(cfg.u_max) - np.asarray(cfg.u_min)
    off = (np.asarray(u_prev) + du - np.asarray(cfg.u_nominal)) / width
    cost = cost + (off ** 2 * np.asarray(cfg.input_prior)).sum(axis=1) * 1e-6
    if cfg.vpd_band is not None:
        u = np.asarray(u_prev) + du
        ratio = u[:, 1] / u[:, 0]
        feas = (ratio >= cfg.vpd_band[0]) & (ratio <= cfg.vpd_band[1])
        assert feas.any(), 'grid has no feasible point'
        cost = np.where(feas, cost, np.inf)
    i = int(np.argmin(cost))
    return float(cost[i]), du[i]


def exact_box_optimum(cfg, ybar, J, y_target, u_prev):
    """Exact optimum of the box-constrained 2-D QP by enumerating active sets."""
    lo, hi = box_increment_bounds(np.asarray(u_prev), np.asarray(cfg.du_max),
                                  np.asarray(cfg.u_min), np.asarray(cfg.u_max))
    W2 = np.asarray(cfg.weights) ** 2
    e = np.asarray(ybar) - np.asarray(y_target)
    H = J.T @ (W2[:, None] * J) + np.diag(cfg.lam)
    g = J.T @ (W2 * e)
    cands = [np.linalg.solve(H, -g)]
    for i in range(2):
        j = 1 - i
        for b in (lo[i], hi[i]):
            x = np.zeros(2)
            x[i] = b
            x[j] = -(H[j, i] * b + g[j]) / H[j, j]
            cands.append(x)
    cands += [np.array(c) for c in itertools.product((lo[0], hi[0]), (lo[1], hi[1]))]
    best = None
    for x in cands:
        if np.all(x >= lo - 1e-15) and np.all(x <= hi + 1e-15):
            c = x @ H @ x + 2 * g @ x + e @ (W2 * e)
            if best is None or c < best[0]:
                best = (c, x)
    return best


def check_against_grid(cfg, ybar, J, y_target, u_prev):
    qp = OneStepQP(cfg)
    res = qp.solve(ybar, J, y_target, u_prev)
    assert res.ok, res.status
    g_cost, g_du = grid_optimum(cfg, ybar, J, y_target, u_prev)
    cost = qp.cost(res.du, ybar, J, y_target, u_prev)
    assert cost == pytest.approx(res.cost, rel=1e-9)
    # Within 1e-6 relative of the grid optimum, or better (the grid is coarse).
    assert cost <= g_cost * (1 + 1e-6) + 1e-18, (cost, g_cost)
    # Feasible: increment box exactly, the band up to the solver tolerance.
    lo, hi = box_increment_bounds(np.asarray(u_prev), np.asarray(cfg.du_max),
                                  np.asarray(cfg.u_min), np.asarray(cfg.u_max))
    assert np.all(res.du >= lo) and np.all(res.du <= hi)
    return res, g_cost, g_du, cost


def test_inactive_matches_unconstrained_and_grid():
    cfg = ControllerConfig()
    y_target = Y_NOM + np.array([0.0001, -0.0001])
    res, g_cost, g_du, cost = check_against_grid(cfg, Y_NOM, J_NOM, y_target, U_NOM)
    lo, hi = box_increment_bounds(U_NOM, np.asarray(cfg.du_max), np.asarray(cfg.u_min),
                                  np.asarray(cfg.u_max))
    H = J_NOM.T @ J_NOM + np.diag(cfg.lam)
    du_free = np.linalg.solve(H, -J_NOM.T @ (Y_NOM - y_target))
    assert np.all(np.abs(du_free) < 0.5 * np.asarray(cfg.du_max))  # really inactive
    np.testing.assert_allclose(res.du, du_free, rtol=1e-6, atol=1e-10)
    assert np.all(np.abs(res.du - g_du) <= 2 * (hi - lo) / 400)


def test_rate_limited():
    cfg = ControllerConfig()
    # 3 mm more than the free response: the unconstrained step is far beyond du_max.
    y_target = Y_NOM + np.array([0.003, 0.003])
    res, g_cost, _, cost = check_against_grid(cfg, Y_NOM, J_NOM, y_target, U_NOM)
    assert np.any(np.isclose(np.abs(res.du), cfg.du_max, rtol=0, atol=1e-12))
    exact = exact_box_optimum(cfg, Y_NOM, J_NOM, y_target, U_NOM)
    assert cost == pytest.approx(exact[0], rel=1e-8)


def test_bound_limited():
    cfg = ControllerConfig()
    u_prev = np.array([0.0149, 0.0300])  # 0.1 mm/s below the torch speed bound
    # Less height and width wanted: v_T up against its bound.
    y_target = Y_NOM - np.array([0.0008, 0.001])
    res, _, _, cost = check_against_grid(cfg, Y_NOM, J_NOM, y_target, u_prev)
    assert res.du[0] == pytest.approx(cfg.u_max[0] - u_prev[0], abs=1e-12)
    assert np.all(u_prev + res.du <= np.asarray(cfg.u_max) + 1e-15)
    exact = exact_box_optimum(cfg, Y_NOM, J_NOM, y_target, u_prev)
    assert cost == pytest.approx(exact[0], rel=1e-8)


@pytest.mark.parametrize('seed', range(12))
def test_random_cases_exact_and_grid(seed):
    rng = np.random.default_rng(seed)
    cfg = ControllerConfig(weights=tuple(rng.uniform(0.5, 2.0, 2)))
    J = J_NOM * rng.uniform(0.3, 3.0, (2, 2))
    u_prev = rng.uniform(cfg.u_min, cfg.u_max)
    ybar = Y_NOM * rng.uniform(0.5, 1.5, 2)
    y_target = Y_NOM * rng.uniform(0.5, 1.5, 2)
    _, g_cost, _, cost = check_against_grid(cfg, ybar, J, y_target, u_prev)
    exact = exact_box_optimum(cfg, ybar, J, y_target, u_prev)
    assert cost == pytest.approx(exact[0], rel=1e-7, abs=1e-18)


@pytest.mark.parametrize('seed', range(6))
def test_input_prior_exact_on_the_grid(seed):
    """With the input prior the solve is still the optimum of the whole cost (the grid),
    and the cost it reports includes the prior."""
    rng = np.random.default_rng(100 + seed)
    cfg = ControllerConfig(input_prior=tuple(rng.uniform(0.05, 20.0, 2))).validate()
    J = J_NOM * rng.uniform(0.3, 3.0, (2, 2))
    u_prev = rng.uniform(cfg.u_min, cfg.u_max)
    ybar = Y_NOM * rng.uniform(0.5, 1.5, 2)
    y_target = Y_NOM * rng.uniform(0.5, 1.5, 2)
    res, g_cost, _, cost = check_against_grid(cfg, ybar, J, y_target, u_prev)
    plain = OneStepQP(ControllerConfig()).cost(res.du, ybar, J, y_target)
    assert cost > plain       # the prior's term is in it


def test_input_prior_keeps_the_inputs_out_of_the_corner():
    """A target the model reaches only far from u*: the one-step law alone walks there
    over the periods of a layer (the prior off: the paper's QP), with the prior it stops
    where the predicted gain pays for the distance, nearer u*."""
    J = np.array([[-0.24, 0.028], [-0.10, 0.08]])       # well conditioned
    far_input = U_NOM + np.array([0.006, 0.03])          # near the corner of the box
    y_target = Y_NOM + J @ (far_input - U_NOM)
    ends = {}
    for rho in ((0.0, 0.0), (10.0, 10.0)):
        qp = OneStepQP(ControllerConfig(input_prior=rho))
        u = U_NOM.copy()
        for _ in range(1000):         # the model linear about u*, as the law sees it
            ybar = Y_NOM + J @ (u - U_NOM)
            res = qp.solve(ybar, J, y_target, u)
            assert res.ok
            u = res.u_next
        ends[rho] = u
    box = np.asarray(ControllerConfig().u_max) - np.asarray(ControllerConfig().u_min)
    far, near = (np.abs(ends[r] - U_NOM) / box for r in ((0.0, 0.0), (10.0, 10.0)))
    np.testing.assert_allclose(ends[(0.0, 0.0)], far_input, atol=2e-4)  # all the way
    assert np.all(near < 0.7 * far)


def test_alpha_update():
    for alpha in (0.3, 1.0, 0.05):
        cfg = ControllerConfig(alpha=alpha)
        qp = OneStepQP(cfg)
        res = qp.solve(Y_NOM, J_NOM, Y_NOM + np.array([0.0005, 0.0003]), U_NOM)
        assert res.ok
        np.testing.assert_allclose(res.u_next, U_NOM + alpha * res.du, rtol=0, atol=1e-15)


def test_vpd_active_keeps_ratio_in_band():
    y_target = Y_NOM + np.array([0.001, 0.001])  # wants much more material: VPD up
    free = OneStepQP(ControllerConfig()).solve(Y_NOM, J_NOM, y_target, U_NOM)
    band = (8.0, 8.7)
    r_free = (U_NOM[1] + free.du[1]) / (U_NOM[0] + free.du[0])
    assert r_free > band[1]  # without the band the ratio would leave it
    cfg = ControllerConfig(vpd_band=band)
    res, g_cost, _, cost = check_against_grid(cfg, Y_NOM, J_NOM, y_target, U_NOM)
    r = (U_NOM[1] + res.du[1]) / (U_NOM[0] + res.du[0])
    assert band[0] - 1e-6 <= r <= band[1] + 1e-6
    r_next = res.u_next[1] / res.u_next[0]
    assert band[0] - 1e-6 <= r_next <= band[1] + 1e-6
    assert r == pytest.approx(band[1], abs=1e-5)  # the band is the active constraint


def test_vpd_inactive_same_as_no_band():
    y_target = Y_NOM + np.array([0.0002, 0.0001])
    free = OneStepQP(ControllerConfig()).solve(Y_NOM, J_NOM, y_target, U_NOM)
    res, _, _, _ = check_against_grid(ControllerConfig(vpd_band=(2.0, 40.0)), Y_NOM, J_NOM,
                                      y_target, U_NOM)
    np.testing.assert_allclose(res.du, free.du, rtol=1e-6, atol=1e-11)


def test_vpd_unreachable_moves_toward_band():
    cfg = ControllerConfig(vpd_band=(8.0, 9.0))
    qp = OneStepQP(cfg)
    u_prev = np.array([0.004, 0.100])  # ratio 25: one step cannot get back into the band
    res = qp.solve(Y_NOM, J_NOM, Y_NOM, u_prev)
    assert res.ok, res.status
    np.testing.assert_allclose(res.du, [cfg.du_max[0], -cfg.du_max[1]], atol=1e-9)


def test_u_prev_outside_box_steps_back():
    cfg = ControllerConfig()
    qp = OneStepQP(cfg)
    u_prev = np.array([0.0075, 0.2])  # v_W far above u_max + du_max
    res = qp.solve(Y_NOM, J_NOM, Y_NOM, u_prev)
    assert res.ok
    assert res.du[1] == pytest.approx(-cfg.du_max[1], abs=1e-15)
    u_prev = np.array([0.0001, 0.05])  # v_T below u_min, within du_max of it
    res = qp.solve(Y_NOM, J_NOM, Y_NOM, u_prev)
    assert res.ok
    assert u_prev[0] + res.du[0] >= cfg.u_min[0] - 1e-15


def test_fixed_sparsity_and_zero_entries():
    qp = OneStepQP(ControllerConfig())
    assert qp.P_nnz == 3
    assert qp.A_shape == (2, 2)
    assert OneStepQP(ControllerConfig(vpd_band=(5.0, 12.0))).A_shape == (4, 2)
    # Diagonal J makes the off-diagonal Hessian entry exactly zero; the pattern holds it.
    J = np.diag([-0.24, 0.041])
    y_target = Y_NOM + np.array([0.0001, 0.0001])
    res = qp.solve(Y_NOM, J, y_target, U_NOM)
    assert res.ok
    du_exact = -(J.diagonal() * (Y_NOM - y_target)) / (J.diagonal() ** 2 + np.array([0.01, 0.1]))
    np.testing.assert_allclose(res.du, du_exact, rtol=1e-6)
    # And back to a full J on the same problem object.
    res2 = qp.solve(Y_NOM, J_NOM, y_target, U_NOM)
    H = J_NOM.T @ J_NOM + np.diag([0.01, 0.1])
    np.testing.assert_allclose(res2.du, np.linalg.solve(H, J_NOM.T @ (y_target - Y_NOM)),
                               rtol=1e-6)
    assert qp.solve_count == 2 and qp.fail_count == 0


@pytest.mark.parametrize('bad', [
    dict(ybar=[np.nan, 0.0018]), dict(J=[[np.inf, 0], [0, 1]]), dict(y_target=[0.0, np.nan]),
    dict(u_prev=[np.nan, 0.06]), dict(J=[1.0, 2.0]), dict(ybar='x'),
    dict(J=[[1e200, 1e200], [1e200, 1e200]]),
])
def test_invalid_inputs_not_ok(bad):
    qp = OneStepQP(ControllerConfig())
    args = dict(ybar=Y_NOM, J=J_NOM, y_target=Y_NOM, u_prev=U_NOM)
    args.update(bad)
    res = qp.solve(**args)
    assert not res.ok
    assert np.all(res.du == 0)
    assert qp.solve_count == 1 and qp.fail_count == 1
    # The solver still works afterwards.
    assert qp.solve(Y_NOM, J_NOM, Y_NOM, U_NOM).ok


def test_solved_inaccurate_is_not_ok():
    assert OK_STATUSES == ('solved',)
    qp = OneStepQP(ControllerConfig())

    class FakeProb:
        def update(self, **kwargs):
            pass

        def update_settings(self, **kwargs):
            pass

        def warm_start(self, x=None, y=None):
            self.warm_started = True

        def solve(self, raise_error=False):
            return SimpleNamespace(x=np.array([0.1, 0.1]),
                                   info=SimpleNamespace(status='solved inaccurate', iter=4000))

    qp._prob = FakeProb()
    res = qp.solve(Y_NOM, J_NOM, Y_NOM + 1e-4, U_NOM)
    assert not res.ok and res.status == 'solved inaccurate'
    np.testing.assert_array_equal(res.u_next, U_NOM)
    assert qp.fail_count == 1
    assert qp._prob.warm_started  # the failed iterate is not reused


def test_iteration_cap_is_not_ok():
    qp = OneStepQP(ControllerConfig(max_iter=1))
    res = qp.solve(Y_NOM, J_NOM, Y_NOM + np.array([0.001, 0.0]), U_NOM)
    assert not res.ok and res.status != 'solved'


def test_si_units_scale_invariance():
    # The same problem in SI gives the same increments as the analytic solution in SI.
    cfg = ControllerConfig()
    qp = OneStepQP(cfg)
    y_target = Y_NOM + np.array([5e-5, -5e-5])
    res = qp.solve(Y_NOM, J_NOM, y_target, U_NOM)
    H = J_NOM.T @ J_NOM + np.diag(cfg.lam)
    np.testing.assert_allclose(res.du, np.linalg.solve(H, J_NOM.T @ (y_target - Y_NOM)),
                               rtol=1e-6)
    assert np.all(np.abs(res.du) < 0.01)  # m/s, not mm/s


def test_config_defaults_are_the_papers():
    c = ControllerConfig().validate()
    assert c.lam == (0.01, 0.1) and c.weights == (1.0, 1.0)
    assert c.du_max == (0.002, 0.00423)
    assert c.u_min == (0.002, 0.0212) and c.u_max == (0.015, 0.1058)
    assert c.alpha == 0.3 and c.control_rate == 10.0 and c.period == pytest.approx(0.1)
    assert c.target == (0.0018, 0.0052) and c.u_nominal == (0.0075, 0.0635)
    assert c.vpd_band is None and c.stale_after_s == pytest.approx(0.2)


@pytest.mark.parametrize('field,value', [
    ('lam', (-0.1, 0.1)), ('weights', (1.0, float('nan'))), ('du_max', (0.0, 0.001)),
    ('u_min', (0.0, 0.02)), ('u_max', (0.001, 0.2)), ('alpha', 0.0), ('alpha', 1.5),
    ('control_rate', 0.0), ('target', (0.0, 0.005)), ('u_nominal', (0.02, 0.06)),
    ('vpd_band', (9.0, 8.0)), ('vpd_band', (100.0, 200.0)), ('fallback', 'panic'),
    ('max_iter', 0), ('stale_after_periods', -1.0), ('lam', (1.0, 2.0, 3.0)),
    ('input_prior', (-1.0, 0.0)), ('input_prior', (float('inf'), 0.0)),
])
def test_config_validate_names_field(field, value):
    with pytest.raises(ValueError, match=field):
        ControllerConfig(**{field: value}).validate()


def test_config_from_mapping():
    c = ControllerConfig.from_mapping({'alpha': 0.5, 'u_min': [0.003, 0.03],
                                       'vpd_band': []})
    assert c.alpha == 0.5 and c.u_min == (0.003, 0.03) and c.vpd_band is None
    assert ControllerConfig.from_mapping(c.to_dict()) == c
    with pytest.raises(ValueError, match='unknown'):
        ControllerConfig.from_mapping({'alhpa': 0.5})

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

"""Property test: whatever goes in, every published command is safe.

Strategies + supervisor are driven with random and adversarial tick sequences (NaN, inf
and huge ybar / J / targets / u_prev, stale and backwards stamps, model and measurement
faults, injected QP failures and garbage QP results, failing log-log models, layer
resets with garbage start commands), and every output is checked: finite, within
[u_min, u_max], and within du_max (+1e-12) of the previous output.
"""

import os
import sys
from types import SimpleNamespace

from hypothesis import given, HealthCheck, settings
from hypothesis import strategies as st
import numpy as np

# Source checkout: make the package importable without an install.
sys.path.insert(0, os.path.abspath(os.path.join(os.path.dirname(__file__), '..')))

from waam_controller.core.qp import ControllerConfig, OneStepQP  # noqa: E402
from waam_controller.core.safety import Reason  # noqa: E402
from waam_controller.core.strategies import (  # noqa: E402
    ConstantStrategy, LogLogStrategy, PredictiveStrategy, TickContext)

BASE = ControllerConfig()
Y_NOM = np.asarray(BASE.target)
U_NOM = np.asarray(BASE.u_nominal)
J_NOM = np.array([[-0.24, 0.028], [-0.35, 0.041]])
N_EXAMPLES = 300

NASTY = [np.nan, np.inf, -np.inf, 1e308, -1e308, 1e150, -1.0, 0.0, 1e-320, 5e-324]
nasty_float = st.one_of(st.sampled_from(NASTY),
                        st.floats(allow_nan=True, allow_infinity=True, width=64))
garbage_vec = st.one_of(
    st.lists(nasty_float, min_size=2, max_size=2),
    st.sampled_from([None, 'x', [1.0, 2.0, 3.0], [[1.0, 2.0]], [], object()]))
garbage_mat = st.one_of(
    st.lists(st.lists(nasty_float, min_size=2, max_size=2), min_size=2, max_size=2),
    st.sampled_from([None, [1.0, 2.0], np.zeros((2, 2)), np.full((2, 2), 1e150),
                     np.full((2, 2), 1e300), [[1e-300, 0.0], [0.0, 1e-300]], 'J']))


def scaled(base, lo, hi):
    return st.lists(st.floats(lo, hi), min_size=2, max_size=2).map(
        lambda f: np.asarray(base) * np.asarray(f))


sane_y = scaled(Y_NOM, 0.2, 3.0)
sane_J = st.lists(st.floats(-3.0, 3.0), min_size=4, max_size=4).map(
    lambda f: J_NOM * np.asarray(f).reshape(2, 2))
in_box_u = st.lists(st.floats(0.0, 1.0), min_size=2, max_size=2).map(
    lambda f: np.asarray(BASE.u_min) + np.asarray(f) * (np.asarray(BASE.u_max)
                                                        - np.asarray(BASE.u_min)))
ages = st.one_of(st.sampled_from([0.0, 0.0, 0.05, 0.1, 0.1, 0.2]),
                 st.sampled_from([0.2001, 1.0, -0.05, -1.0, np.nan, np.inf, None, 'old']),
                 st.floats(-1.0, 1.0))

tick = st.fixed_dictionaries({
    'u_prev_kind': st.sampled_from(['last', 'last', 'last', 'in_box', 'near', 'garbage']),
    'u_prev_box': in_box_u,
    'u_prev_noise': st.lists(st.floats(-0.01, 0.01), min_size=2, max_size=2),
    'u_prev_garbage': garbage_vec,
    'pred_kind': st.sampled_from(['sane', 'sane', 'sane', 'none', 'bad_ybar', 'bad_J',
                                  'junk']),
    'ybar': sane_y, 'J': sane_J, 'bad_ybar': garbage_vec, 'bad_J': garbage_mat,
    'age': ages,
    'target': st.one_of(sane_y, sane_y, garbage_vec,
                        scaled(Y_NOM, -2.0, 0.0)),
    'measurement_ok': st.sampled_from([True] * 9 + [False]),
    'model_available': st.sampled_from([True] * 9 + [False]),
    'qp_outcome': st.sampled_from(['ok_box', 'not_ok', 'ok_nan', 'ok_huge', 'raise',
                                   'ok_none']),
    'qp_u': in_box_u,
    'reset': st.sampled_from([False] * 9 + [True]),
    'reset_u0': st.one_of(in_box_u, garbage_vec, scaled(U_NOM, -5.0, 5.0)),
})


class FuzzLogLog:
    """Static-model stand-in whose inversion can be made to misbehave."""

    A = np.array([[-0.8, 0.9], [-0.3, 0.6]])

    def __init__(self, mode):
        self.mode = mode
        self.b = np.log(Y_NOM) - self.A @ np.log(U_NOM)

    def invert(self, y):
        if self.mode == 'raise':
            raise FloatingPointError('inversion failed')
        if self.mode == 'nan':
            return [np.nan, 0.05]
        if self.mode == 'huge':
            return [1e300, -1e300]
        with np.errstate(all='ignore'):
            return np.exp(np.linalg.solve(self.A, np.log(np.asarray(y)) - self.b))


class ScriptedQP:
    """Fake QP whose next result is set per tick (failures and garbage injected)."""

    def __init__(self, config):
        self.config = config
        self.outcome, self.u = 'ok_box', U_NOM

    def solve(self, ybar, J, y_target, u_prev):
        o = self.outcome
        if o == 'raise':
            raise RuntimeError('solver crashed')
        if o == 'ok_none':
            return None
        u_next = {'ok_box': self.u, 'not_ok': self.u, 'ok_nan': [np.nan, np.nan],
                  'ok_huge': [1e300, -1e300]}[o]
        return SimpleNamespace(ok=(o != 'not_ok'), status=o, u_next=np.asarray(u_next),
                               du=np.zeros(2))


def as_valid(u, cfg):
    try:
        v = np.array(u, dtype=float).reshape(-1)
    except (TypeError, ValueError, OverflowError):
        return None
    if v.shape != (2,) or not np.all(np.isfinite(v)):
        return None
    return v


def sanitized(u, cfg):
    v = as_valid(u, cfg)
    return np.asarray(cfg.u_nominal) if v is None else np.clip(v, cfg.u_min, cfg.u_max)


def first_reference(u_prev, cfg):
    v = as_valid(u_prev, cfg)
    if v is None or np.any(v < np.asarray(cfg.u_min) - 1e-12) or \
            np.any(v > np.asarray(cfg.u_max) + 1e-12):
        return np.asarray(cfg.u_nominal)
    return np.clip(v, cfg.u_min, cfg.u_max)


def test_every_output_is_safe(capsys):
    stats = {'cases': 0, 'ticks': 0, 'reasons': {r: 0 for r in Reason}}

    @settings(max_examples=N_EXAMPLES, deadline=None, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(kind=st.sampled_from(['baseline', 'loglog', 'rnn', 'rnn_scripted']),
           fallback=st.sampled_from(['hold', 'loglog']),
           loglog_mode=st.sampled_from(['good', 'good', 'raise', 'nan', 'huge']),
           vpd=st.sampled_from([None, (7.0, 10.0), (8.4, 8.6), (2.0, 40.0)]),
           alpha=st.sampled_from([0.3, 1.0, 0.05]),
           start_reset=st.booleans(),
           ticks=st.lists(tick, min_size=5, max_size=30))
    def run(kind, fallback, loglog_mode, vpd, alpha, start_reset, ticks):
        cfg = ControllerConfig(vpd_band=vpd, alpha=alpha)
        loglog = FuzzLogLog(loglog_mode)
        scripted = None
        if kind == 'baseline':
            strat = ConstantStrategy(U_NOM, cfg, fallback, loglog)
        elif kind == 'loglog':
            strat = LogLogStrategy(loglog, cfg, fallback)
        elif kind == 'rnn':
            strat = PredictiveStrategy(OneStepQP(cfg), cfg, fallback, loglog)
        else:
            scripted = ScriptedQP(cfg)
            strat = PredictiveStrategy(scripted, cfg, fallback, loglog)
        u_min, u_max = np.asarray(cfg.u_min), np.asarray(cfg.u_max)
        du_max = np.asarray(cfg.du_max)
        last = None
        if start_reset:
            last = strat.reset_layer(ticks[0]['reset_u0'])
            np.testing.assert_array_equal(last, sanitized(ticks[0]['reset_u0'], cfg))
        for k, t in enumerate(ticks):
            if t['reset'] and k > 0:
                last = strat.reset_layer(t['reset_u0'])
                np.testing.assert_array_equal(last, sanitized(t['reset_u0'], cfg))
            base = last if last is not None else U_NOM
            u_prev = {'last': base, 'in_box': t['u_prev_box'],
                      'near': base + np.asarray(t['u_prev_noise']),
                      'garbage': t['u_prev_garbage']}[t['u_prev_kind']]
            pred = {'sane': (t['ybar'], t['J']), 'none': None,
                    'bad_ybar': (t['bad_ybar'], t['J']), 'bad_J': (t['ybar'], t['bad_J']),
                    'junk': 'junk'}[t['pred_kind']]
            if scripted is not None:
                scripted.outcome, scripted.u = t['qp_outcome'], t['qp_u']
            ref = last if last is not None else first_reference(u_prev, cfg)
            out = strat.step(TickContext(u_prev=u_prev, y_target=t['target'], prediction=pred,
                                         prediction_age_s=t['age'], now=0.1 * k,
                                         measurement_ok=t['measurement_ok'],
                                         model_available=t['model_available']))
            u = out.u
            assert u.shape == (2,) and np.all(np.isfinite(u)), u
            assert np.all(u >= u_min) and np.all(u <= u_max), u
            assert np.all(np.abs(u - ref) <= du_max + 1e-12), (u, ref)
            assert isinstance(out.reason, Reason)
            np.testing.assert_allclose(out.du, u - ref, rtol=0, atol=1e-15)
            stats['reasons'][out.reason] += 1
            stats['ticks'] += 1
            last = u
        stats['cases'] += 1

    run()
    with capsys.disabled():
        seen = {r.value: n for r, n in stats['reasons'].items() if n}
        print(f"\n[test_core_fuzz] {stats['cases']} cases, {stats['ticks']} ticks; "
              f'reasons: {seen}')
    assert stats['cases'] >= N_EXAMPLES
    assert stats['reasons'][Reason.OK] > 0 and stats['reasons'][Reason.QP_FAILED] > 0

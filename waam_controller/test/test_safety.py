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

import os
import sys
from types import SimpleNamespace

import numpy as np
import pytest

# Source checkout: make the package importable without an install.
sys.path.insert(0, os.path.abspath(os.path.join(os.path.dirname(__file__), '..')))

from waam_controller.core.qp import ControllerConfig  # noqa: E402
from waam_controller.core.safety import (  # noqa: E402
    Action, loglog_command, Reason, SafetyFilter, Supervisor)

CFG = ControllerConfig()
U_MIN, U_MAX, DU_MAX = (np.asarray(x) for x in (CFG.u_min, CFG.u_max, CFG.du_max))
U_NOM = np.asarray(CFG.u_nominal)
Y_NOM = np.asarray(CFG.target)
J_NOM = np.array([[-0.24, 0.028], [-0.35, 0.041]])


class FakeLogLog:
    """Log-log model ln y = A ln u + b, built so that invert(Y_NOM) = U_NOM (SI)."""

    A = np.array([[-0.8, 0.9], [-0.3, 0.6]])

    def __init__(self):
        self.b = np.log(Y_NOM) - self.A @ np.log(U_NOM)

    def predict(self, u):
        return np.exp(self.A @ np.log(u) + self.b)

    def invert(self, y):
        return np.exp(np.linalg.solve(self.A, np.log(y) - self.b))


def assert_safe(u, ref):
    assert np.all(np.isfinite(u))
    assert np.all(u >= U_MIN) and np.all(u <= U_MAX)
    assert np.all(np.abs(u - ref) <= DU_MAX + 1e-12)


def test_fake_loglog_roundtrip():
    ll = FakeLogLog()
    np.testing.assert_allclose(ll.invert(Y_NOM), U_NOM)
    np.testing.assert_allclose(ll.invert(ll.predict([0.01, 0.05])), [0.01, 0.05])


def test_filter_rate_limits_and_clips():
    f = SafetyFilter(CFG)
    f.reset(U_NOM)
    u, clipped = f.apply(U_NOM + [0.01, -0.02], U_NOM)
    np.testing.assert_allclose(u, U_NOM + [DU_MAX[0], -DU_MAX[1]])
    assert clipped
    u2, clipped = f.apply(u + [1e-4, 1e-4], u)
    np.testing.assert_allclose(u2, u + 1e-4)
    assert not clipped
    # Walk into the upper bound: never beyond it, each step within du_max.
    prev = u2
    for _ in range(20):
        u, _ = f.apply([1.0, 1.0], prev)
        assert_safe(u, prev)
        prev = u
    np.testing.assert_array_equal(prev, U_MAX)


@pytest.mark.parametrize('bad', [
    [np.nan, 0.06], [np.inf, 0.06], [0.01, -np.inf], None, 'abc', [1, 2, 3], [[1, 2]],
    object(), [1e308, 1e308], [-1e308, -5.0], 10 ** 400,
])
def test_filter_garbage_candidate(bad):
    f = SafetyFilter(CFG)
    ref = f.reset([0.01, 0.05])
    u, clipped = f.apply(bad, [np.nan, np.nan])
    assert_safe(u, ref)
    assert clipped


def test_filter_fallback_and_hold():
    f = SafetyFilter(CFG)
    ref = f.reset([0.01, 0.05])
    u, clipped = f.apply(np.nan, None)  # hold
    np.testing.assert_array_equal(u, ref)
    u, clipped = f.apply([np.nan, 1.0], None, fallback=[0.0105, 0.05])
    np.testing.assert_allclose(u, [0.0105, 0.05])
    assert clipped


def test_filter_reference_ignores_garbage_u_prev():
    f = SafetyFilter(CFG)
    # First call with a garbage u_prev: the reference starts at u_nominal.
    assert f.last_safe is None
    u, _ = f.apply([0.015, 0.1], [np.nan, 5.0])
    assert_safe(u, U_NOM)
    np.testing.assert_allclose(u, U_NOM + DU_MAX)
    # A valid first u_prev initialises the reference.
    g = SafetyFilter(CFG)
    u, _ = g.apply([0.015, 0.1], [0.004, 0.03])
    assert_safe(u, [0.004, 0.03])
    # Later u_prev values (garbage or not) do not move the reference.
    ref = u
    u, _ = g.apply([0.015, 0.1], [0.014, 0.1])
    assert_safe(u, ref)


def test_reset_sanitises():
    f = SafetyFilter(CFG)
    np.testing.assert_array_equal(f.reset([np.nan, 0.0]), U_NOM)
    np.testing.assert_array_equal(f.reset([1.0, -1.0]), [U_MAX[0], U_MIN[1]])
    np.testing.assert_array_equal(f.reset(), U_NOM)


def test_supervisor_reasons():
    sup = Supervisor(CFG)
    ok_pred = (Y_NOM, J_NOM)
    ci = sup.check_inputs
    assert ci(ok_pred, 0.0, Y_NOM, U_NOM) is Reason.OK
    assert ci(ok_pred, 0.0, Y_NOM, U_NOM, model_available=False) is Reason.MODEL_UNAVAILABLE
    assert ci(None, 0.0, Y_NOM, U_NOM) is Reason.MISSING_PREDICTION
    assert ci(ok_pred, 0.2, Y_NOM, U_NOM) is Reason.OK  # exactly 2 periods: still fresh
    assert ci(ok_pred, 0.2001, Y_NOM, U_NOM) is Reason.STALE_PREDICTION
    assert ci(ok_pred, np.nan, Y_NOM, U_NOM) is Reason.STALE_PREDICTION
    assert ci(ok_pred, -0.5, Y_NOM, U_NOM) is Reason.STALE_PREDICTION
    assert ci(([np.nan, 0.0], J_NOM), 0.0, Y_NOM, U_NOM) is Reason.NONFINITE_PREDICTION
    assert ci((Y_NOM, J_NOM * np.inf), 0.0, Y_NOM, U_NOM) is Reason.NONFINITE_PREDICTION
    assert ci((Y_NOM, [1.0, 2.0]), 0.0, Y_NOM, U_NOM) is Reason.NONFINITE_PREDICTION
    assert ci('junk', 0.0, Y_NOM, U_NOM) is Reason.NONFINITE_PREDICTION
    assert ci(ok_pred, 0.0, [np.inf, 0.005], U_NOM) is Reason.NONFINITE_TARGET
    assert ci(ok_pred, 0.0, Y_NOM, U_NOM, measurement_ok=False) is Reason.MEASUREMENT_FAULT
    assert ci(ok_pred, 0.0, Y_NOM, [np.nan, 0.06]) is Reason.INVALID_U_PREV
    assert ci(ok_pred, 0.0, Y_NOM, [0.5, 0.06]) is Reason.INVALID_U_PREV
    # An applied input a little outside the box (feeder quantisation) is still usable...
    assert ci(ok_pred, 0.0, Y_NOM, [0.0075, 0.0211]) is Reason.OK
    # ...but not one further out than a full step.
    assert ci(ok_pred, 0.0, Y_NOM, [0.0075, 0.0212 - 0.0043]) is Reason.INVALID_U_PREV
    # A strategy without a prediction ignores the prediction checks.
    assert ci(None, np.nan, [np.nan] * 2, None, needs_prediction=False, needs_target=False,
              uses_u_prev=False) is Reason.OK
    assert Supervisor.check_qp(SimpleNamespace(ok=True, u_next=U_NOM)) is Reason.OK
    assert Supervisor.check_qp(SimpleNamespace(ok=False, u_next=U_NOM)) is Reason.QP_FAILED
    assert Supervisor.check_qp(SimpleNamespace(ok=True, u_next=[np.nan, 1])) is \
        Reason.QP_FAILED
    assert Supervisor.check_qp(None) is Reason.QP_FAILED


def test_supervisor_decide_with_stamps():
    sup = Supervisor(CFG)
    d = sup.decide((Y_NOM, J_NOM), prediction_stamp=10.0, now=10.1, y_target=Y_NOM,
                   u_prev=U_NOM)
    assert d.action is Action.APPLY and d.reason is Reason.OK
    d = sup.decide((Y_NOM, J_NOM), prediction_stamp=10.0, now=10.25, y_target=Y_NOM,
                   u_prev=U_NOM)
    assert d.action is Action.FALLBACK and d.reason is Reason.STALE_PREDICTION
    d = sup.decide((Y_NOM, J_NOM), None, 10.0, Y_NOM, U_NOM)
    assert d.reason is Reason.STALE_PREDICTION
    d = sup.decide((Y_NOM, J_NOM), 10.0, 10.0, Y_NOM, U_NOM,
                   qp_result=SimpleNamespace(ok=False, u_next=None))
    assert d.reason is Reason.QP_FAILED
    assert all(n == 0 for n in sup.counts.values())  # decide() does not count


def test_supervisor_hold_fallback_and_counts():
    sup = Supervisor(CFG, fallback='hold')
    ref = sup.reset([0.01, 0.07])
    u, reason, _ = sup.finalize([0.011, 0.071], Reason.STALE_PREDICTION)
    np.testing.assert_array_equal(u, ref)
    assert reason is Reason.STALE_PREDICTION
    u, reason, _ = sup.finalize([np.nan, 0.0], Reason.OK)
    assert reason is Reason.NONFINITE_COMMAND
    np.testing.assert_array_equal(u, ref)
    u, reason, _ = sup.finalize([0.0101, 0.0701], Reason.OK)
    assert reason is Reason.OK
    np.testing.assert_allclose(u, [0.0101, 0.0701])
    assert sup.counts[Reason.STALE_PREDICTION] == 1
    assert sup.counts[Reason.NONFINITE_COMMAND] == 1
    assert sup.counts[Reason.OK] == 1 and sup.fallback_count == 2
    assert set(sup.counts) == set(Reason)


def test_supervisor_loglog_fallback():
    ll = FakeLogLog()
    sup = Supervisor(CFG, fallback='loglog', loglog=ll)
    ref = sup.reset([0.012, 0.05])
    u, reason, clipped = sup.finalize(None, Reason.QP_FAILED, y_target=Y_NOM)
    # One alpha step towards invert(y*) = U_NOM, clipped to the increment box.
    step = np.clip(U_NOM - ref, -DU_MAX, DU_MAX)
    np.testing.assert_allclose(u, ref + CFG.alpha * step)
    assert reason is Reason.QP_FAILED
    # Inversion fails (bad target) -> hold.
    u2, _, _ = sup.finalize(None, Reason.NONFINITE_TARGET, y_target=[np.nan, 0.005])
    np.testing.assert_array_equal(u2, u)
    with pytest.raises(ValueError, match='loglog'):
        Supervisor(CFG, fallback='loglog')
    with pytest.raises(ValueError, match='fallback'):
        Supervisor(CFG, fallback='brake')


def test_loglog_command_robust():
    class Raising:
        def invert(self, y):
            raise RuntimeError('boom')

    class Garbage:
        def invert(self, y):
            return [np.nan, 1.0]

    for model in (Raising(), Garbage(), None, object()):
        assert loglog_command(model, Y_NOM, U_NOM, CFG) is None
    u = loglog_command(FakeLogLog(), Y_NOM, U_NOM, CFG)
    np.testing.assert_allclose(u, U_NOM)


def test_loglog_zero_height_target_asks_for_least_deposition():
    class Strict(FakeLogLog):
        def invert(self, y):  # like waam_model's LogLogModel: y must be > 0
            if np.any(np.asarray(y) <= 0):
                raise ValueError('needs positive targets')
            return super().invert(y)

    u = loglog_command(Strict(), [0.0, Y_NOM[1]], U_NOM, CFG)
    assert u is not None
    # Less height: a faster torch, by one alpha step of du_max.
    assert u[0] == pytest.approx(U_NOM[0] + CFG.alpha * CFG.du_max[0])

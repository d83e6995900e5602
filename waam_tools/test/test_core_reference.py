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

"""The controller core does its per-tick arithmetic on Python floats; these tests hold it to
the array formulation.

- OneStepQP against the QP written out here the direct way (numpy for H, g, the bounds
  and the unconstrained minimiser, osqp.OSQP.update / solve), on randomised tick
  sequences with warm starts: the same OSQP status and the same command up to the
  solver's tolerance (the two differ by rounding in H and g only, which can move the
  ADMM stop by one termination check).
- Strategies, Supervisor, SafetyFilter and the per-tick target helpers against the core
  of the baseline git revision (waam_tools.bench.tick.BASELINE_REV, read with
  git show into a temporary package), on random and garbage inputs: the same reasons,
  statuses, flags and counts, commands equal up to the solver's tolerance, everything
  that involves no QP exactly equal.  Skipped outside a git checkout that holds it.

Problems whose feasible set is a single point (u_prev so far outside the VPD band that
one step cannot reach it) are left out of the QP comparison: there OSQP's status
('solved' or 'primal infeasible') is decided by the last bit of the data, in either
formulation.
"""

import os
import sys
from types import SimpleNamespace

import numpy as np
import osqp
import pytest
from scipy import sparse

# Source checkout: make the package importable without an install.
sys.path.insert(0, os.path.abspath(os.path.join(os.path.dirname(__file__), '..')))

from waam_tools.bench.tick import BASELINE_REV, load_core  # noqa: E402
from waam_controller.core import qp as cur_qp  # noqa: E402
from waam_controller.core import safety as cur_safety  # noqa: E402
from waam_controller.core import strategies as cur_strategies  # noqa: E402
from waam_controller.core import targets as cur_targets  # noqa: E402
from waam_controller.core.qp import box_increment_bounds, ControllerConfig, OneStepQP  # noqa: E402

J_NOM = np.array([[-0.24, 0.028], [-0.35, 0.041]])
BANDS = [None, (7.0, 10.0), (8.4, 8.6), (2.0, 40.0)]


def tolerance(cfg):
    """Bound on |u_next| differences (m/s) from where ADMM stops: a few times OSQP's
    eps_abs + eps_rel |du| in mm/s, back in m/s."""
    return 10.0 * (cfg.eps_abs + cfg.eps_rel * 1e3 * max(cfg.du_max)) / 1e3


class ReferenceQP:
    """The one-step QP with numpy and the osqp.OSQP wrapper, nothing precomputed."""

    def __init__(self, cfg):
        self.cfg = cfg
        self.lam = np.asarray(cfg.lam, float)
        self.W2 = np.asarray(cfg.weights, float) ** 2
        self.box_si = tuple(np.asarray(x, float) for x in (cfg.du_max, cfg.u_min, cfg.u_max))
        self.box_mm = tuple(b * 1e3 for b in self.box_si)
        rows = [[1.0, 0.0], [0.0, 1.0]]
        if cfg.vpd_band is not None:
            rows += [[-v, 1.0] for v in cfg.vpd_band]
        self.A = np.array(rows)
        m = len(rows)
        P0 = sparse.csc_matrix((np.array([2.0 * (1.0 + self.lam[0]), 1.0,
                                          2.0 * (1.0 + self.lam[1])]),
                                np.array([0, 0, 1]), np.array([0, 1, 3])), shape=(2, 2))
        self.prob = osqp.OSQP()
        self.prob.setup(P0, np.zeros(2), sparse.csc_matrix(self.A),
                        np.r_[-self.box_mm[0], np.full(m - 2, -np.inf)],
                        np.r_[self.box_mm[0], np.full(m - 2, np.inf)], warm_starting=True,
                        verbose=False, polishing=True, eps_abs=cfg.eps_abs,
                        eps_rel=cfg.eps_rel, max_iter=cfg.max_iter)
        self.polishing = True

    def bounds_mm(self, up):
        lo, hi = box_increment_bounds(up, *self.box_mm)
        if self.cfg.vpd_band is None:
            return lo, hi, True
        vmin, vmax = self.cfg.vpd_band
        b0, b1 = vmin * up[0] - up[1], vmax * up[0] - up[1]
        r0_max, r1_min = -vmin * lo[0] + hi[1], -vmax * hi[0] + lo[1]
        reachable = b0 <= r0_max and b1 >= r1_min
        return (np.array([lo[0], lo[1], min(b0, r0_max), -np.inf]),
                np.array([hi[0], hi[1], np.inf, max(b1, r1_min)]), reachable)

    def reset(self):
        self.prob.warm_start(x=np.zeros(2), y=np.zeros(self.A.shape[0]))

    def solve(self, ybar, J, y_target, u_prev):
        up = u_prev * 1e3
        e = (ybar - y_target) * 1e3
        JW = J.T * self.W2
        H = JW @ J + np.diag(self.lam)
        g = JW @ e
        lo, hi, _ = self.bounds_mm(up)
        ax = self.A @ np.linalg.solve(H, -g)
        interior = bool(np.all(ax > lo + 1e-6) and np.all(ax < hi - 1e-6))
        if self.polishing != (not interior):
            self.polishing = not interior
            self.prob.update_settings(polishing=self.polishing)
        self.prob.update(Px=2.0 * np.array([H[0, 0], H[0, 1], H[1, 1]]), q=2.0 * g, l=lo, u=hi)
        res = self.prob.solve(raise_error=False)
        if res.info.status != 'solved':
            self.reset()
            return res.info.status, None, None
        du = np.clip(np.clip(res.x, lo[:2], hi[:2]) / 1e3,
                     *box_increment_bounds(u_prev, *self.box_si))
        r = J @ du + (ybar - y_target)
        return res.info.status, u_prev + self.cfg.alpha * du, r @ (self.W2 * r) + du @ (
            self.lam * du)


def random_problem(rng, cfg):
    J = J_NOM * rng.uniform(-3.0, 3.0, (2, 2))
    ybar = np.asarray(cfg.target) * rng.uniform(0.2, 3.0, 2)
    y_target = np.asarray(cfg.target) * rng.uniform(0.2, 3.0, 2)
    u_min, u_max = np.asarray(cfg.u_min), np.asarray(cfg.u_max)
    if cfg.vpd_band is not None and rng.random() < 0.7:  # near or in the band
        v_T = rng.uniform(u_min[0], u_max[0])
        u_prev = np.array([v_T, v_T * rng.uniform(0.9 * cfg.vpd_band[0],
                                                  1.1 * cfg.vpd_band[1])])
    else:
        u_prev = u_min + rng.uniform(-0.1, 1.1, 2) * (u_max - u_min)
    return ybar, J, y_target, u_prev


@pytest.mark.parametrize('band', BANDS)
@pytest.mark.parametrize('seed', range(3))
def test_qp_matches_numpy_reference(band, seed):
    rng = np.random.default_rng(100 + seed)
    cfg = ControllerConfig(vpd_band=band, weights=tuple(rng.uniform(0.5, 2.0, 2)),
                           lam=tuple(rng.uniform(0.001, 0.2, 2)),
                           alpha=float(rng.choice([0.05, 0.3, 1.0])))
    qp, ref = OneStepQP(cfg), ReferenceQP(cfg)
    tol = tolerance(cfg)
    compared = polished = 0
    for i in range(300):
        if i % 40 == 0:
            qp.reset()
            ref.reset()
        ybar, J, y_target, u_prev = random_problem(rng, cfg)
        if not ref.bounds_mm(u_prev * 1e3)[2]:
            continue  # single feasible point: see the module docstring
        status, u_next, cost = ref.solve(ybar, J, y_target, u_prev)
        res = qp.solve(ybar, J, y_target, u_prev)
        assert res.status == status, (i, res.status, status)
        assert res.ok == (status == 'solved')
        assert qp._polishing == ref.polishing, i
        polished += ref.polishing
        if u_next is None:
            np.testing.assert_array_equal(res.u_next, u_prev)
            continue
        compared += 1
        np.testing.assert_allclose(res.u_next, u_next, rtol=0, atol=tol, err_msg=str(i))
        np.testing.assert_allclose(res.du, (u_next - u_prev) / cfg.alpha, rtol=0,
                                   atol=tol / cfg.alpha)
        assert res.cost == pytest.approx(cost, rel=1e-6, abs=1e-18)
        assert res.du.dtype == np.float64 and res.u_next.shape == (2,)
    # Both polishing decisions were made (a narrow band is active nearly always).
    assert compared > 200 and polished > 0 and (band == (8.4, 8.6) or polished < compared)


def test_polishing_decision_at_the_margin():
    """Polishing is off only for an unconstrained minimiser strictly inside the box by
    more than OneStepQP._MARGIN (mm/s); decided as the reference decides it."""
    cfg = ControllerConfig()
    qp, ref = OneStepQP(cfg), ReferenceQP(cfg)
    j = np.array([-0.24, 0.041])
    J = np.diag(j)
    lam = np.asarray(cfg.lam)
    d_max = 1e3 * np.asarray(cfg.du_max)
    u_prev = np.asarray(cfg.u_nominal)  # the box of increments is +-du_max here
    margin = OneStepQP._MARGIN
    for side in range(4):
        for k in (0.5, 1.5):
            x = 0.5 * d_max  # wanted minimiser, mm/s
            i, sign = side // 2, 1.0 if side % 2 else -1.0
            x[i] = sign * (d_max[i] - k * margin)
            e = -x * (j ** 2 + lam) / j  # J' (J x + e) + lam x = 0, diagonal J, W = 1
            ybar = np.asarray(cfg.target) + e / 1e3
            res = qp.solve(ybar, J, np.asarray(cfg.target), u_prev)
            ref.solve(ybar, J, np.asarray(cfg.target), u_prev)
            assert res.ok
            assert qp._polishing == ref.polishing == (k < 1.0), (side, k)


# ----------------------------------------------------------------- baseline revision
@pytest.fixture(scope='module')
def base():
    core, why = load_core(BASELINE_REV)
    if core is None:
        pytest.skip('baseline core %s not available: %s' % (BASELINE_REV[:12], why))
    return core


NASTY = [np.nan, np.inf, -np.inf, 1e308, -1e308, 1e150, -1.0, 0.0, 1e-320, -0.0]
GARBAGE_VEC = [None, 'x', [1.0, 2.0, 3.0], [[1.0, 2.0]], [], [np.nan, 0.05], (0.01, 0.05),
               [1, 2], [True, 0.05], np.array([0.01, 0.05], dtype=np.float32),
               np.array([[0.01], [0.05]]), np.array([0.01, 0.05]).astype('>f8'),
               np.float64(0.01), 10 ** 400, [10 ** 400, 1.0], object(), [0.01, 0.05],
               np.array([0.01, np.inf]), np.array(['0.01', '0.05']), [np.float64(0.01), 0.05],
               np.array([0.012, 0.0211]), [0.0075, 0.0212 - 0.0043], np.ma.masked_array(
                   [0.01, 0.05]), np.matrix([0.01, 0.05])]
GARBAGE_MAT = [None, [1.0, 2.0], np.zeros((2, 2)), np.full((2, 2), 1e150), 'J',
               [[1e-300, 0.0], [0.0, 1e-300]], J_NOM.T, J_NOM.tolist(),
               np.asfortranarray(J_NOM), J_NOM.astype(np.float32), np.array([[np.nan, 0],
                                                                              [0, 1.0]]),
               J_NOM.reshape(1, 2, 2), J_NOM.reshape(4)]


def same(a, b):
    """Exactly the same value, type, dtype and shape (NaN equal to NaN)."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        assert type(a) is type(b) and a.dtype == b.dtype and a.shape == b.shape, (a, b)
        np.testing.assert_array_equal(a, b)
    elif isinstance(a, tuple):
        assert isinstance(b, tuple) and len(a) == len(b)
        for x, y in zip(a, b):
            same(x, y)
    else:
        assert type(a) is type(b), (a, b)
        assert a == b or (a != a and b != b), (a, b)


def test_safety_filter_and_supervisor_exactly_as_baseline(base):
    rng = np.random.default_rng(7)
    cfg = ControllerConfig()
    vectors = GARBAGE_VEC + [np.asarray(cfg.u_min) + rng.uniform(-0.2, 1.2, 2)
                             * (np.asarray(cfg.u_max) - np.asarray(cfg.u_min))
                             for _ in range(40)]
    for v in vectors:
        b, c = base.safety.as_vector(v), cur_safety.as_vector(v)
        assert (b is None) == (c is None)
        vf = cur_safety.vector_floats(v)
        assert (vf is None) == (c is None) and (vf is None or vf == tuple(c.tolist()))
        assert all(type(x) is float for x in vf or ())
    for m in GARBAGE_MAT + [J_NOM * rng.uniform(-3, 3, (2, 2)) for _ in range(10)]:
        c = cur_safety.as_matrix(m)
        mf = cur_safety.matrix_floats(m)
        assert (mf is None) == (c is None) and (mf is None or mf == tuple(c.ravel().tolist()))
        assert (base.safety.as_matrix(m) is None) == (c is None)
    bcfg = base.qp.ControllerConfig()
    fb, fc = base.safety.SafetyFilter(bcfg), cur_safety.SafetyFilter(cfg)
    same(fb.last_safe, fc.last_safe)
    for i, v in enumerate(vectors):
        assert fb.is_valid(v) == fc.is_valid(v) and fb.is_plausible(v) == fc.is_plausible(v)
        same(fb.sanitize(v), fc.sanitize(v))
        w = vectors[(7 * i + 3) % len(vectors)]
        if i % 11 == 0:
            same(fb.reset(v), fc.reset(v))
        same(fb.apply(v, w, fallback=vectors[(5 * i) % len(vectors)]),
             fc.apply(v, w, fallback=vectors[(5 * i) % len(vectors)]))
        same(fb.reference(w), fc.reference(w))
        same(fb.last_safe, fc.last_safe)
    # A fresh filter initialised from u_prev on its first use.
    for v in vectors:
        same(base.safety.SafetyFilter(bcfg).apply([1.0, 1.0], v),
             cur_safety.SafetyFilter(cfg).apply([1.0, 1.0], v))
    sb, sc = base.safety.Supervisor(bcfg), cur_safety.Supervisor(cfg)
    preds = [None, 'junk', (None, None), [0.0018, 0.0052]] + [
        (v, m) for v in vectors[::5] for m in GARBAGE_MAT[::3]] + [
        (np.asarray(cfg.target), J_NOM), [np.asarray(cfg.target), J_NOM.tolist()]]
    ages = [0.0, 0.2, 0.2001, -0.1, -0.1001, np.nan, np.inf, None, 'old', np.float64(0.05),
            True, [0.1]]
    flags = [dict(), dict(needs_prediction=False), dict(needs_target=False),
             dict(uses_u_prev=False), dict(measurement_ok=False), dict(model_available=False),
             dict(needs_prediction=False, needs_target=False, uses_u_prev=False)]
    for i, p in enumerate(preds):
        for j, age in enumerate(ages):
            y, u = vectors[(i + j) % len(vectors)], vectors[(3 * i + 2 * j) % len(vectors)]
            kw = flags[(i + j) % len(flags)]
            assert sb.check_inputs(p, age, y, u, **kw).value == \
                sc.check_inputs(p, age, y, u, **kw).value, (p, age, y, u, kw)
    results = [None, SimpleNamespace(ok=True, u_next=[0.01, 0.05]),
               SimpleNamespace(ok=1, u_next=[0.01, 0.05]), SimpleNamespace(ok=True),
               SimpleNamespace(ok=True, u_next=[np.nan, 0.05]), SimpleNamespace(ok=False)]
    for r in results:
        assert base.safety.Supervisor.check_qp(r).value == \
            cur_safety.Supervisor.check_qp(r).value
    for mode in ('hold', 'loglog'):
        ll = SimpleNamespace(invert=lambda y: np.asarray(cfg.u_nominal) * np.sqrt(
            np.asarray(y, float) / np.asarray(cfg.target)))
        sb, sc = base.safety.Supervisor(bcfg, mode, ll), cur_safety.Supervisor(cfg, mode, ll)
        same(sb.reset(vectors[-1]), sc.reset(vectors[-1]))
        for i, v in enumerate(vectors):
            reason = list(cur_safety.Reason)[i % len(cur_safety.Reason)]
            y = vectors[(i * 3) % len(vectors)]
            ub, rb, cb = sb.finalize(v, base.safety.Reason(reason.value), y, v)
            uc, rc, cc = sc.finalize(v, reason, y, v)
            same(ub, uc)
            assert rb.value == rc.value and cb == cc
        assert [n for n in sb.counts.values()] == [n for n in sc.counts.values()]


def test_target_helpers_exactly_as_baseline(base):
    s_map = np.linspace(0.0, 0.11, 57)
    h_map = 0.002 + 0.0005 * np.sin(40 * s_map)
    layers = [(base.targets.PreviousLayer(s_map, h_map), cur_targets.PreviousLayer(s_map, h_map)),
              (base.targets.PreviousLayer.substrate(), cur_targets.PreviousLayer.substrate()),
              (base.targets.PreviousLayer(), cur_targets.PreviousLayer())]
    positions = [0.0, 0.05, 0.11, -1.0, 1.0, np.nan, np.inf, np.float64(0.033), 0, 1,
                 np.array(0.07), np.array([0.01, np.nan, 0.2]), [0.02, 0.03], np.float32(0.04),
                 np.array(0.07, dtype=np.float32)]
    for b, c in layers:
        for s in positions:
            same(b.at(s), c.at(s))
    values = [0.0, 0.001, 0.004, 0.0045, -0.001, np.nan, np.inf, -np.inf, -0.0, 1,
              np.float64(0.003), np.array(0.002), np.array([0.001, 0.005, np.nan])]
    with np.errstate(invalid='ignore'):  # inf - inf, in both
        for h_star in values:
            for h_prev in values:
                for cap in (0.004, 0.0, 1, np.float64(0.002), np.nan, -0.001):
                    same(base.targets.increment_target(h_star, h_prev, cap),
                         cur_targets.increment_target(h_star, h_prev, cap))


class LogLog:
    A = np.array([[-0.8, 0.9], [-0.3, 0.6]])

    def __init__(self, mode, cfg):
        self.mode = mode
        self.b = np.log(np.asarray(cfg.target)) - self.A @ np.log(np.asarray(cfg.u_nominal))

    def invert(self, y):
        if self.mode == 'raise':
            raise FloatingPointError('inversion failed')
        if self.mode == 'nan':
            return [np.nan, 0.05]
        with np.errstate(all='ignore'):
            return np.exp(np.linalg.solve(self.A, np.log(np.asarray(y)) - self.b))


class ScriptedQP:
    """A duck-typed QP whose results are drawn per tick, garbage included."""

    def __init__(self, cfg, rng):
        self.config, self.rng = cfg, rng
        self.outcome = 'ok'

    def solve(self, ybar, J, y_target, u_prev):
        o = self.outcome
        if o == 'raise':
            raise RuntimeError('solver crashed')
        if o == 'none':
            return None
        u = {'ok': u_prev + 0.001, 'list': [0.01, 0.05], 'nan': [np.nan, 0.05],
             'huge': [1e300, -1e300], 'not_ok': u_prev}[o]
        return SimpleNamespace(ok=o != 'not_ok', status=o, u_next=u)


def near_a_bound(u, ref, cfg, eps=1e-12):
    """True if a component of u is within eps of the box reachable from ref."""
    lo = np.maximum(cfg.u_min, ref - np.asarray(cfg.du_max))
    hi = np.minimum(cfg.u_max, ref + np.asarray(cfg.du_max))
    return bool(np.any(np.abs(u - lo) <= eps) or np.any(np.abs(u - hi) <= eps))


@pytest.mark.parametrize('seed', range(6))
def test_strategies_match_baseline(base, seed):
    rng = np.random.default_rng(seed)
    ticks = 0
    for case in range(40):
        band = BANDS[rng.integers(len(BANDS))]
        alpha = float(rng.choice([0.05, 0.3, 1.0]))
        kind = ['rnn', 'rnn', 'rnn', 'scripted', 'baseline', 'loglog'][rng.integers(6)]
        fallback = ['hold', 'loglog'][rng.integers(2)]
        mode = ['good', 'good', 'raise', 'nan'][rng.integers(4)]
        cfg = ControllerConfig(vpd_band=band, alpha=alpha)
        # the reference has no input prior: it is off here (the paper's QP)
        bcfg = base.qp.ControllerConfig(**{k: v for k, v in cfg.to_dict().items()
                                           if k != 'input_prior'})
        tol = tolerance(cfg)
        if kind == 'scripted':
            qb = qc = ScriptedQP(cfg, rng)
            sb = base.strategies.PredictiveStrategy(qb, bcfg, fallback, LogLog(mode, cfg))
            sc = cur_strategies.PredictiveStrategy(qc, cfg, fallback, LogLog(mode, cfg))
        else:
            sb = base.strategies.make_strategy(kind, bcfg, loglog=LogLog(mode, cfg),
                                               fallback=fallback)
            sc = cur_strategies.make_strategy(kind, cfg, loglog=LogLog(mode, cfg),
                                              fallback=fallback)
        Y, U = np.asarray(cfg.target), np.asarray(cfg.u_nominal)
        u_top, du_max = np.asarray(cfg.u_max), np.asarray(cfg.du_max)
        ref = None
        if rng.random() < 0.7:
            u0 = U * rng.uniform(0.5, 1.5, 2)
            ref = sc.reset_layer(u0)
            same(sb.reset_layer(u0), ref)
        last = U
        overflowed = False
        for k in range(25):
            r = rng.random()
            u_prev = last if r < 0.6 else (
                last + rng.uniform(-0.005, 0.005, 2) if r < 0.85
                else GARBAGE_VEC[rng.integers(len(GARBAGE_VEC))])
            ybar, J = Y * rng.uniform(0.5, 1.5, 2), J_NOM * rng.uniform(-2.0, 2.0, (2, 2))
            r = rng.random()
            pred = (ybar, J) if r < 0.7 else [
                None, (GARBAGE_VEC[rng.integers(len(GARBAGE_VEC))], J),
                (ybar, GARBAGE_MAT[rng.integers(len(GARBAGE_MAT))]), 'junk', [ybar, J],
                (ybar.tolist(), J.tolist()), (ybar, J, ybar), np.array([ybar, ybar])][
                rng.integers(8)]
            ctx = dict(
                u_prev=u_prev,
                y_target=Y * rng.uniform(0.2, 2.5, 2) if rng.random() < 0.85
                else GARBAGE_VEC[rng.integers(len(GARBAGE_VEC))],
                prediction=pred,
                prediction_age_s=[0.0, 0.0, 0.1, 0.2, 0.2001, -0.05, -0.2, np.nan, None,
                                  'old', np.float64(0.05)][rng.integers(11)],
                now=0.1 * k, measurement_ok=bool(rng.random() > 0.05),
                model_available=bool(rng.random() > 0.05),
                predicted_outputs=None if rng.random() < 0.85 else
                [(True, False), (False, True), (False, False)][rng.integers(3)])
            if kind == 'scripted':
                qb.outcome = ['ok', 'ok', 'list', 'nan', 'huge', 'not_ok', 'raise',
                              'none'][rng.integers(8)]
            try:
                ob = sb.step(base.strategies.TickContext(**ctx))
            except OverflowError:
                # the baseline raised on a target too large for a float with an output
                # mask; the current core answers (a strategy that needs the target falls
                # back with a reason) with a finite command in the box
                oc = sc.step(cur_strategies.TickContext(**ctx))
                assert oc.reason.value != 'ok' or not sc.needs_target
                assert np.all(np.isfinite(oc.u)) and np.all(oc.u >= np.asarray(cfg.u_min)) \
                    and np.all(oc.u <= u_top)
                overflowed = True
                break   # from here the two hold different last commands
            except Exception as exc:  # noqa: B902 -- the same input must fail the same way
                with pytest.raises(type(exc)):
                    sc.step(cur_strategies.TickContext(**ctx))
                continue
            oc = sc.step(cur_strategies.TickContext(**ctx))
            assert ob.reason.value == oc.reason.value, (case, k, ob.reason, oc.reason)
            assert ob.action.value == oc.action.value and ob.qp_status == oc.qp_status
            for f in ('ybar', 'J', 'y_target'):
                same(np.asarray(getattr(ob, f), float), getattr(oc, f))
            np.testing.assert_allclose(oc.u, ob.u, rtol=0, atol=tol)
            np.testing.assert_allclose(oc.du, ob.du, rtol=0, atol=tol)
            # ybar + J (u - u_lin): rounding of J d (|d| < 2 (u_max + du_max)) and J times
            # the difference in u.
            aJ = np.abs(ob.J)
            bound = 1e-12 * (np.abs(ob.ybar) + aJ @ (2.0 * (u_top + du_max))) + aJ @ [tol, tol]
            assert np.array_equal(np.isnan(ob.predicted_y), np.isnan(oc.predicted_y))
            ok = ~np.isnan(ob.predicted_y)
            assert np.all(np.abs(oc.predicted_y - ob.predicted_y)[ok] <= bound[ok] + 1e-18)
            if ob.clipped != oc.clipped:  # only where the candidate sits on a rate bound
                assert ref is not None and near_a_bound(oc.u, ref, cfg), (case, k)
            assert oc.u.dtype == np.float64 and oc.du.shape == (2,)
            ref = last = oc.u
            ticks += 1
            if rng.random() < 0.05:
                u0 = GARBAGE_VEC[rng.integers(len(GARBAGE_VEC))] if rng.random() < 0.5 \
                    else U * rng.uniform(0.2, 3.0, 2)
                ref = sc.reset_layer(u0)
                same(sb.reset_layer(u0), ref)
        if overflowed:
            continue
        assert [n for n in sb.supervisor.counts.values()] == \
            [n for n in sc.supervisor.counts.values()]
        same(sb.last_command, sc.last_command) if sb.last_command is None else \
            np.testing.assert_allclose(sc.last_command, sb.last_command, rtol=0, atol=tol)
    assert ticks > 40 * 24


def test_qp_failures_as_baseline(base):
    cfg = ControllerConfig()
    qb, qc = base.qp.OneStepQP(base.qp.ControllerConfig()), OneStepQP(cfg)
    Y, U = np.asarray(cfg.target), np.asarray(cfg.u_nominal)
    bad = [dict(ybar=[np.nan, 0.0018]), dict(J=[[np.inf, 0], [0, 1]]),
           dict(y_target=[0.0, np.nan]), dict(u_prev=[np.nan, 0.06]), dict(J=[1.0, 2.0]),
           dict(ybar='x'), dict(J=[[1e200, 1e200], [1e200, 1e200]]), dict(u_prev=[1, 2, 3]),
           dict(u_prev='u'), dict(ybar=[[0.0018, 0.0052]]), dict(J=J_NOM.reshape(4)),
           dict(u_prev=[1e306, 0.05]), dict(ybar=[1e308, -1e308]), dict(J=J_NOM.tolist()),
           dict(u_prev=(0.0075, 0.0635)), dict(ybar=[10 ** 400, 0.0])]
    for b in bad:
        args = dict(ybar=Y, J=J_NOM, y_target=Y + 1e-4, u_prev=U)
        args.update(b)
        rb, rc = qb.solve(**args), qc.solve(**args)
        assert (rb.ok, rb.status) == (rc.ok, rc.status), b
        if rb.ok:
            np.testing.assert_allclose(rc.u_next, rb.u_next, rtol=0, atol=tolerance(cfg))
        else:
            assert rb.iterations == rc.iterations
            same(rb.du, rc.du)
            same(rb.u_next, rc.u_next)
    assert (qb.solve_count, qb.fail_count) == (qc.solve_count, qc.fail_count)

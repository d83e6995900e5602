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

"""One-step-ahead predictive control QP (paper Section II.E, Table of Section IV.C.1).

At control step k the prediction gives the free response ``ybar`` = ybar_{k+1} and the
input Jacobian ``J`` = J_k about the previous input ``u_prev`` = u_{k-1}.  The increment
``du`` solves

    min_du ||W (J du + ybar - y*)||^2 + du' Lambda du
           + sum_i rho_i ((u_prev,i + du_i - u*_i) / (u_max,i - u_min,i))^2
    s.t.   |du| <= du_max,   u_min <= u_prev + du <= u_max,
           [optional] vpd_min <= (v_W,prev + dv_W) / (v_T,prev + dv_T) <= vpd_max,

and the applied input is u_k = u_prev + alpha du.

The last term (``input_prior`` rho, off by default: the paper's QP) is a prior on the
input itself: an input a whole box width from the nominal u* costs rho_i (in mm^2, like a
squared output error of sqrt(rho_i) mm).  Lambda only slows the approach to the model's
optimum; over the periods of a layer the one-step law still walks to the input that the
model says fits the targets, however far into a corner of the box that lies.  Where the
model is wrong (a plant it was not trained on) those corners are where it is most wrong,
and the prior keeps the inputs where the model was identified unless the predicted gain
pays for the distance.

Units of the public API are SI: u = [v_T, v_W] in m/s, y = [dh, w] in m, J in
m/(m/s) = s.  Internally everything is scaled to mm (u and y times 1e3) before it reaches
OSQP, whose tolerances are absolute: in SI a 0.1 mm/s increment would be 1e-4 and sit at
the level of a 1e-6 tolerance.  J is dimensionless in that scaling (mm/(mm/s) = s), and
Lambda and W are the same numbers in both unit systems because the whole cost scales by
1e-6 between mm and m.
"""

from dataclasses import dataclass, fields
import math
import time
from typing import Any, Mapping, Optional, Sequence, Tuple

import numpy as np
import osqp
from scipy import sparse

from .floats import pair, quad

__all__ = [
    'ControllerConfig',
    'NODE_PARAMS',
    'OK_STATUSES',
    'OneStepQP',
    'QPResult',
    'box_increment_bounds',
]

#: geometry_controller parameter name -> ControllerConfig field.
NODE_PARAMS = {
    'regularisation': 'lam', 'weights': 'weights', 'max_increment': 'du_max',
    'input_min': 'u_min', 'input_max': 'u_max', 'step_size': 'alpha',
    'control_rate': 'control_rate', 'target': 'target', 'nominal_input': 'u_nominal',
    'vpd_band': 'vpd_band', 'fallback': 'fallback', 'input_prior': 'input_prior',
    'max_layer_height_target': 'dh_max_target', 'qp_max_iterations': 'max_iter',
}

#: Internal scale factor: SI (m, m/s) to the solver's mm, mm/s.
MM = 1e3

#: OSQP statuses that count as a usable solution.  'solved inaccurate' is deliberately
#: not in here: it means OSQP stopped on the looser inaccurate tolerances (usually max
#: iterations on badly scaled data); on a 2-variable problem that only happens with
#: nonsensical model data, and applying such a command is worse than falling back.
OK_STATUSES = ('solved',)

_Pair = Tuple[float, float]


def _pair(name: str, value: Any) -> _Pair:
    try:
        arr = np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(
            f'ControllerConfig.{name} = {value!r}: expected two numbers') from None
    if arr.shape != (2,):
        raise ValueError(f'ControllerConfig.{name} = {value!r}: expected two numbers')
    return (float(arr[0]), float(arr[1]))


@dataclass
class ControllerConfig:
    """Controller parameters, SI units; defaults are the paper's (Table, Section IV.C.1).

    Attributes:
        lam: Lambda = diag(lam), regularisation of (dv_T, dv_W); dimensionless, >= 0.
        weights: W = diag(weights) on (dh, w) tracking errors; dimensionless, >= 0.
        du_max: maximum increment per control step (dv_T, dv_W), m/s, > 0.
        u_min: lower input bounds (v_T, v_W), m/s, > 0.
        u_max: upper input bounds (v_T, v_W), m/s, > u_min.
        alpha: step size of u_k = u_{k-1} + alpha du_k, in (0, 1].
        control_rate: control / prediction update rate, Hz, > 0.
        target: nominal target (dh*, w*), m, > 0.
        u_nominal: nominal input (v_T*, v_W*), m/s, within [u_min, u_max].
        input_prior: rho = (rho_vT, rho_vW), weight of each input's distance from
            u_nominal relative to its box width (mm^2, the output errors' unit), >= 0;
            (0, 0): off (the paper's QP).
        vpd_band: None, or (vpd_min, vpd_max) bounds on the volume per distance
            v_W / v_T (dimensionless), 0 < vpd_min < vpd_max, reachable inside the box.
        stale_after_periods: a prediction older than this many control periods is stale.
        fallback: 'hold' (hold the last safe command) or 'loglog' (invert the static
            log-log model) when the per-tick law cannot be trusted.
        dh_max_target: cap on the per-layer height target, m (see targets.layer_target).
        eps_abs, eps_rel: OSQP tolerances, in the solver's mm units.
        max_iter: OSQP iteration cap per solve.
    """

    lam: _Pair = (0.01, 0.1)
    weights: _Pair = (1.0, 1.0)
    du_max: _Pair = (0.002, 0.00423)
    u_min: _Pair = (0.002, 0.0212)
    u_max: _Pair = (0.015, 0.1058)
    alpha: float = 0.3
    control_rate: float = 10.0
    target: _Pair = (0.0018, 0.0052)
    u_nominal: _Pair = (0.0075, 0.0635)
    input_prior: _Pair = (0.0, 0.0)
    vpd_band: Optional[_Pair] = None
    stale_after_periods: float = 2.0
    fallback: str = 'hold'
    dh_max_target: float = 0.004
    eps_abs: float = 1e-7
    eps_rel: float = 1e-7
    max_iter: int = 4000

    _PAIRS = ('lam', 'weights', 'du_max', 'u_min', 'u_max', 'target', 'u_nominal',
              'input_prior')
    _FALLBACKS = ('hold', 'loglog')

    def __post_init__(self):
        # Normalise lists (YAML, ROS parameters) to tuples of floats; range checks are
        # left to validate() so a config can be built, inspected and then rejected.
        for name in self._PAIRS:
            setattr(self, name, _pair(name, getattr(self, name)))
        band = self.vpd_band
        if band is not None and not (isinstance(band, (list, tuple)) and len(band) == 0):
            self.vpd_band = _pair('vpd_band', band)
        else:
            self.vpd_band = None

    @property
    def period(self) -> float:
        """Control period, s."""
        return 1.0 / self.control_rate

    @property
    def stale_after_s(self) -> float:
        """Age above which a prediction is stale, s."""
        return self.stale_after_periods * self.period

    @classmethod
    def from_mapping(cls, params: Mapping[str, Any]) -> 'ControllerConfig':
        """Build from a flat mapping of field names (e.g. ROS parameters); unknown keys fail."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(params) - known)
        if unknown:
            raise ValueError(
                f'ControllerConfig: unknown parameter(s) {unknown}; allowed: {sorted(known)}')
        return cls(**dict(params))

    @classmethod
    def from_node_params(cls, params: Mapping[str, Any]) -> 'ControllerConfig':
        """Build from geometry_controller parameters (names of its YAML, see NODE_PARAMS).

        Keys that are not controller fields (strategy, loglog_path, ...) are ignored, so
        the node's whole parameter dict can be passed; `vpd_band` [0, 0] means off.
        """
        kw = {field: params[name] for name, field in NODE_PARAMS.items() if name in params}
        band = kw.get('vpd_band')
        if band is not None:
            band = [float(v) for v in band]
            kw['vpd_band'] = tuple(band) if len(band) == 2 and band[1] > 0.0 else None
        return cls(**kw)

    def to_dict(self) -> dict:
        """Plain dict of the fields (tuples become lists), for logging or YAML."""
        out = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out

    def validate(self) -> 'ControllerConfig':
        """Check every field; raise ValueError naming the field, its value and the range.

        Returns self, so ``ControllerConfig(...).validate()`` can be chained.
        """
        def fail(name, value, allowed):
            raise ValueError(f'ControllerConfig.{name} = {value!r} is invalid; allowed: {allowed}')

        def finite(name, v):
            if not all(math.isfinite(x) for x in np.atleast_1d(v)):
                fail(name, v, 'finite numbers')

        for name in self._PAIRS:
            finite(name, getattr(self, name))
        for name in ('lam', 'weights', 'input_prior'):
            if min(getattr(self, name)) < 0.0:
                fail(name, getattr(self, name), 'each >= 0')
        if min(self.du_max) <= 0.0:
            fail('du_max', self.du_max, 'each > 0 (m/s per step)')
        if min(self.u_min) <= 0.0:
            fail('u_min', self.u_min, 'each > 0 (m/s)')
        if any(hi <= lo for lo, hi in zip(self.u_min, self.u_max)):
            fail('u_max', self.u_max, f'each > u_min = {self.u_min} (m/s)')
        if min(self.target) <= 0.0:
            fail('target', self.target, 'each > 0 (m)')
        if any(not lo <= v <= hi for v, lo, hi in zip(self.u_nominal, self.u_min, self.u_max)):
            fail('u_nominal', self.u_nominal, f'within [{self.u_min}, {self.u_max}] (m/s)')
        if not (isinstance(self.alpha, (int, float)) and math.isfinite(self.alpha)
                and 0.0 < self.alpha <= 1.0):
            fail('alpha', self.alpha, '(0, 1]')
        for name in ('control_rate', 'stale_after_periods', 'dh_max_target', 'eps_abs'):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                fail(name, v, '> 0')
        if not (isinstance(self.eps_rel, (int, float)) and math.isfinite(self.eps_rel)
                and self.eps_rel >= 0):
            fail('eps_rel', self.eps_rel, '>= 0')
        if not (isinstance(self.max_iter, int) and not isinstance(self.max_iter, bool)
                and self.max_iter >= 1):
            fail('max_iter', self.max_iter, 'integer >= 1')
        if self.fallback not in self._FALLBACKS:
            fail('fallback', self.fallback, f'one of {self._FALLBACKS}')
        if self.vpd_band is not None:
            vmin, vmax = self.vpd_band
            if not (math.isfinite(vmin) and math.isfinite(vmax) and 0.0 < vmin < vmax):
                fail('vpd_band', self.vpd_band, '0 < vpd_min < vpd_max, finite (v_W / v_T)')
            # The ratios reachable inside the box are [vW_min / vT_max, vW_max / vT_min].
            r_lo = self.u_min[1] / self.u_max[0]
            r_hi = self.u_max[1] / self.u_min[0]
            if vmin > r_hi or vmax < r_lo:
                fail('vpd_band', self.vpd_band,
                     f'must overlap the ratios reachable in the box [{r_lo:.4g}, {r_hi:.4g}]')
        return self


@dataclass
class QPResult:
    """Outcome of one OneStepQP.solve, SI units.

    Attributes:
        du: increment du_k, m/s (zeros when not ok).
        u_next: u_prev + alpha du_k, m/s (equal to u_prev when not ok).
        status: OSQP status string, or a short reason when OSQP was not called.
        ok: True only for OK_STATUSES; anything else must not be applied.
        iterations: ADMM iterations (0 when OSQP was not called).
        solve_time: wall-clock time of update + solve, s.
        cost: objective ||W(J du + ybar - y*)||^2 + du' Lambda du at du, m^2 (nan if not ok).
    """

    du: np.ndarray
    u_next: np.ndarray
    status: str
    ok: bool
    iterations: int = 0
    solve_time: float = 0.0
    cost: float = float('nan')


def box_increment_bounds(u_prev: np.ndarray, du_max: np.ndarray, u_min: np.ndarray,
                         u_max: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Return (lo, hi) on du for |du| <= du_max and u_min <= u_prev + du <= u_max.

    Any consistent unit (m/s or mm/s).

    When u_prev is itself outside [u_min - du_max, u_max + du_max] the two constraints
    cannot both hold; that component is then pinned to a full step towards the box
    (du = +du_max below it, -du_max above it), so the command re-enters the box as fast as
    the rate limit allows and the problem stays feasible.
    """
    lo = np.maximum(-du_max, u_min - u_prev)
    hi = np.minimum(du_max, u_max - u_prev)
    bad = lo > hi
    if np.any(bad):
        toward = np.where(u_prev < u_min, du_max, -du_max)
        lo = np.where(bad, toward, lo)
        hi = np.where(bad, toward, hi)
    return lo, hi


def _increment_bounds(u: float, u_min: float, u_max: float, du_max: float):
    """box_increment_bounds for one input on floats: (lo, hi) on du."""
    lo, hi = u_min - u, u_max - u
    lo = lo if lo > -du_max else -du_max
    hi = hi if hi < du_max else du_max
    if lo > hi:
        lo = hi = du_max if u < u_min else -du_max
    return lo, hi


def _cost(J, W2, lam, e, du):
    with np.errstate(all='ignore'):  # huge (finite) model data may overflow to inf
        r = J @ du + e
        return float(r @ (W2 * r) + du @ (lam * du))


_isfinite = math.isfinite


class OneStepQP:
    """The paper's one-step-ahead QP, set up once in OSQP and updated every tick.

    The problem has a fixed sparsity pattern: P is the full upper triangle of the 2x2
    Hessian (3 stored entries, kept even when an entry is zero), and A is I_2 stacked on
    the two VPD rows when ``config.vpd_band`` is set.  The VPD band
    vpd_min (v_T + dv_T) <= v_W + dv_W <= vpd_max (v_T + dv_T) is linear in du with
    constant rows [-vpd_min, 1] and [-vpd_max, 1]; only its bounds depend on u_prev, so
    each solve updates Px, q, l and u but never Ax.

    Polishing is on whenever a constraint is active at the optimum; it is switched off for
    solves whose unconstrained minimiser is strictly feasible, because there it cannot
    improve the ADMM solution and OSQP 1.x prints 'Polishing not needed' on stdout for
    each such solve (ignoring verbose=False), which would flood a 10 Hz node's log.

    Per tick, the 2x2 algebra (H, g, the bounds, the unconstrained minimiser, the clips,
    the cost) is done on Python floats, and OSQP gets preallocated arrays filled in place;
    the checks are those of the array formulation (shapes, finite inputs, finite problem
    data, the OSQP status, a finite solution).
    """

    _MARGIN = 1e-6  # mm/s (or mm/s-equivalent row units): 'strictly feasible' margin

    def __init__(self, config: Optional[ControllerConfig] = None):
        self.config = (config if config is not None else ControllerConfig()).validate()
        c = self.config
        self._lam = np.asarray(c.lam, float)
        self._W2 = np.asarray(c.weights, float) ** 2
        self._si_box = (np.asarray(c.du_max, float), np.asarray(c.u_min, float),
                        np.asarray(c.u_max, float))
        self._du_max, self._u_min, self._u_max = (b * MM for b in self._si_box)
        self._alpha = float(c.alpha)
        rows = [[1.0, 0.0], [0.0, 1.0]]
        if c.vpd_band is not None:
            rows += [[-c.vpd_band[0], 1.0], [-c.vpd_band[1], 1.0]]
        self._A_dense = np.asarray(rows, float)
        self._A = sparse.csc_matrix(self._A_dense)
        self._m = self._A.shape[0]
        # Placeholder Hessian, all three upper-triangular entries stored (non-zero) so the
        # pattern that every later update of Px relies on is fixed here.
        P0 = sparse.csc_matrix(
            (np.array([2.0 * (1.0 + self._lam[0]), 1.0, 2.0 * (1.0 + self._lam[1])]),
             np.array([0, 0, 1]), np.array([0, 1, 3])), shape=(2, 2))
        self._P_nnz = P0.nnz
        l0 = np.concatenate([-self._du_max, np.full(self._m - 2, -np.inf)])
        u0 = np.concatenate([self._du_max, np.full(self._m - 2, np.inf)])
        self._prob = osqp.OSQP()
        self._prob.setup(P0, np.zeros(2), self._A, l0, u0, warm_starting=True,
                         verbose=False, polishing=True, eps_abs=c.eps_abs, eps_rel=c.eps_rel,
                         max_iter=c.max_iter)
        self._polishing = True
        self.solve_count = 0
        self.fail_count = 0
        self.last_result: Optional[QPResult] = None
        # per-tick data as floats (the same numbers as the arrays above)
        self._w2_f = tuple(self._W2.tolist())
        self._lam_f = tuple(self._lam.tolist())
        self._box_mm_f = tuple(tuple(b.tolist()) for b in
                               (self._du_max, self._u_min, self._u_max))
        self._box_si_f = tuple(tuple(b.tolist()) for b in self._si_box)
        self._vpd_f = None if c.vpd_band is None else tuple(float(v) for v in c.vpd_band)
        # the input prior per input in mm units: rho_i / r_i^2 and u*_i (None: off)
        self._prior_f = None
        if any(v > 0.0 for v in c.input_prior):
            self._prior_f = tuple(
                (float(rho) / ((hi - lo) * MM) ** 2, float(un) * MM)
                for rho, lo, hi, un in zip(c.input_prior, c.u_min, c.u_max, c.u_nominal))

    @property
    def P_nnz(self) -> int:
        """Stored entries of the Hessian pattern set up in OSQP (always 3)."""
        return self._P_nnz

    @property
    def A_shape(self) -> Tuple[int, int]:
        """Shape of the constraint matrix: (2, 2), or (4, 2) with the VPD band."""
        return self._A.shape

    def reset(self) -> None:
        """Forget the warm start (call at a layer boundary)."""
        self._prob.warm_start(x=np.zeros(2), y=np.zeros(self._m))

    def _fail(self, u_prev, status, t0, iterations=0) -> QPResult:
        self.fail_count += 1
        u = np.array(u_prev, dtype=float, copy=True).reshape(-1)
        if u.shape != (2,):
            u = np.full(2, np.nan)
        res = QPResult(du=np.zeros(2), u_next=u, status=status, ok=False,
                       iterations=iterations, solve_time=time.perf_counter() - t0)
        self.last_result = res
        return res

    def bounds(self, u_prev: Sequence[float]) -> Tuple[np.ndarray, np.ndarray]:
        """Constraint bounds (l, u) on A du for u_prev in m/s; returned in m/s (SI)."""
        lo, hi = self._bounds_mm(np.asarray(u_prev, float) * MM)
        return lo / MM, hi / MM

    def _bounds_mm(self, up):
        lo, hi = box_increment_bounds(up, self._du_max, self._u_min, self._u_max)
        if self._m == 2:
            return lo, hi
        vmin, vmax = self.config.vpd_band
        # Row r0 = -vmin dvT + dvW >= vmin vT_prev - vW_prev, row r1 = -vmax dvT + dvW <=
        # vmax vT_prev - vW_prev.
        b0 = vmin * up[0] - up[1]
        b1 = vmax * up[0] - up[1]
        # Over the box of increments, r0 is largest at (lo_T, hi_W), r1 smallest at
        # (hi_T, lo_W).  If u_prev is so far outside the band that one step cannot reach
        # it, relax the violated bound to that extreme: the only feasible point is then the
        # corner that moves v_W / v_T towards the band as fast as the limits allow.
        r0_max = -vmin * lo[0] + hi[1]
        r1_min = -vmax * hi[0] + lo[1]
        b0 = min(b0, r0_max)
        b1 = max(b1, r1_min)
        return (np.array([lo[0], lo[1], b0, -np.inf]),
                np.array([hi[0], hi[1], np.inf, b1]))

    def _set_polishing(self, on: bool) -> None:
        if on != self._polishing:
            self._prob.update_settings(polishing=on)
            self._polishing = on

    @staticmethod
    def _parse(ybar, J, y_target, u_prev):
        """(ybar, J row major, y_target, u_prev) as Python floats and None, or four Nones
        and the u_next of the failed result when an input is malformed.

        The rules are np.asarray(x, dtype=float) with the exact shapes (2,), (2, 2), (2,),
        (2,); float64 arrays and lists of floats are read without numpy.
        """
        yb, jq, yt, up = pair(ybar), quad(J), pair(y_target), pair(u_prev)
        if yb is not None and jq is not None and yt is not None and up is not None:
            return yb, jq, yt, up, None
        try:
            ybar = np.asarray(ybar, dtype=float)
            J = np.asarray(J, dtype=float)
            y_target = np.asarray(y_target, dtype=float)
            up_si = np.asarray(u_prev, dtype=float)
        except (TypeError, ValueError, OverflowError):
            return None, None, None, None, np.full(2, np.nan)
        if ybar.shape != (2,) or J.shape != (2, 2) or y_target.shape != (2,) or \
                up_si.shape != (2,):
            return None, None, None, None, (np.full(2, np.nan) if up_si.shape != (2,)
                                            else up_si)
        return (ybar.tolist(), tuple(J.reshape(4).tolist()), y_target.tolist(),
                up_si.tolist(), None)

    def solve(self, ybar: Sequence[float], J: Sequence[Sequence[float]],
              y_target: Sequence[float], u_prev: Sequence[float]) -> QPResult:
        """Solve one tick.

        Args:
            ybar: free response ybar_{k+1} = [dh, w], m.
            J: input Jacobian J_k (2x2), m/(m/s) = s; rows (dh, w), columns (v_T, v_W).
            y_target: target y*_{k+1} = [dh*, w*], m.
            u_prev: previous input u_{k-1} = [v_T, v_W], m/s.

        Returns:
            QPResult in SI.  Not ok (and nothing passed to OSQP) when an input is
            malformed or non-finite or the problem data overflow; not ok when the OSQP
            status is not in OK_STATUSES.
        """
        t0 = time.perf_counter()
        self.solve_count += 1
        isfinite = _isfinite
        yb, jq, yt, up, bad_u = self._parse(ybar, J, y_target, u_prev)
        if yb is None:
            return self._fail(bad_u, 'invalid input', t0)
        yb0, yb1 = yb
        j00, j01, j10, j11 = jq
        yt0, yt1 = yt
        u0, u1 = up
        if not (isfinite(yb0) and isfinite(yb1) and isfinite(j00) and isfinite(j01)
                and isfinite(j10) and isfinite(j11) and isfinite(yt0) and isfinite(yt1)
                and isfinite(u0) and isfinite(u1)):
            return self._fail(up, 'invalid input', t0)
        # Solver units (mm).  Python floats overflow to inf and inf - inf gives nan, as
        # numpy does under errstate(all='ignore'); only a division by zero raises.
        up0, up1 = u0 * MM, u1 * MM
        e0, e1 = (yb0 - yt0) * MM, (yb1 - yt1) * MM
        w0, w1 = self._w2_f
        a, b = j00 * w0, j10 * w1  # J' W'W, row 0
        c, d = j01 * w0, j11 * w1  # row 1
        lam0, lam1 = self._lam_f
        h00 = a * j00 + b * j10 + lam0
        h01 = a * j01 + b * j11
        h10 = c * j00 + d * j10
        h11 = c * j01 + d * j11 + lam1
        g0 = a * e0 + b * e1
        g1 = c * e0 + d * e1
        prior = self._prior_f
        if prior is not None:
            (k0, un0), (k1, un1) = prior
            h00 += k0
            h11 += k1
            g0 += k0 * (up0 - un0)
            g1 += k1 * (up1 - un1)
        p0, p1, p2, q0, q1 = 2.0 * h00, 2.0 * h01, 2.0 * h11, 2.0 * g0, 2.0 * g1
        # Increment box (box_increment_bounds, in mm).
        (dm0, dm1), (n0, n1), (x0, x1) = self._box_mm_f
        lo0, hi0 = _increment_bounds(up0, n0, x0, dm0)
        lo1, hi1 = _increment_bounds(up1, n1, x1, dm1)
        vpd = self._vpd_f
        if vpd is not None:  # see _bounds_mm
            vmin, vmax = vpd
            b0 = min(vmin * up0 - up1, -vmin * lo0 + hi1)
            b1 = max(vmax * up0 - up1, -vmax * hi0 + lo1)
            band_ok = b0 == b0 and b1 == b1
        else:
            band_ok = True
        if not (isfinite(p0) and isfinite(p1) and isfinite(p2) and isfinite(q0)
                and isfinite(q1) and band_ok):
            return self._fail(up, 'nonfinite problem data', t0)
        # Decide polishing from the unconstrained minimiser H x = -g (see the class
        # docstring): Gaussian elimination with partial pivoting; a zero pivot (singular
        # H) counts as not interior.
        interior = False
        if abs(h10) > abs(h00):
            r00, r01, r10, r11, s0, s1 = h10, h11, h00, h01, -g1, -g0
        else:
            r00, r01, r10, r11, s0, s1 = h00, h01, h10, h11, -g0, -g1
        if r00 != 0.0:
            f = r10 / r00
            piv = r11 - f * r01
            if piv != 0.0:
                xf1 = (s1 - f * s0) / piv
                xf0 = (s0 - r01 * xf1) / r00
                m = self._MARGIN
                interior = (isfinite(xf0) and isfinite(xf1)
                            and lo0 + m < xf0 < hi0 - m and lo1 + m < xf1 < hi1 - m)
                if interior and vpd is not None:
                    a0 = -vmin * xf0 + xf1
                    a1 = -vmax * xf0 + xf1
                    interior = (isfinite(a0) and isfinite(a1)
                                and b0 + m < a0 and a1 < b1 - m)
        self._set_polishing(not interior)
        # OSQP's public interface: new data in, solve, the status checked below
        if vpd is None:
            lv, uv = np.array([lo0, lo1]), np.array([hi0, hi1])
        else:
            lv = np.array([lo0, lo1, b0, -np.inf])
            uv = np.array([hi0, hi1, np.inf, b1])
        self._prob.update(Px=np.array([p0, p1, p2]), q=np.array([q0, q1]), l=lv, u=uv)
        res = self._prob.solve(raise_error=False)
        status = str(res.info.status)
        iters = int(res.info.iter)
        x = res.x
        x = np.asarray(x, dtype=float)
        if status not in OK_STATUSES or x.shape != (2,):
            xs = None
        else:
            xs = x.tolist()
            if not (isfinite(xs[0]) and isfinite(xs[1])):
                xs = None
        if xs is None:
            # Do not warm-start the next tick from a failed iterate.
            self.reset()
            return self._fail(up, status if status not in OK_STATUSES
                              else 'nonfinite solution', t0, iters)
        # ADMM satisfies the box to eps only; clip so du is exactly within it, in the
        # solver's units and again in SI (the division by MM can round past a bound).
        v0, v1 = xs
        v0 = lo0 if v0 < lo0 else (hi0 if v0 > hi0 else v0)
        v1 = lo1 if v1 < lo1 else (hi1 if v1 > hi1 else v1)
        v0, v1 = v0 / MM, v1 / MM
        (ds0, ds1), (ns0, ns1), (xs0, xs1) = self._box_si_f
        lo0, hi0 = _increment_bounds(u0, ns0, xs0, ds0)
        lo1, hi1 = _increment_bounds(u1, ns1, xs1, ds1)
        du0 = lo0 if v0 < lo0 else (hi0 if v0 > hi0 else v0)
        du1 = lo1 if v1 < lo1 else (hi1 if v1 > hi1 else v1)
        alpha = self._alpha
        # Cost in SI: ||W (J du + e)||^2 + du' Lambda du, e = ybar - y* (via the mm value).
        r0 = j00 * du0 + j01 * du1 + e0 / MM
        r1 = j10 * du0 + j11 * du1 + e1 / MM
        cost = (r0 * (w0 * r0) + r1 * (w1 * r1)) + (du0 * (lam0 * du0) + du1 * (lam1 * du1))
        if prior is not None:   # in SI as the rest: k_i (mm units) times (m/s)^2
            d0, d1 = u0 + du0 - un0 / MM, u1 + du1 - un1 / MM
            cost += k0 * d0 * d0 + k1 * d1 * d1
        result = QPResult(du=np.array((du0, du1)),
                          u_next=np.array((u0 + alpha * du0, u1 + alpha * du1)),
                          status=status, ok=True, iterations=iters,
                          solve_time=time.perf_counter() - t0, cost=cost)
        self.last_result = result
        return result

    def cost(self, du: Sequence[float], ybar: Sequence[float], J: Sequence[Sequence[float]],
             y_target: Sequence[float], u_prev: Optional[Sequence[float]] = None) -> float:
        """Objective ||W(J du + ybar - y*)||^2 + du' Lambda du in SI (m^2), for checks;
        with the input prior on, its term too (it needs `u_prev`)."""
        du = np.asarray(du, float)
        e = np.asarray(ybar, float) - np.asarray(y_target, float)
        out = _cost(np.asarray(J, float), self._W2, self._lam, e, du)
        if self._prior_f is not None:
            if u_prev is None:
                raise ValueError('cost: the input prior needs u_prev')
            for (k, un), u, d in zip(self._prior_f, np.asarray(u_prev, float), du):
                out += k * (u + d - un / MM) ** 2
        return out

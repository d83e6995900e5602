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

"""Last line before the command is published: bounds, rate limits and fallbacks.

Invariant of this module, whatever the inputs (NaN, inf, huge, negative, wrong shape):
every command it returns is finite, within [u_min, u_max] and within du_max of the
previous command it returned (or of the layer's start command after ``reset``).  Units
are SI: u = [v_T, v_W] in m/s.

The rate-limit reference is the last *safe* command kept inside the filter, not the
``u_prev`` a caller passes in: the published command stream is what the limit is about,
and a caller's u_prev may be garbage.  u_prev is only used to initialise the reference
on the very first call (when it is valid); otherwise it is informational.
"""

import enum
import math
from typing import Any, Dict, NamedTuple, Optional, Tuple

import numpy as np

from .floats import as_matrix, as_vector, matrix_floats, vector_floats  # noqa: F401
from .qp import ControllerConfig

__all__ = [
    'Action',
    'Decision',
    'Reason',
    'SafetyFilter',
    'Supervisor',
    'as_matrix',
    'as_vector',
    'loglog_command',
    'LOGLOG_Y_FLOOR',
    'matrix_floats',
    'rate_box',
    'vector_floats',
]

#: Targets below this (m) are raised to it before the log-log inversion, which needs
#: y > 0: dh* = 0 (the previous layer overshot) then asks for the least deposition the
#: limits allow instead of failing the inversion every tick.
LOGLOG_Y_FLOOR = 1e-4


class Reason(str, enum.Enum):
    """Why a tick's command is what it is; OK means the strategy's own law was applied."""

    OK = 'ok'
    MODEL_UNAVAILABLE = 'model_unavailable'
    MISSING_PREDICTION = 'missing_prediction'
    STALE_PREDICTION = 'stale_prediction'
    NONFINITE_PREDICTION = 'nonfinite_prediction'
    NONFINITE_TARGET = 'nonfinite_target'
    MEASUREMENT_FAULT = 'measurement_fault'
    INVALID_U_PREV = 'invalid_u_prev'
    QP_FAILED = 'qp_failed'
    NONFINITE_COMMAND = 'nonfinite_command'


class Action(str, enum.Enum):
    """APPLY the strategy's command, or FALLBACK to the supervisor's."""

    APPLY = 'apply'
    FALLBACK = 'fallback'


class Decision(NamedTuple):
    """What the supervisor would do this tick, and why."""

    action: Action
    reason: Reason


def rate_box(u_ref: np.ndarray, config: ControllerConfig) -> Tuple[np.ndarray, np.ndarray]:
    """Return the box reachable from u_ref (m/s) in one step: bounds and |du| <= du_max.

    u_ref must be within du_max of the box (a kept command, or a plausible u_prev), so
    lo <= hi.
    """
    du_max = np.asarray(config.du_max, float)
    lo = np.maximum(np.asarray(config.u_min, float), u_ref - du_max)
    hi = np.minimum(np.asarray(config.u_max, float), u_ref + du_max)
    return lo, np.maximum(hi, lo)


def loglog_command(loglog: Any, y_target: Any, u_ref: np.ndarray,
                   config: ControllerConfig) -> Optional[np.ndarray]:
    """Static log-log law: u = u_ref + alpha clip(invert(y*) - u_ref), m/s; None on failure.

    ``loglog.invert(y)`` takes y = [dh, w] in m and returns u = [v_T, v_W] in m/s.  The
    clip is to the same increment box as the QP (|du| <= du_max, u_ref + du within
    bounds), and the alpha step is the paper's update (eq. control_update) applied to
    this law too, so the log-log and RNN strategies differ only in the model.  Targets
    are raised to LOGLOG_Y_FLOOR first.  Any exception or non-finite / malformed inverse
    gives None.
    """
    y = as_vector(y_target)
    if loglog is None or y is None:
        return None
    y = np.maximum(y, LOGLOG_Y_FLOOR)
    try:
        u_inv = as_vector(loglog.invert(y))
    except Exception:  # noqa: B902 -- a duck-typed model may raise anything; never crash
        return None
    if u_inv is None:
        return None
    lo, hi = rate_box(u_ref, config)
    with np.errstate(all='ignore'):
        u = u_ref + config.alpha * (np.clip(u_inv, lo, hi) - u_ref)
    return u if np.all(np.isfinite(u)) else None


class SafetyFilter:
    """Clip commands to the box and the per-step rate limit, replacing non-finite ones.

    ``apply(u_candidate, u_prev)`` returns (u_safe, clipped) with
    |u_safe - u_last_safe| <= du_max and u_min <= u_safe <= u_max exactly (up to one
    rounding of u_ref +- du_max).  A candidate that is not a finite 2-vector is replaced
    by ``fallback`` if that is one, else by the last safe command (hold).

    The state (the last safe command) and the per-command arithmetic are Python floats;
    the public methods return fresh arrays.
    """

    def __init__(self, config: Optional[ControllerConfig] = None):
        self.config = (config if config is not None else ControllerConfig()).validate()
        self._u_min = np.asarray(self.config.u_min, float)
        self._u_max = np.asarray(self.config.u_max, float)
        self._du_max = np.asarray(self.config.du_max, float)
        self._nominal = np.clip(np.asarray(self.config.u_nominal, float),
                                self._u_min, self._u_max)
        self._lo = tuple(self._u_min.tolist())
        self._hi = tuple(self._u_max.tolist())
        self._du = tuple(self._du_max.tolist())
        self._nominal_f = tuple(self._nominal.tolist())
        self._plausible_lo = tuple((self._u_min - self._du_max).tolist())
        self._plausible_hi = tuple((self._u_max + self._du_max).tolist())
        self._last: Optional[Tuple[float, float]] = None

    @property
    def last_safe(self) -> Optional[np.ndarray]:
        """The last command returned (or the reset command), m/s; None before any."""
        return None if self._last is None else np.array(self._last)

    def _valid_f(self, v, tol=1e-12) -> bool:
        lo, hi = self._lo, self._hi
        return (v is not None and v[0] >= lo[0] - tol and v[1] >= lo[1] - tol
                and v[0] <= hi[0] + tol and v[1] <= hi[1] + tol)

    def _plausible_f(self, v) -> bool:
        lo, hi = self._plausible_lo, self._plausible_hi
        return (v is not None and lo[0] <= v[0] <= hi[0] and lo[1] <= v[1] <= hi[1])

    def _sanitize_f(self, v) -> Tuple[float, float]:
        if v is None:
            return self._nominal_f
        (lo0, lo1), (hi0, hi1) = self._lo, self._hi
        a, b = v
        return (lo0 if a < lo0 else (hi0 if a > hi0 else a),
                lo1 if b < lo1 else (hi1 if b > hi1 else b))

    def is_valid(self, u: Any, tol: float = 1e-12) -> bool:
        """True if u is a finite 2-vector within the box (+- tol, m/s)."""
        return self._valid_f(vector_floats(u), tol)

    def is_plausible(self, u: Any) -> bool:
        """True if u (m/s) is a finite 2-vector within du_max of the box.

        An applied input may sit slightly outside the box (feeder quantisation, a robot
        that clipped the speed); it is still the point the prediction was linearised
        about.  Anything further out is treated as garbage.
        """
        return self._plausible_f(vector_floats(u))

    def sanitize(self, u: Any) -> np.ndarray:
        """Return u clipped to the box if it is a finite 2-vector, else u_nominal."""
        return np.array(self._sanitize_f(vector_floats(u)))

    def reset(self, u0: Any = None) -> np.ndarray:
        """Start a new command stream (layer start, arc on) from u0, sanitised; returns it.

        No rate limit applies across a reset: between layers the torch is off.
        """
        self._last = self._sanitize_f(vector_floats(u0 if u0 is not None else self._nominal))
        return np.array(self._last)

    def _reference_f(self, v) -> Tuple[float, float]:
        """reference() for an already converted u_prev (vector_floats or None), as floats."""
        if self._last is None:
            self._last = self._sanitize_f(v) if self._valid_f(v) else self._nominal_f
        return self._last

    def reference(self, u_prev: Any = None) -> np.ndarray:
        """The rate-limit reference: the last safe command.

        On the first call ever (no reset) it is initialised from u_prev when that is a
        valid in-box command, else from u_nominal.
        """
        if self._last is None:
            self._reference_f(vector_floats(u_prev))
        return np.array(self._last)

    def _apply_f(self, cand, ref) -> Tuple[float, float, bool]:
        """Clip the finite candidate (two floats) to the box reachable from ref; keep it.

        Returns (u0, u1, changed).  The same arithmetic as rate_box and np.clip.
        """
        (n0, n1), (x0, x1), (d0, d1) = self._lo, self._hi, self._du
        r0, r1 = ref
        lo0, hi0, lo1, hi1 = r0 - d0, r0 + d0, r1 - d1, r1 + d1
        lo0 = n0 if n0 > lo0 else lo0
        lo1 = n1 if n1 > lo1 else lo1
        hi0 = x0 if x0 < hi0 else hi0
        hi1 = x1 if x1 < hi1 else hi1
        hi0 = lo0 if lo0 > hi0 else hi0
        hi1 = lo1 if lo1 > hi1 else hi1
        c0, c1 = cand
        u0 = lo0 if c0 < lo0 else (hi0 if c0 > hi0 else c0)
        u1 = lo1 if c1 < lo1 else (hi1 if c1 > hi1 else c1)
        self._last = (u0, u1)
        return u0, u1, u0 != c0 or u1 != c1

    def apply(self, u_candidate: Any, u_prev: Any = None,
              fallback: Any = None) -> Tuple[np.ndarray, bool]:
        """Make u_candidate (m/s) safe; returns (u_safe, clipped).

        clipped is True when the candidate was replaced or any component was changed.
        """
        ref = self._last if self._last is not None else self._reference_f(vector_floats(u_prev))
        cand = vector_floats(u_candidate)
        replaced = cand is None
        if replaced:
            cand = vector_floats(fallback)
            if cand is None:
                cand = ref
        u0, u1, changed = self._apply_f(cand, ref)
        return np.array((u0, u1)), replaced or changed


class Supervisor:
    """Per-tick decision between the strategy's law and the fallback, plus the filter.

    Args:
        config: controller configuration (validated here).
        fallback: 'hold' or 'loglog'; default config.fallback.
        loglog: object with ``invert(y) -> u`` (SI), required for the 'loglog' fallback.

    ``counts`` holds, per Reason, how many ticks were finalised with it.  The checks, in
    order (first failure wins): MODEL_UNAVAILABLE, MISSING_PREDICTION, STALE_PREDICTION
    (age > stale_after_periods control periods, age not finite, or age < -1 period, a
    clock that went backwards), NONFINITE_PREDICTION (ybar not a finite 2-vector or J
    not a finite 2x2), NONFINITE_TARGET, MEASUREMENT_FAULT, INVALID_U_PREV (u_prev not a
    finite 2-vector within du_max of the box: the prediction was linearised about it, so
    the law cannot be trusted); then, after the law ran, QP_FAILED and NONFINITE_COMMAND.
    Only the checks relevant to a strategy are made (a constant strategy needs no
    prediction).

    The fallback command is the last safe command ('hold'), or the log-log law from the
    last safe command ('loglog', which holds if the inversion fails); it then goes
    through the same SafetyFilter as any other command.
    """

    def __init__(self, config: Optional[ControllerConfig] = None,
                 fallback: Optional[str] = None, loglog: Any = None):
        self.config = (config if config is not None else ControllerConfig()).validate()
        self.mode = self.config.fallback if fallback is None else fallback
        if self.mode not in ('hold', 'loglog'):
            raise ValueError(f'Supervisor.fallback = {self.mode!r} is invalid; allowed: '
                             "'hold', 'loglog'")
        if self.mode == 'loglog' and loglog is None:
            raise ValueError("Supervisor.fallback = 'loglog' needs a loglog model "
                             '(an object with invert(y) -> u)')
        self.loglog = loglog
        self.safety = SafetyFilter(self.config)
        self.counts: Dict[Reason, int] = {r: 0 for r in Reason}
        self.last_reason: Optional[Reason] = None
        self._period = float(self.config.period)
        self._stale_after = float(self.config.stale_after_s)

    def reset(self, u0: Any = None) -> np.ndarray:
        """Layer start: the command stream restarts from u0 (sanitised); returns it."""
        return self.safety.reset(u0)

    @staticmethod
    def prediction_age(prediction_stamp: Optional[float], now: float) -> float:
        """Age of a prediction, s (inf when the stamp is missing or not finite)."""
        if prediction_stamp is None:
            return math.inf
        try:
            age = float(now) - float(prediction_stamp)
        except (TypeError, ValueError):
            return math.inf
        return age if math.isfinite(age) else math.inf

    def _stale(self, age: Any) -> bool:
        """STALE_PREDICTION test of an age (s): not finite, > stale_after_s or < -period."""
        if type(age) is not float:
            try:
                age = float(age)
            except (TypeError, ValueError):
                return True
        return not -self._period <= age <= self._stale_after

    @staticmethod
    def _prediction_ok(prediction: Any) -> bool:
        """True if prediction unpacks to (finite 2-vector, finite 2x2)."""
        try:
            ybar, J = prediction
        except (TypeError, ValueError):
            return False
        return vector_floats(ybar) is not None and matrix_floats(J) is not None

    def begin(self, u_prev: Optional[Tuple[float, float]]) -> Tuple[Tuple[float, float], bool]:
        """A tick starts: (the rate-limit reference, whether u_prev is plausible) for
        u_prev already parsed (`floats.vector_floats`, None when it is not a vector)."""
        safety = self.safety
        ref = safety._last if safety._last is not None else safety._reference_f(u_prev)
        return ref, safety._plausible_f(u_prev)

    def check(self, prediction: Any, age: Any, prediction_ok: Optional[bool],
              target_ok: bool, u_prev_ok: bool, needs_prediction: bool,
              needs_target: bool, uses_u_prev: bool, measurement_ok: bool,
              model_available: bool) -> Reason:
        """The first failing pre-law check of a tick whose inputs are parsed (see the class
        docstring), or Reason.OK; prediction_ok None: the prediction is checked here."""
        if needs_prediction:
            if not model_available:
                return Reason.MODEL_UNAVAILABLE
            if prediction is None:
                return Reason.MISSING_PREDICTION
            if self._stale(age):
                return Reason.STALE_PREDICTION
            if prediction_ok is None:
                prediction_ok = self._prediction_ok(prediction)
            if not prediction_ok:
                return Reason.NONFINITE_PREDICTION
        if needs_target and not target_ok:
            return Reason.NONFINITE_TARGET
        if needs_prediction and not measurement_ok:
            return Reason.MEASUREMENT_FAULT
        if uses_u_prev and not u_prev_ok:
            return Reason.INVALID_U_PREV
        return Reason.OK

    def check_inputs(self, prediction: Any = None, prediction_age_s: Any = 0.0,
                     y_target: Any = None, u_prev: Any = None, *,
                     needs_prediction: bool = True, needs_target: bool = True,
                     uses_u_prev: bool = True, measurement_ok: bool = True,
                     model_available: bool = True) -> Reason:
        """First failing pre-law check (see the class docstring), or Reason.OK."""
        return self.check(
            prediction, prediction_age_s, None,
            vector_floats(y_target) is not None if needs_target else True,
            self.safety.is_plausible(u_prev) if uses_u_prev else True,
            needs_prediction, needs_target, uses_u_prev, measurement_ok, model_available)

    @staticmethod
    def check_qp(result: Any) -> Reason:
        """QP_FAILED unless the result says ok and carries a finite u_next."""
        ok = getattr(result, 'ok', False) is True
        if not ok or vector_floats(getattr(result, 'u_next', None)) is None:
            return Reason.QP_FAILED
        return Reason.OK

    def decide(self, prediction: Any, prediction_stamp: Optional[float], now: float,
               y_target: Any = None, u_prev: Any = None, measurement_ok: bool = True,
               model_available: bool = True, qp_result: Any = None,
               needs_prediction: bool = True, needs_target: bool = True,
               uses_u_prev: bool = True) -> Decision:
        """Stateless summary of the checks for one tick (counts are not touched)."""
        reason = self.check_inputs(
            prediction, self.prediction_age(prediction_stamp, now), y_target, u_prev,
            needs_prediction=needs_prediction, needs_target=needs_target,
            uses_u_prev=uses_u_prev, measurement_ok=measurement_ok,
            model_available=model_available)
        if reason is Reason.OK and qp_result is not None:
            reason = self.check_qp(qp_result)
        return Decision(Action.APPLY if reason is Reason.OK else Action.FALLBACK, reason)

    def fallback_command(self, y_target: Any = None) -> np.ndarray:
        """Candidate used when the law is not trusted, m/s (before the filter)."""
        ref = self.safety.reference()
        if self.mode == 'loglog':
            u = loglog_command(self.loglog, y_target, ref, self.config)
            if u is not None:
                return u
        return ref

    def finish(self, candidate: Any, reason: Reason, y_target: Any,
               ref: Tuple[float, float]) -> Tuple[float, float, Reason, bool]:
        """The tick's command from its candidate, with the reference `begin` gave; counts
        the tick. Returns (u0, u1, reason, clipped): a non-finite candidate with reason OK
        becomes NONFINITE_COMMAND; any reason but OK gives the fallback instead."""
        cand = None
        if reason is Reason.OK:
            cand = vector_floats(candidate)
            if cand is None:
                reason = Reason.NONFINITE_COMMAND
        replaced = False
        if reason is not Reason.OK:
            cand = ref if self.mode == 'hold' else \
                vector_floats(self.fallback_command(y_target))
            if cand is None:
                replaced, cand = True, ref
        u0, u1, changed = self.safety._apply_f(cand, ref)
        self.counts[reason] += 1
        self.last_reason = reason
        return u0, u1, reason, replaced or changed

    def finalize(self, candidate: Any, reason: Reason, y_target: Any = None,
                 u_prev: Any = None) -> Tuple[np.ndarray, Reason, bool]:
        """Turn a tick's candidate into the published command; counts the tick.

        Returns (u_safe, reason, clipped).  A non-finite candidate with reason OK becomes
        NONFINITE_COMMAND; any reason but OK publishes the fallback instead.
        """
        ref, _ = self.begin(vector_floats(u_prev))
        u0, u1, reason, clipped = self.finish(candidate, reason, y_target, ref)
        return np.array((u0, u1)), reason, clipped

    @property
    def fallback_count(self) -> int:
        """Ticks that did not apply the strategy's own law."""
        return sum(n for r, n in self.counts.items() if r is not Reason.OK)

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

"""The four control implementations of the paper (Section IV.C.1) behind one interface.

Each strategy owns a Supervisor (and through it a SafetyFilter), so whatever its law
computes, ``step`` returns a command that is finite, within the box and within du_max of
the previous one.  Units are SI: u in m/s, y in m, J in m/(m/s).

- 'baseline': constant input (u_nominal).
- 'loglog': inversion of the static log-log model, with the QP's increment box and the
  alpha step: u = u_prev + alpha clip(invert(y*) - u_prev).
- 'rnn': the one-step-ahead QP on the RNN's prediction (ybar, J).
- 'rnn_adaptive': the same per-tick law as 'rnn'; the fine-tuning between layers happens
  in the model node, not here.
"""

from dataclasses import dataclass, field
import math
from typing import Any, Optional, Tuple

import numpy as np

from .qp import ControllerConfig, OneStepQP
from .floats import as_vector, matrix_floats, vector_floats
from .safety import Action, loglog_command, Reason, Supervisor

__all__ = [
    'ConstantStrategy',
    'LogLogStrategy',
    'PredictiveStrategy',
    'MODEL_STRATEGIES',
    'PLAN_STRATEGIES',
    'STRATEGY_NAMES',
    'StepOutput',
    'Strategy',
    'TickContext',
    'make_strategy',
]

#: the strategies of the paper's comparison, in its order
STRATEGY_NAMES = ('baseline', 'loglog', 'rnn', 'rnn_adaptive')
#: the strategies that learn a process model (the model strategies)
MODEL_STRATEGIES = ('rnn', 'rnn_adaptive')
#: what a layer plan or a build goal may name: those and the open-loop input program of
#: data campaigns (ProgramStrategy)
PLAN_STRATEGIES = STRATEGY_NAMES + ('program',)


def _nan(*shape) -> np.ndarray:
    return np.full(shape, np.nan)


@dataclass
class TickContext:
    """Inputs of one control tick, SI units.

    Attributes:
        u_prev: u_{k-1} = [v_T, v_W], m/s, the input applied during the last period (the
            one the prediction was made with).
        y_target: y*_{k+1} = [dh*, w*], m, for the position the torch will reach.
        prediction: (ybar_{k+1} in m, J_k in m/(m/s)), or None.
        prediction_age_s: now - stamp of the prediction, s.
        now: current time, s (sim or wall clock; informational).
        measurement_ok: False when the measurement feeding the model is known bad.
        model_available: False when the prediction model is not loaded / not running.
        path_fraction: how far along the layer path (0 at its start, 1 at its end, in the
            travel direction) the torch will be at the end of the period; used by the
            open-loop input program of data campaigns.
        predicted_outputs: which of (dh, w) the model predicts (None: both). An output it
            does not predict is dropped from the QP's cost (its free response is taken as
            on target and its row of J as zero); the other must be finite.
    """

    u_prev: Any
    y_target: Any
    prediction: Optional[Tuple[Any, Any]] = None
    prediction_age_s: float = 0.0
    now: float = 0.0
    measurement_ok: bool = True
    model_available: bool = True
    path_fraction: float = float('nan')
    predicted_outputs: Optional[Tuple[bool, bool]] = None


@dataclass
class StepOutput:
    """Result of one tick, SI units.

    Attributes:
        u: command to publish, m/s (always finite, in bounds, rate limited).
        du: u minus the previous published command, m/s.
        reason: Reason.OK if the strategy's own law was applied, else why not.
        qp_status: OSQP status string, '' when no QP was run.
        ybar: free response used, m (NaN when there was none).
        J: Jacobian used, m/(m/s) (NaN when there was none).
        y_target: target, m, as given (NaN if malformed).
        predicted_y: model prediction for the published u, ybar + J (u - u_prev), m
            (NaN without a valid prediction and u_prev).
        clipped: True when the safety filter changed or replaced the candidate.
        action: APPLY or FALLBACK.
    """

    u: np.ndarray
    du: np.ndarray
    reason: Reason
    qp_status: str = ''
    ybar: np.ndarray = field(default_factory=lambda: _nan(2))
    J: np.ndarray = field(default_factory=lambda: _nan(2, 2))
    y_target: np.ndarray = field(default_factory=lambda: _nan(2))
    predicted_y: np.ndarray = field(default_factory=lambda: _nan(2))
    clipped: bool = False
    action: Action = Action.APPLY


class Strategy:
    """Common interface: ``reset_layer(u0)`` at arc on, then ``step(ctx)`` every tick.

    Subclasses implement ``_law(ctx, u_lin, ybar, J, y_target) -> (candidate, reason,
    qp_status)``; the base class runs the supervisor's checks before it and the
    safety filter after it.
    """

    name = 'strategy'
    needs_prediction = False
    needs_target = False
    uses_u_prev = False

    def __init__(self, config: Optional[ControllerConfig] = None,
                 fallback: Optional[str] = None, loglog: Any = None):
        self.config = (config if config is not None else ControllerConfig()).validate()
        self.supervisor = Supervisor(self.config, fallback=fallback, loglog=loglog)

    @property
    def last_command(self) -> Optional[np.ndarray]:
        """The last published command (or the layer's start command), m/s."""
        return self.supervisor.safety.last_safe

    def reset_layer(self, u0: Any = None) -> np.ndarray:
        """Start a layer from u0 (m/s; default u_nominal), sanitised; returns it."""
        return self.supervisor.reset(u0)

    def _law(self, ctx: TickContext, u_lin: np.ndarray, ybar, J,
             y_target) -> Tuple[Any, Reason, str]:
        raise NotImplementedError

    def step(self, ctx: TickContext) -> StepOutput:
        """One control tick; see StepOutput.

        Every input is converted once (to Python floats: vector_floats, matrix_floats),
        the checks and the filter work on those floats, and the arrays of the output are
        made at the end.
        """
        sup = self.supervisor
        u_prev = vector_floats(ctx.u_prev)
        u_ref, plausible = sup.begin(u_prev)
        prediction = ctx.prediction
        mask = ctx.predicted_outputs
        if prediction is not None and mask is not None and not all(mask):
            prediction = _drop_outputs(prediction, mask, ctx.y_target)
        yt = vector_floats(ctx.y_target)
        ybar_f = J_f = pred_ok = None
        pair = (type(prediction) is tuple or type(prediction) is list) and \
            len(prediction) == 2
        if pair:  # unpacking and indexing give the same two items
            ybar_f, J_f = vector_floats(prediction[0]), matrix_floats(prediction[1])
            pred_ok = ybar_f is not None and J_f is not None
        reason = sup.check(
            prediction, ctx.prediction_age_s, pred_ok, yt is not None, plausible,
            self.needs_prediction, self.needs_target, self.uses_u_prev, ctx.measurement_ok,
            ctx.model_available)
        if prediction is not None and not pair:
            try:
                ybar_f = vector_floats(prediction[0])
                J_f = matrix_floats(prediction[1])
            except (TypeError, IndexError, KeyError):
                ybar_f = J_f = None
        y_target = None if yt is None else np.array(yt)
        ybar = None if ybar_f is None else np.array(ybar_f)
        J = None if J_f is None else np.array(J_f).reshape(2, 2)
        # The law linearises about the input the prediction was made with (u_prev, even
        # slightly outside the box); with an implausible u_prev the check above has
        # already failed and the law is not run.
        u_lin = u_prev if plausible else u_ref
        candidate, qp_status = None, ''
        if reason is Reason.OK:
            candidate, reason, qp_status = self._law(ctx, np.array(u_lin), ybar, J, y_target)
        u0, u1, reason, clipped = sup.finish(candidate, reason, ctx.y_target, u_ref)
        ok = reason is Reason.OK
        if ybar is not None and J is not None:
            if plausible:
                d0, d1 = u0 - u_lin[0], u1 - u_lin[1]
                j00, j01, j10, j11 = J_f
                predicted_y = np.array((ybar_f[0] + (j00 * d0 + j01 * d1),
                                        ybar_f[1] + (j10 * d0 + j11 * d1)))
            else:
                predicted_y = _nan(2)
        else:
            ybar, J, predicted_y = _nan(2), _nan(2, 2), _nan(2)
        return StepOutput(u=np.array((u0, u1)), du=np.array((u0 - u_ref[0], u1 - u_ref[1])),
                          reason=reason, qp_status=qp_status,
                          ybar=ybar, J=J,
                          y_target=_nan(2) if y_target is None else y_target,
                          predicted_y=predicted_y, clipped=clipped,
                          action=Action.APPLY if ok else Action.FALLBACK)


def _drop_outputs(prediction, mask, y_target):
    """(ybar, J) with the outputs the model does not predict set on target / to zero rows."""
    if not any(mask):
        return None
    try:
        ybar = np.array(prediction[0], dtype=float).reshape(2)
        J = np.array(prediction[1], dtype=float).reshape(2, 2)
        target = np.array(y_target, dtype=float).reshape(2)
    except (TypeError, ValueError, OverflowError):
        return prediction
    for j, used in enumerate(mask):
        if not used:
            ybar[j] = target[j]
            J[j] = 0.0
    return ybar, J


class ConstantStrategy(Strategy):
    """Baseline: a constant input u_const (m/s), reached under the rate limit."""

    name = 'baseline'

    def __init__(self, u_const: Any = None, config: Optional[ControllerConfig] = None,
                 fallback: Optional[str] = None, loglog: Any = None):
        super().__init__(config, fallback, loglog)
        u = as_vector(self.config.u_nominal if u_const is None else u_const)
        if u is None or not self.supervisor.safety.is_valid(u):
            raise ValueError(f'ConstantStrategy.u_const = {u_const!r} is invalid; allowed: '
                             f'finite, within [{self.config.u_min}, {self.config.u_max}] m/s')
        self.u_const = u

    def reset_layer(self, u0: Any = None) -> np.ndarray:
        """Start a layer at u0 (m/s), default u_const."""
        return super().reset_layer(self.u_const if u0 is None else u0)

    def _law(self, ctx, u_lin, ybar, J, y_target):
        return self.u_const.copy(), Reason.OK, ''


class LogLogStrategy(Strategy):
    """Static log-log inversion: u = u_prev + alpha clip(invert(y*) - u_prev) (m/s).

    ``loglog.invert(y)`` maps y = [dh, w] (m) to u = [v_T, v_W] (m/s).  The clip is the
    QP's increment box (|du| <= du_max and u_prev + du within bounds); the alpha step is
    the paper's input update applied to this law as well.  An inversion that raises or
    returns a non-finite value gives MODEL_UNAVAILABLE and the fallback.
    """

    name = 'loglog'
    needs_target = True
    uses_u_prev = True

    def __init__(self, loglog: Any, config: Optional[ControllerConfig] = None,
                 fallback: Optional[str] = None):
        if loglog is None or not callable(getattr(loglog, 'invert', None)):
            raise ValueError('LogLogStrategy.loglog must have a method invert(y) -> u')
        super().__init__(config, fallback, loglog)
        self.loglog = loglog

    def _law(self, ctx, u_lin, ybar, J, y_target):
        u = loglog_command(self.loglog, y_target, u_lin, self.config)
        if u is None:
            return None, Reason.MODEL_UNAVAILABLE, ''
        return u, Reason.OK, ''


class ProgramStrategy(Strategy):
    """Open-loop input program u(f) over the path fraction f (data campaigns).

    The program is piecewise linear through (fraction, v_T, v_W) samples (m/s); steps are
    two samples at the same fraction. The bounds and rate limits apply as to any strategy,
    so the recorded inputs are ones the controller could have commanded.
    """

    name = 'program'

    def __init__(self, fraction: Any, torch_speed: Any, wire_feed_rate: Any,
                 config: Optional[ControllerConfig] = None):
        super().__init__(config)
        f = np.asarray(fraction, dtype=float)
        u = np.column_stack([np.asarray(torch_speed, float), np.asarray(wire_feed_rate, float)])
        if f.size < 1 or u.shape != (f.size, 2) or not np.all(np.isfinite(u)) or \
                not np.all(np.isfinite(f)) or np.any(np.diff(f) < 0):
            raise ValueError('ProgramStrategy: need equal-length finite arrays with '
                             'non-decreasing fractions')
        self.fraction, self.u = f, u

    def reset_layer(self, u0: Any = None) -> np.ndarray:
        """Start the layer at the program's first input."""
        return super().reset_layer(self.u[0] if u0 is None else u0)

    def _law(self, ctx, u_lin, ybar, J, y_target):
        f = ctx.path_fraction
        if not math.isfinite(f):
            f = 0.0
        f = min(max(f, 0.0), 1.0)
        u = np.array([np.interp(f, self.fraction, self.u[:, 0]),
                      np.interp(f, self.fraction, self.u[:, 1])])
        return u, Reason.OK, ''


class PredictiveStrategy(Strategy):
    """One-step-ahead predictive control on a (ybar, J) prediction: the paper's RNN law.

    ``qp`` is a OneStepQP or any object with ``solve(ybar, J, y_target, u_prev)``
    returning something with ``ok``, ``status`` and ``u_next`` (m/s).  A result that is
    not ok, or an exception from solve, gives QP_FAILED and the fallback.
    """

    name = 'rnn'
    needs_prediction = True
    needs_target = True
    uses_u_prev = True

    def __init__(self, qp: Any = None, config: Optional[ControllerConfig] = None,
                 fallback: Optional[str] = None, loglog: Any = None):
        if config is None:
            config = getattr(qp, 'config', None)
        super().__init__(config, fallback, loglog)
        self.qp = qp if qp is not None else OneStepQP(self.config)

    def reset_layer(self, u0: Any = None) -> np.ndarray:
        """Start a layer from u0 and drop the QP's warm start."""
        reset = getattr(self.qp, 'reset', None)
        if callable(reset):
            reset()
        return super().reset_layer(u0)

    def _law(self, ctx, u_lin, ybar, J, y_target):
        try:
            res = self.qp.solve(ybar, J, y_target, u_lin)
        except Exception as exc:  # noqa: B902 -- a failing solver must not stop the loop
            return None, Reason.QP_FAILED, f'exception: {type(exc).__name__}'
        status = str(getattr(res, 'status', ''))
        # Supervisor.check_qp, keeping the converted command.
        if getattr(res, 'ok', False) is not True:
            return None, Reason.QP_FAILED, status
        u_next = vector_floats(getattr(res, 'u_next', None))
        if u_next is None:
            return None, Reason.QP_FAILED, status
        return u_next, Reason.OK, status


def make_strategy(name: str, config: Optional[ControllerConfig] = None, loglog: Any = None,
                  qp: Any = None, fallback: Optional[str] = None) -> Strategy:
    """Build the strategy called ``name`` (one of STRATEGY_NAMES).

    'baseline' holds config.u_nominal; 'loglog' needs ``loglog``; 'rnn' and
    'rnn_adaptive' use ``qp`` or a new OneStepQP(config).  ``fallback`` overrides
    config.fallback ('loglog' needs ``loglog``).
    """
    config = (config if config is not None else ControllerConfig()).validate()
    if name == 'baseline':
        s = ConstantStrategy(config.u_nominal, config, fallback, loglog)
    elif name == 'loglog':
        if loglog is None:
            raise ValueError("make_strategy('loglog') needs a loglog model (invert(y) -> u)")
        s = LogLogStrategy(loglog, config, fallback)
    elif name in ('rnn', 'rnn_adaptive'):
        s = PredictiveStrategy(qp if qp is not None else OneStepQP(config), config,
                               fallback, loglog)
    else:
        raise ValueError(f'make_strategy: name = {name!r} is invalid; allowed: '
                         f'{STRATEGY_NAMES}')
    s.name = name
    return s

"""One control period of the geometry controller, without ROS (Section II.E of the paper).

Both the `geometry_controller` node and the in-process loop of `waam_tools` run every period
through :class:`ControlPeriod`, so what one decides the other decides too. Per layer it
owns the layer's strategy, its start input and the input applied last (u_{k-1}); per
period k it takes what arrived (the torch position s_k, the wire feed the feeder applied in
period k-1, the prediction stamped k with its horizon and, at period 0, the input the
prediction was made about), and:

1. u_{k-1}: the layer's start input at period 0, else [v_T of the last command, the applied
   wire feed] (the command's own v_W where the feeder reports none);
2. period 0 of a model strategy: if the prediction was made about another start input in
   the box (rnn_prediction's ``layer_start_input``), the strategy restarts from it;
3. the target position s* where the torch will be when the predicted output is laid,
   `horizon` periods on at v_T of u_{k-1}, and y* = [dh*(s*), w*] there;
4. with measurement feedback, the model's error estimated at s* is added to the free
   response (the QP tracks the corrected prediction);
5. the strategy's step (QP and supervisor) with the outputs the model predicts;
6. the prediction is recorded for the feedback at s*, and u_k becomes u_{k-1} of the next
   period;
7. with an end program for the layer (`core.ends`), its start program turns u_k into the
   command sent: v_T times m(d) over the first millimetres from the arc-on point, held in
   the box and within the rate limit of the command sent before (at period 0 of u_{k-1},
   the layer's start input), and back to u_k at that rate after the program (u_k itself
   stays the strategy's, so the law goes on from its own decision).
"""
from dataclasses import dataclass
import math
from typing import Callable, Optional, Tuple

import numpy as np

from .ends import apply_start_program, LayerEnds
from .feedback import LayerFeedback
from .qp import ControllerConfig
from .safety import Reason
from .strategies import StepOutput, Strategy, TickContext
from .targets import target_position

__all__ = ['ControlPeriod', 'PeriodResult']


@dataclass
class PeriodResult:
    """What one period decided (SI units)."""

    k: int
    s_now: float                 # m, torch position at the period's start
    s_target: float              # m, where the predicted output is laid
    u_prev: np.ndarray           # m/s, u_{k-1} the decision was made from
    out: StepOutput              # the strategy's step: u, y*, predicted y, reason, QP status
    correction: Optional[np.ndarray] = None   # m, feedback added to the free response
    command: Optional[np.ndarray] = None      # m/s, sent: u with the start program applied

    @property
    def u(self) -> np.ndarray:
        return self.out.u

    @property
    def sent(self) -> np.ndarray:
        """The command to send (u, or u with the layer's start program applied)."""
        return self.out.u if self.command is None else self.command

    @property
    def fell_back(self) -> bool:
        return self.out.reason is not Reason.OK

    @property
    def predicted_model(self) -> np.ndarray:
        """The model's own prediction (without the feedback correction), m."""
        y = np.asarray(self.out.predicted_y, dtype=float)
        return y - self.correction if self.correction is not None else y


class ControlPeriod:
    """The period's glue between prediction, targets, feedback and the strategy."""

    def __init__(self, config: ControllerConfig, period: Optional[float] = None):
        self.config = config
        self.period = float(config.period if period is None else period)
        self.strategy: Optional[Strategy] = None
        self.u_start = np.array(config.u_nominal, dtype=float)
        self.last_u: Optional[np.ndarray] = None
        self.direction = 1
        self.length = 0.0
        self._target: Optional[Callable[[float], np.ndarray]] = None
        self.feedback: Optional[LayerFeedback] = None
        self.ends: Optional[LayerEnds] = None
        self.last_sent: Optional[np.ndarray] = None

    def start_layer(self, strategy: Strategy, direction: int, length: float,
                    target: Callable[[float], np.ndarray],
                    u_start: Optional[np.ndarray] = None,
                    feedback: Optional[LayerFeedback] = None,
                    ends: Optional[LayerEnds] = None) -> np.ndarray:
        """A new layer: `strategy` restarts from `u_start` (default: the strategy's own
        start, u* or the first input of its program), `target(s)` gives y* = [dh*, w*] at
        path position s, `feedback` (opened for this layer) corrects the model strategies'
        predictions, `ends` holds the layer's start program (None: none). The arc goes on
        at the path start (0, or L for direction -1). Returns the layer's start input."""
        self.strategy = strategy
        self.direction = 1 if direction >= 0 else -1
        self.length = float(length)
        self._target = target
        self.feedback = feedback
        self.ends = ends
        self.last_u = None
        self.last_sent = None
        start = None if u_start is None else np.array(u_start, dtype=float)
        self.u_start = np.array(strategy.reset_layer(start), dtype=float)
        return self.u_start.copy()

    def u_previous(self, k: int, applied_wire_feed: Optional[float] = None) -> np.ndarray:
        """u_{k-1} of period k (step 1)."""
        if k == 0 or self.last_u is None:
            return self.u_start.copy()
        v_w = self.last_u[1] if applied_wire_feed is None else float(applied_wire_feed)
        return np.array([self.last_u[0], v_w], dtype=float)

    def _layer_start(self, u_prev: np.ndarray, u_pred: Optional[np.ndarray]) -> np.ndarray:
        """Step 2: the start input the prediction was made about, if it lies in the box."""
        if u_pred is None:
            return u_prev
        u = np.asarray(u_pred, dtype=float)
        cfg = self.config
        if u.shape != (2,) or not np.all(np.isfinite(u)) or \
                np.any(u < cfg.u_min) or np.any(u > cfg.u_max):
            return u_prev
        if not np.allclose(u, u_prev, rtol=0.0, atol=1e-9):
            self.u_start = np.array(self.strategy.reset_layer(u), dtype=float)
        return self.u_start.copy()

    def step(self, k: int, s_now: float, prediction=None, horizon: int = 1,
             applied_wire_feed: Optional[float] = None,
             prediction_input: Optional[np.ndarray] = None,
             prediction_age_s: float = 0.0, now: float = 0.0,
             model_available: bool = True,
             predicted_outputs: Optional[Tuple[bool, bool]] = None,
             u_prev: Optional[np.ndarray] = None) -> PeriodResult:
        """Decide u_k. `prediction`: (free response ybar_{k+1}, J_k) or None; `horizon`:
        periods ahead the dh prediction looks (>= 1); `prediction_input`: at period 0 the
        input the prediction was made about; `u_prev`: u_{k-1} as the caller knows it
        (default: step 1)."""
        strat = self.strategy
        if strat is None:
            raise RuntimeError('ControlPeriod.step before start_layer')
        if u_prev is None:
            u_prev = self.u_previous(k, applied_wire_feed)
        u_prev = np.asarray(u_prev, dtype=float)
        if k == 0 and strat.needs_prediction and prediction is not None:
            u_prev = self._layer_start(u_prev, prediction_input)
        h = max(int(horizon), 1)
        v_t = float(u_prev[0]) if u_prev.shape == (2,) else math.nan
        s_target = target_position(float(s_now), v_t, self.period * h, self.direction,
                                   self.length)
        y_target = self._target(s_target)
        corr = None
        fb = self.feedback
        if fb is not None and prediction is not None and strat.needs_prediction:
            corr = np.asarray(fb.correction(s_target), dtype=float)
            prediction = (np.asarray(prediction[0], dtype=float) + corr, prediction[1])
        start = 0.0 if self.direction > 0 else self.length
        out = strat.step(TickContext(
            u_prev=u_prev, y_target=y_target, prediction=prediction,
            prediction_age_s=prediction_age_s, now=now, model_available=model_available,
            path_fraction=abs(s_target - start) / self.length if self.length > 0 else 0.0,
            predicted_outputs=predicted_outputs))
        command = None
        if self.ends is not None:
            cfg = self.config
            before = self.last_sent if self.last_sent is not None else u_prev
            command = apply_start_program(out.u, abs(float(s_now) - start), self.ends,
                                          cfg.u_min, cfg.u_max, before, cfg.du_max)
        res = PeriodResult(k, float(s_now), float(s_target), u_prev, out, corr, command)
        if corr is not None and not res.fell_back:
            fb.record(float(s_target), res.predicted_model, corr)
        self.last_u = out.u          # a fresh array of the step, not changed after
        self.last_sent = res.sent     # fresh arrays too (the step's, the program's)
        return res

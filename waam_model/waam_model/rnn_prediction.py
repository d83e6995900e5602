"""RNN prediction node: steps the learned model once per control period.

Triggered by the period boundary (`wire_feed_state` stamped t_k, which closes period k-1):
it advances the model state with the input applied in period k-1, x_k = f(x_{k-1}, u_{k-1}),
and publishes for the controller, stamped t_k, the free response
ybar = C f(x_k, u_{k-1}) + d and the Jacobian J_k = C grad_u f(x_k, u_{k-1}) (see
docs/ARCHITECTURE.md, "One control period"). The state is reset at every arc on (x_0 = 0, as in the
paper) or warm-started, by parameter. The per-tick path is the numpy export of the torch
model (`core.fastpath`), a few microseconds, and never touches the disk: a new model
version announced on `model_update` is loaded between layers.

A context-aware model (metadata `inputs` beyond v_T, v_W; `waam_model.core.context`) gets its
context from what the cell publishes: the torch position (`torch_state`), the layer's
direction and path length (`layer_plan`), the temperature proxy (`temperature_proxy`) and
the previous layer's measured dh (`layer_record` of the layer before). The state advances
with the context at the torch's position and predicts with the context where the torch will
be at the end of the period. An output the model does not predict (its data never measured
it) is flagged in `output_not_predicted`.

Two choices beyond the paper (`core.horizon`), both on by default and both off with the
paper's values:

* `prediction_horizon` [N_dh, N_w]: each output is predicted N periods ahead with the input
  held (coincidence points), and J is the sensitivity of that value; [1, 1] is the paper's
  one step, [0, 0] takes each N from the model's own step response (63 % rise). The horizon
  goes out in every prediction, and the controller takes its dh target where the torch will
  be N_dh periods on.
* `layer_start_input`: 'model' starts each layer (u_{-1} of period 0) from the constant
  input the active model says lays the layer's mean targets (dh from the plan, w*), within
  [`input_min`, `input_max`]; 'nominal' from `nominal_input` (the paper). The controller
  linearises period 0 about `input_applied` of that prediction.
"""
import math
from typing import Optional

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from waam_common import qos
from waam_common.frames import MODEL_FRAME, PATH_FRAME
from waam_common.node_main import run_node
from waam_common.params import declare_all, Param, ParameterError
from waam_common.stamps import to_ns
from waam_common.take import drain
from sensor_msgs.msg import Temperature
from waam_interfaces.msg import (LayerPlan, LayerRecord, ModelInfo, ModelPrediction,
                                 ProcessCommand, TorchState, WireFeedState)

from waam_model.core.context import ContextTracker
from waam_model.core.fastpath import OnlinePredictor
from waam_model.core.horizon import (layer_input, MAX_HORIZON, predict_ahead,
                                     REGULARISATION, rise_horizon)
from waam_model.core.io import load_model, ModelFileError
from waam_model.defaults import DEFAULT_RNN, resolve

PARAMS = [
    Param('model_path', '', 'model file (.pt with its .json); "": the shipped size-16 RNN'),
    Param('state_reset', 'layer_start', 'model state at arc on: zero (paper) or kept',
          choices=('layer_start', 'warm_start')),
    Param('nominal_input', [0.0075, 0.0635], 'm/s, [v_T, v_W] assumed before the first '
          'command of a layer', 0.0, 1.0),
    Param('control_rate', 10.0, 'Hz, control periods per second', 1.0, 100.0),
    Param('command_wait', 0.0, 's (wall), how long a boundary waits for the command of '
          'period k-1 (another topic, it can come second) before the state advances with the '
          'previous torch speed; within the controller\'s prediction_timeout', 0.0, 1.0),
    Param('prediction_horizon', [1, 1], 'periods, [N_dh, N_w]: each output predicted N '
          'periods ahead with the input held ([1, 1]: one step, the paper; 0: from the '
          'model\'s step response)', 0, MAX_HORIZON),
    Param('layer_start_input', 'model', 'input a layer starts from: the model inverted for '
          'the layer\'s mean targets, or nominal_input (the paper)',
          choices=('model', 'nominal')),
    Param('input_min', [0.002, 0.0212], 'm/s, lower bounds of [v_T, v_W] for the layer '
          'start input (the controller\'s input_min)', 1e-4, 1.0),
    Param('input_max', [0.015, 0.1058], 'm/s, upper bounds of [v_T, v_W] for the layer '
          'start input (the controller\'s input_max)', 1e-4, 1.0),
    Param('layer_start_regularisation', REGULARISATION, 'weight of the distance from '
          'nominal_input (relative to the input box) against relative output errors when '
          'the layer start input is found (0: the exact inverse)', 0.0, 10.0),
    Param('max_layer_height_target', 0.004, 'm, cap on the mean dh target the layer start '
          'input is found for (the controller\'s)', 1e-4, 0.02),
]


def model_info(meta: dict, path: str) -> ModelInfo:
    m = ModelInfo()
    m.version = int(meta.get('version', 1))
    m.parent_version = int(meta.get('parent_version') or m.version)
    m.structure = str(meta.get('structure', ''))
    m.size = int(meta.get('size', 0))
    m.path = path
    m.fingerprint = str(meta.get('data_fingerprint', ''))
    return m


class RnnPrediction(Node):
    """Publishes ybar and J for every control period while the arc burns."""

    def __init__(self, **kwargs):
        super().__init__('rnn_prediction', **kwargs)
        p = declare_all(self, PARAMS)
        for name in ('nominal_input', 'input_min', 'input_max', 'prediction_horizon'):
            if len(p[name]) != 2:
                raise ParameterError("parameter '%s': value %r must hold 2 numbers "
                                     '[v_T, v_W] / [dh, w]' % (name, p[name]))
        if not all(lo < hi for lo, hi in zip(p['input_min'], p['input_max'])):
            raise ParameterError("parameters 'input_min' %r and 'input_max' %r: each lower "
                                 'bound must be below its upper bound'
                                 % (p['input_min'], p['input_max']))
        self.horizon_param = tuple(int(x) for x in p['prediction_horizon'])
        self.horizon = (1, 1)
        self.start_from_model = p['layer_start_input'] == 'model'
        self.u_min = np.array(p['input_min'], dtype=float)
        self.u_max = np.array(p['input_max'], dtype=float)
        self.dh_cap = float(p['max_layer_height_target'])
        self.start_rho = float(p['layer_start_regularisation'])
        self._start_cache = {}          # (model version, dh*, w*, L) -> layer start input
        self.reset_each_layer = p['state_reset'] == 'layer_start'
        self.u_nominal = np.array(p['nominal_input'], dtype=float)
        self.period_ns = int(round(1e9 / p['control_rate']))
        path = resolve(p['model_path'], DEFAULT_RNN)
        self._info_pub = self.create_publisher(ModelInfo, 'active_model', qos.LATCHED)
        self.predictor = None
        self.info = None
        self._pending = None
        self.in_layer = False
        self.ctx_tracker = ContextTracker(('v_T', 'v_W'))
        self.not_predicted = [False, False]
        try:
            self._activate(path)
        except ModelFileError as err:
            # Loses nothing: the controller sees no prediction and falls back; version 0
            # on active_model tells it not to wait for one.
            self.get_logger().error('model not loaded, publishing no predictions: %s' % err)
            none = ModelInfo(path=str(path))
            none.header.stamp = self.get_clock().now().to_msg()
            none.header.frame_id = MODEL_FRAME
            self._info_pub.publish(none)
        self._last_cmd = None
        self.u_prev = self.u_nominal.copy()
        self.predictions = 0
        self.held_inputs = 0            # boundaries without the command of period k-1
        self._held_layer = None
        self._pub = self.create_publisher(ModelPrediction, 'prediction', qos.CONTROL_RECORD)
        self._cmd_sub = self.create_subscription(ProcessCommand, 'process_command',
                                                 self._on_command, qos.CONTROL)
        self.create_subscription(WireFeedState, 'wire_feed_state', self.on_boundary,
                                 qos.CONTROL)
        self.create_subscription(ModelInfo, 'model_update', self._on_update, qos.LATCHED)
        self._torch_sub = self.create_subscription(TorchState, 'torch_state', self._on_torch,
                                                   qos.STATE)
        self.create_subscription(LayerPlan, 'layer_plan', self._on_plan, qos.LATCHED)
        self.create_subscription(Temperature, 'temperature_proxy', self._on_temperature,
                                 qos.CONTROL)
        self.create_subscription(LayerRecord, 'layer_record', self._on_record, qos.RECORD)
        self.torch_s = math.nan
        self.plan = None
        self._records = {}              # (build_id, layer) -> (s, measured dh)
        self.command_wait = p['command_wait']
        self._waiting = None            # the boundary that waits for its command
        self._wait_timer = self.create_timer(max(self.command_wait, 1e-3), self._on_wait_over,
                                             clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._wait_timer.cancel()

    def _activate(self, path: str) -> None:
        model, meta = load_model(path)
        self.predictor = OnlinePredictor.from_model(model)
        self.ctx_tracker = ContextTracker(model.inputs)
        self.not_predicted = [not a for a in model.outputs_active]
        self.info = model_info(meta, path)
        self.info.header.stamp = self.get_clock().now().to_msg()
        self.info.header.frame_id = MODEL_FRAME
        if not self.ctx_tracker.empty:
            self.get_logger().info('model inputs: %s' % ', '.join(model.inputs))
        if any(self.not_predicted):
            self.get_logger().warn('the model does not predict %s (no such measurement in its '
                                   'data): flagged in every prediction'
                                   % ', '.join(n for n, x in zip(('dh', 'w'),
                                                                 self.not_predicted) if x))
        check = meta.get('control_check')
        if isinstance(check, dict) and check.get('fit_for_control') is False:
            self.get_logger().warn(
                'the model is marked not fit for control: its sensitivities d y / d u have '
                'the process\'s signs on too few of its validation samples (%s); the '
                'controller acts on them' % ', '.join(
                    '%s %.0f %%' % (k, 100.0 * v) for k, v in sorted(check.items())
                    if '/' in k and isinstance(v, (int, float))))
        self._info_pub.publish(self.info)
        self.horizon = tuple(
            n if n > 0 else auto for n, auto in
            zip(self.horizon_param, rise_horizon(self.predictor, self.u_nominal)
                if 0 in self.horizon_param else (1, 1)))
        self.get_logger().info('model version %d (%s, size %d) active from %s; horizon %s '
                               'periods' % (self.info.version, self.info.structure,
                                            self.info.size, path, list(self.horizon)))

    def _on_update(self, msg: ModelInfo) -> None:
        if self.info is not None and msg.version == self.info.version:
            return
        self._pending = msg
        if not self.in_layer:
            self._swap()

    def _swap(self) -> None:
        msg, self._pending = self._pending, None
        try:
            self._activate(msg.path)
        except ModelFileError as err:
            self.get_logger().error('model update to version %d refused, keeping %s: %s'
                                    % (msg.version, self.info.version if self.info else '-',
                                       err))

    # --- context ----------------------------------------------------------------------
    def _on_torch(self, msg: TorchState) -> None:
        self.torch_s = float(msg.s)

    def _on_plan(self, msg: LayerPlan) -> None:
        self.plan = msg if msg.active else None
        if self.plan is not None and not self.in_layer:
            self.layer_start_input(msg.layer)   # found now, before arc on, and kept

    def layer_start_input(self, layer: int) -> np.ndarray:
        """u_{-1} of this layer: the active model inverted for the plan's mean targets.

        The dh target is the plan's mean of target_height - previous_height (clipped to
        [0.1 mm, max_layer_height_target]), w* its target_width. Without a plan of this
        layer, with 'nominal', or when the model gives nothing finite: nominal_input.
        """
        plan = self.plan
        if not self.start_from_model or self.predictor is None or plan is None \
                or plan.layer != layer:
            return self.u_nominal.copy()
        try:
            th = np.asarray(plan.target_height, dtype=float)
            ph = np.asarray(plan.previous_height, dtype=float)
            inc = th - ph if th.shape == ph.shape else np.array([math.nan])
            inc = inc[np.isfinite(inc)]
            dh = float(np.clip(np.mean(inc), 1e-4, self.dh_cap)) if inc.size else math.nan
            w = float(plan.target_width)
            length = float(plan.path_length)
            if not (math.isfinite(dh) and math.isfinite(w) and w > 0 and
                    math.isfinite(length) and length > 0):
                return self.u_nominal.copy()
            key = (self.info.version, round(dh, 5), round(w, 5), round(length, 4))
            if key not in self._start_cache:
                x0 = self.predictor.state
                u = layer_input(self.predictor, (dh, w), self.u_min, self.u_max, length,
                                self.period_ns * 1e-9, fallback=self.u_nominal,
                                regularisation=self.start_rho)
                self.predictor.set_state(x0)
                self._start_cache = {key: np.clip(u, self.u_min, self.u_max)}
                self.get_logger().info(
                    'layer %d: starts from v_T %.2f mm/s, v_W %.1f mm/s (model %d inverted '
                    'for dh %.2f mm, w %.2f mm)' % (layer, 1e3 * u[0], 1e3 * u[1],
                                                    self.info.version, 1e3 * dh, 1e3 * w))
            return self._start_cache[key].copy()
        except ValueError as err:
            self.get_logger().warn('layer %d: no layer start input from the model (%s): '
                                   'nominal_input' % (layer, err))
            return self.u_nominal.copy()

    def _on_temperature(self, msg: Temperature) -> None:
        self.ctx_tracker.set_temperature(float(msg.temperature))

    def _on_record(self, msg: LayerRecord) -> None:
        s = np.asarray(msg.s, dtype=float)
        dh = np.asarray(msg.layer_height, dtype=float)
        vt = np.asarray(msg.torch_speed, dtype=float)
        if s.shape == dh.shape == vt.shape:
            self._records[(msg.build_id, int(msg.stats.layer))] = (s, dh, vt)
            while len(self._records) > 4:
                del self._records[next(iter(self._records))]

    def _start_context(self, layer: int) -> None:
        plan = self.plan
        if self.ctx_tracker.empty:
            return
        if plan is None or plan.layer != layer:
            self.ctx_tracker.start_layer(layer, 1 if layer % 2 == 0 else -1, math.nan)
            return
        self.ctx_tracker.start_layer(layer, plan.direction, plan.path_length,
                                 self._records.get((plan.build_id, layer - 1)),
                                 self._records.get((plan.build_id, layer - 2)))

    def _context_pair(self, u_prev: np.ndarray):
        """(context where the torch is, context where it will be after this period)."""
        if self.ctx_tracker.empty:
            return None, None
        for queued in drain(self._torch_sub, 100):
            self.torch_s = float(queued.s)
        c = self.ctx_tracker
        s_now = self.torch_s
        now = c.vector(s_now).copy()
        s_next = s_now + c.direction * float(u_prev[0]) * self.period_ns * 1e-9
        if c.length > 0:
            s_next = min(max(s_next, 0.0), c.length)
        return now, c.vector(s_next).copy()

    def _on_command(self, msg: ProcessCommand) -> None:
        self._last_cmd = msg
        w = self._waiting
        if w is not None and self._closes(msg, w):
            self._waiting = None
            self._wait_timer.cancel()
            self._predict(w, True)

    def _on_wait_over(self) -> None:
        self._wait_timer.cancel()
        w, self._waiting = self._waiting, None
        if w is not None:
            self._predict(w)

    def _has_command_for(self, msg: WireFeedState) -> bool:
        for queued in drain(self._cmd_sub, 100):
            self._last_cmd = queued
        return self._last_cmd is not None and self._closes(self._last_cmd, msg)

    def _closes(self, cmd: ProcessCommand, boundary: WireFeedState) -> bool:
        """`cmd` is the command of the period that `boundary` closes (stamped t_k - T)."""
        return to_ns(cmd.header.stamp) == to_ns(boundary.header.stamp) - self.period_ns

    def on_boundary(self, msg: WireFeedState) -> None:
        if self._waiting is not None:   # a newer boundary: the old one waits no longer
            self._on_wait_over()
        if not msg.arc_on:
            self.in_layer = False
            if self._pending is not None:
                self._swap()
            return
        if self.predictor is None:
            return
        if self.in_layer and msg.period > 0:
            have = self._has_command_for(msg)
            if not have and self.command_wait > 0.0:
                self._waiting = msg
                self._wait_timer.reset()
                return
            self._predict(msg, have)
            return
        self._predict(msg)

    def _predict(self, msg: WireFeedState, have_command: Optional[bool] = None) -> None:
        """Advance the state with u_{k-1} and publish the prediction stamped t_k."""
        if msg.period == 0 or not self.in_layer:
            self.in_layer = True
            self.u_prev = self.layer_start_input(msg.layer)
            if self.reset_each_layer:
                self.predictor.reset()
            self._start_context(msg.layer)
            ybar, jac = predict_ahead(self.predictor, self.u_prev,
                                      self._context_pair(self.u_prev)[1], self.horizon)
        else:
            # The command of period k-1 may be queued behind this boundary (another topic):
            # take it first, or the state would advance with the one before.
            if have_command is None:
                have_command = self._has_command_for(msg)
            if have_command:
                self.u_prev = np.array([self._last_cmd.torch_speed, msg.applied])
            else:
                # No command for period k-1 reached us: the hardware held the previous one.
                self.u_prev = np.array([self.u_prev[0], msg.applied])
                self.held_inputs += 1
                if self._held_layer != msg.layer:
                    self._held_layer = msg.layer
                    self.get_logger().warn(
                        'layer %d period %d: no command for period %d within command_wait of '
                        'the boundary; advancing with the previous torch speed (%d so far)'
                        % (msg.layer, msg.period, msg.period - 1, self.held_inputs))
            ctx_now, ctx_next = self._context_pair(self.u_prev)
            self.predictor.advance(self.u_prev, ctx_now)
            ybar, jac = predict_ahead(self.predictor, self.u_prev, ctx_next, self.horizon)
        out = ModelPrediction()
        out.header.stamp = msg.header.stamp
        out.header.frame_id = PATH_FRAME
        out.layer = msg.layer
        out.period = msg.period
        out.input_applied = [float(v) for v in self.u_prev]
        out.free_response = [float(v) for v in ybar]
        out.jacobian = [float(v) for v in np.asarray(jac).reshape(4)]
        out.predicted_output = out.free_response
        out.state_norm = float(self.predictor.state_norm())
        out.model_version = self.info.version
        out.output_not_predicted = list(self.not_predicted)
        out.horizon = [int(n) for n in self.horizon]
        used = [not x for x in self.not_predicted]
        out.valid = bool(np.all(np.isfinite(ybar[used])) and np.all(np.isfinite(jac[used])))
        self._pub.publish(out)
        self.predictions += 1


def main(args=None):
    raise SystemExit(run_node(RnnPrediction, args))


if __name__ == '__main__':
    main()

"""The 10 Hz one-step-ahead geometry controller (Section II.E of the paper).

Period k (docs/ARCHITECTURE.md, "One control period"): the boundary message `wire_feed_state`
stamped t_k tells that period k begins and which wire feed was applied in period k-1; the
prediction node answers with the prediction stamped t_k; this node takes exactly that
prediction (not an older one), the target y* at the path position the torch will reach,
solves the QP and publishes u_k stamped t_k. Strategies that need no model (baseline,
log-log) answer the boundary at once. If the prediction stamped t_k has not arrived within
`prediction_timeout` of wall time (`first_prediction_timeout` at period 0 of a layer while a
live prediction node has announced its model on `active_model`: the first boundary of a build
can reach it late), the controller falls back (hold or log-log, by parameter) and says so on
`diagnostics`; it falls back at once while the prediction node announces version 0 (no model
loaded). Every command it publishes lies within the bounds and rate
limits whatever arrives (see core.safety).

Measurement feedback (core.feedback, parameters `observer_gain`, `feedforward_gain`; all 0:
the paper's controller): every valid `bead_geometry` of the current layer updates an
estimate of the model's error at the measured position, and the QP tracks the model's free
response plus that estimate; with `rnn_adaptive` a correction profile along the path is also
learned from layer to layer. An output the model does not predict (`output_not_predicted`)
is dropped from the QP's cost.
"""
import math

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from waam_common import qos
from waam_common.frames import PATH_FRAME
from waam_common.node_main import run_node
from waam_common.params import declare_all, Param, ParameterError
from waam_common.stamps import to_ns, to_stamp
from waam_common.take import drain
from waam_interfaces.msg import (BeadGeometry, ControlStep, LayerPlan, ModelInfo,
                                 ModelPrediction, ProcessCommand, TorchState, WireFeedState)
from waam_model.core.horizon import MAX_HORIZON as MAX_TARGET_HORIZON
from waam_model.core.loglog import LogLogModel
from waam_model.defaults import DEFAULT_LOGLOG, resolve

from waam_controller.core.ends import (check_crater_fill, check_start_program, fill_feed,
                                       plan_start_program)
from waam_controller.core.feedback import FeedbackConfig, LayerFeedback
from waam_controller.core.period import ControlPeriod
from waam_controller.core.qp import ControllerConfig
from waam_controller.core.strategies import (make_strategy, MODEL_STRATEGIES, PLAN_STRATEGIES,
                                             ProgramStrategy)
from waam_controller.core.targets import check_plan, increment_target, PreviousLayer

STRATEGIES = PLAN_STRATEGIES

PARAMS = [
    Param('strategy', 'rnn', 'strategy used when the layer plan names none', choices=STRATEGIES),
    Param('regularisation', [0.01, 0.1], 'Lambda = diag(l_vT, l_vW), dimensionless', 0.0, 1e6),
    Param('weights', [1.0, 1.0], 'W = diag(w_dh, w_w), dimensionless', 0.0, 1e6),
    Param('input_prior', [0.0, 0.0], 'rho = [rho_vT, rho_vW], mm^2: cost of an input one box '
          'width from nominal_input (0: off, the paper\'s QP)', 0.0, 1e3),
    Param('max_increment', [0.002, 0.00423], 'm/s, |u_k - u_{k-1}| limit per step',
          1e-6, 0.1),
    Param('input_min', [0.002, 0.0212], 'm/s, lower bounds of [v_T, v_W]', 0.0, 1.0),
    Param('input_max', [0.015, 0.1058], 'm/s, upper bounds of [v_T, v_W]', 1e-4, 1.0),
    Param('step_size', 0.3, 'alpha of u_k = u_{k-1} + alpha du', 1e-3, 1.0),
    Param('control_rate', 10.0, 'Hz, control periods per second', 1.0, 100.0),
    Param('target', [0.0018, 0.0052], 'm, nominal [dh*, w*] (the plan overrides w*)',
          1e-5, 0.1),
    Param('nominal_input', [0.0075, 0.0635], 'm/s, u* = [v_T*, v_W*]', 1e-4, 1.0),
    Param('vpd_band', [0.0, 0.0], 'v_W/v_T band [min, max] kept by the QP ([0, 0]: off)',
          0.0, 1000.0),
    Param('fallback', 'hold', 'what a fault falls back to', choices=('hold', 'loglog')),
    Param('loglog_path', '', 'log-log coefficients (JSON); "": the shipped ones'),
    Param('max_layer_height_target', 0.004, 'm, cap on dh* per step', 1e-4, 0.02),
    Param('prediction_timeout', 0.05, 's (wall), wait for the prediction of a period',
          0.001, 5.0),
    Param('first_prediction_timeout', 1.0, 's (wall), wait for the prediction of period 0 of a '
          'layer while a live prediction node has announced its model (the first boundary of a '
          'build can reach it late: discovery); below the simulator\'s lockstep_timeout',
          0.001, 5.0),
    Param('observer_gain', [0.0, 0.0], 'weight of each new measurement in the in-layer '
          'estimate of the model error [dh, w] (0: no measurement feedback, the paper)', 0.0, 1.0),
    Param('feedforward_gain', 0.0, 'rnn_adaptive: learning gain of the correction profile '
          'along the path, per direction, from layer to layer (0: off)', 0.0, 1.0),
    Param('feedforward_resolution', 0.002, 'm, bin width of that profile along s', 1e-4, 0.1),
    Param('feedforward_zone', 0.0, 'm, learn the profile only this close to a wall end '
          '(0: the whole path)', 0.0, 1.0),
    Param('max_correction', [0.0015, 0.002], 'm, bound on each correction [dh, w]', 1e-5, 0.02),
    Param('qp_max_iterations', 4000, 'OSQP iteration cap per solve (a cap of 1 makes every '
          'solve end unsolved: fault injection)', 1, 100000),
]


class GeometryController(Node):
    """Publishes one process command per control period while a layer is printed."""

    def __init__(self, **kwargs):
        super().__init__('geometry_controller', **kwargs)
        p = declare_all(self, PARAMS)
        for name in ('regularisation', 'weights', 'input_prior', 'max_increment', 'input_min',
                     'input_max', 'target', 'nominal_input', 'vpd_band'):
            if len(p[name]) != 2:
                raise ParameterError("parameter '%s': value %r must hold 2 numbers"
                                     % (name, p[name]))
        for name in ('observer_gain', 'max_correction'):
            if len(p[name]) != 2:
                raise ParameterError("parameter '%s': value %r must hold 2 numbers [dh, w]"
                                     % (name, p[name]))
        self.config = ControllerConfig.from_node_params(p)
        self.fb_config = FeedbackConfig.from_node_params(p)
        try:
            self.config.validate()
            self.fb_config.validate()
        except ValueError as err:
            raise ParameterError(str(err))
        self.feedback = None            # LayerFeedback of the current build
        self._fb_build = None
        self._fb_layer = None
        self._mask = None               # outputs the model predicts (None: both)
        self.default_strategy = p['strategy']
        path = resolve(p['loglog_path'], DEFAULT_LOGLOG)
        try:
            self.loglog = LogLogModel.load(path)
        except (OSError, ValueError) as err:
            if p['fallback'] == 'loglog' or p['strategy'] == 'loglog':
                raise ParameterError("parameter 'loglog_path': cannot load %r (%s)"
                                     % (path, err))
            self.get_logger().error('log-log model not loaded (%s): the loglog strategy '
                                    'is unavailable' % err)
            self.loglog = None
        self.timeout = p['prediction_timeout']
        self.period = 1.0 / p['control_rate']
        self.period_ns = int(round(1e9 * self.period))
        self.strategy = None
        self.plan = None
        self.prev = None
        self.torch = None
        self.fallbacks = {}
        self._predictions = {}
        self._pending = None
        self._early = None
        self._fill_feed = None      # m/s, v_W of the running layer's crater fill, once begun
        self._model_seen = False
        self._announced = None          # the ModelInfo a prediction node announced
        # the period's glue (u_{k-1}, layer start, target position, feedback), shared with
        # the in-process loop of waam_tools
        self.core = ControlPeriod(self.config, self.period)
        self._cmd_pub = self.create_publisher(ProcessCommand, 'process_command',
                                              qos.CONTROL_RECORD)
        self._step_pub = self.create_publisher(ControlStep, 'control_step', qos.CONTROL_RECORD)
        self._diag_pub = self.create_publisher(DiagnosticArray, 'diagnostics', qos.CONTROL)
        self.create_subscription(LayerPlan, 'layer_plan', self.on_plan, qos.LATCHED)
        self._torch_sub = self.create_subscription(TorchState, 'torch_state', self._on_torch,
                                                   qos.STATE)
        self.create_subscription(WireFeedState, 'wire_feed_state', self.on_boundary,
                                 qos.CONTROL)
        self.create_subscription(ModelPrediction, 'prediction', self.on_prediction,
                                 qos.CONTROL)
        # One-shot deadline for the prediction of the pending period (wall time: in
        # lockstep the sim clock stands still while it waits for our command).
        self._deadline = self.create_timer(self.timeout, self._on_deadline,
                                           clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._deadline.cancel()
        self._first_deadline = self.create_timer(p['first_prediction_timeout'],
                                                 self._on_deadline,
                                                 clock=Clock(clock_type=ClockType.STEADY_TIME))
        self._first_deadline.cancel()
        self._model_sub = self.create_subscription(ModelInfo, 'active_model', self._on_model,
                                                   qos.LATCHED)
        self.create_subscription(BeadGeometry, 'bead_geometry', self._on_geometry, qos.CONTROL)

    # --- inputs -------------------------------------------------------------------------
    def on_plan(self, msg: LayerPlan) -> None:
        if not msg.active:
            self.plan = None
            self._pending = None
            return
        why = check_plan(msg.path_length, msg.direction, msg.s, msg.target_height,
                         msg.previous_height, msg.target_width) or \
            check_start_program(msg.start_factor, msg.start_length) or \
            check_crater_fill(msg.crater_fill_time, msg.crater_fill_feed_ratio)
        if why is not None:
            # Refused, never applied: the controller stays idle for this layer (no command
            # from it), and a latched bad plan cannot crash-loop a restarted node.
            self.get_logger().error('layer %d: layer plan refused: %s' % (msg.layer, why))
            self.plan = None
            self._pending = None
            self._report_text('layer plan refused: ' + why, msg.layer)
            return
        name = msg.strategy or self.default_strategy
        if name not in STRATEGIES:
            self.get_logger().error('layer plan names unknown strategy %r, using %r'
                                    % (name, self.default_strategy))
            name = self.default_strategy
        self.plan = msg
        self._fill_feed = None
        self.prev = PreviousLayer(msg.s, msg.previous_height, substrate=msg.layer == 0)
        self.target_s = np.asarray(msg.s, dtype=float)
        self.target_h = np.asarray(msg.target_height, dtype=float)
        self.width_target = msg.target_width if msg.target_width > 0.0 else self.config.target[1]
        if name == 'loglog' and self.loglog is None:
            self.get_logger().error('loglog strategy without a log-log model: holding u*')
            name = 'baseline'
        if name == 'program':
            try:
                self.strategy = ProgramStrategy(msg.program_fraction, msg.program_torch_speed,
                                                msg.program_wire_feed_rate, self.config)
            except ValueError as err:
                self.get_logger().error('layer %d: bad input program (%s): holding u*'
                                        % (msg.layer, err))
                self.strategy = make_strategy('baseline', self.config)
            u_start = None
        else:
            self.strategy = make_strategy(name, self.config, loglog=self.loglog)
            u_start = self.config.u_nominal
        self._start_feedback(msg, name)
        self.core.start_layer(self.strategy, msg.direction, msg.path_length,
                              self._target, u_start,
                              self.feedback if self._fb_layer == msg.layer else None,
                              plan_start_program(msg.direction, msg.start_factor,
                                                 msg.start_length))
        if self._early is not None and self._early.layer == msg.layer:
            self.on_boundary(self._early)

    def _start_feedback(self, plan: LayerPlan, name: str) -> None:
        """Close the previous layer's feedback (learning from it) and open this one's."""
        if not self.fb_config.active or name not in MODEL_STRATEGIES:
            self._fb_layer = None
            return
        if self.feedback is not None and self._fb_layer is not None \
                and self._fb_build == plan.build_id and self._fb_layer != plan.layer:
            res = self.feedback.finish_layer()
            if res is not None:
                self.get_logger().info(
                    'layer %d: path feed-forward learned from %d measurements (mean |error| '
                    'dh %.3f mm, w %.3f mm with it)' % (self._fb_layer, res['samples'],
                                                        1e3 * res['used'][0],
                                                        1e3 * res['used'][1]))
        if self.feedback is None or self._fb_build != plan.build_id or \
                abs(self.feedback.length - plan.path_length) > 1e-9:
            try:
                self.feedback = LayerFeedback(self.fb_config, plan.path_length)
            except ValueError as err:
                self.get_logger().error('layer %d: no measurement feedback (%s)'
                                        % (plan.layer, err))
                self.feedback, self._fb_layer = None, None
                return
            self._fb_build = plan.build_id
        self.feedback.start_layer(plan.direction, learn=name == 'rnn_adaptive')
        self._fb_layer = plan.layer

    def _on_geometry(self, msg: BeadGeometry) -> None:
        if self.feedback is None or self._fb_layer is None or msg.layer != self._fb_layer \
                or not msg.valid:
            return
        self.feedback.measure(float(msg.s), (float(msg.layer_height), float(msg.width)))

    def _on_model(self, msg: ModelInfo) -> None:
        self._announced = msg

    def model_announced(self) -> bool:
        """A prediction node that is still there announced a model (latched active_model)."""
        return (self._announced is not None and self._announced.version > 0
                and self._model_sub.get_publisher_count() > 0)

    def no_model_announced(self) -> bool:
        """A prediction node that is still there announced that it has no model (version
        0): no prediction will come, so a model strategy falls back at once."""
        return (self._announced is not None and self._announced.version == 0
                and self._model_sub.get_publisher_count() > 0)

    def _on_torch(self, msg: TorchState) -> None:
        # the newest of a burst is the one that counts: take the queued ones in this round
        for queued in drain(self._torch_sub, 100):
            msg = queued
        self.torch = msg

    def on_boundary(self, msg: WireFeedState) -> None:
        plan = self.plan
        if not msg.arc_on:
            return
        if plan is None or msg.layer != plan.layer:
            # The plan of this layer may still be on its way (another topic): answer the
            # boundary as soon as it arrives.
            self._early = msg
            return
        self._early = None
        t_ns = to_ns(msg.header.stamp)
        if self._pending is not None and self._pending[0] < t_ns:
            self._tick()  # the previous period's prediction never came: answer it now
        self._pending = (t_ns, msg.period, self.core.u_previous(msg.period, msg.applied))
        if not self.strategy.needs_prediction or t_ns in self._predictions \
                or self.no_model_announced():
            self._tick()
        elif msg.period == 0 and self.model_announced():
            self._first_deadline.reset()
        else:
            self._deadline.reset()

    def on_prediction(self, msg: ModelPrediction) -> None:
        self._model_seen = True
        t_ns = to_ns(msg.header.stamp)
        self._predictions[t_ns] = msg
        if len(self._predictions) > 20:
            del self._predictions[min(self._predictions)]
        if self._pending is not None and self._pending[0] == t_ns:
            self._tick()

    def _disarm(self) -> None:
        self._deadline.cancel()
        self._first_deadline.cancel()

    def _on_deadline(self) -> None:
        self._disarm()
        if self._pending is not None:
            self._tick()

    # --- the tick -----------------------------------------------------------------------
    def _tick(self) -> None:
        t_ns, k, u_prev = self._pending
        self._pending = None
        self._disarm()
        plan = self.plan
        pred = self._predictions.get(t_ns)
        prediction, age, version, u_pred = None, math.inf, 0, None
        horizon = 1
        if pred is not None and pred.valid:
            prediction = (np.array(pred.free_response), np.array(pred.jacobian).reshape(2, 2))
            age, version = 0.0, pred.model_version
            self._check_mask(pred)
            # dh* where the torch will be when the predicted dh is laid (horizon periods on)
            horizon = min(max(int(pred.horizon[0]), 1), MAX_TARGET_HORIZON)
            if k == 0:  # the layer start input the prediction was made about
                u_pred = np.array(pred.input_applied, dtype=float)
        elif self._predictions:
            age = (t_ns - max(self._predictions)) * 1e-9
        for queued in drain(self._torch_sub, 100):  # a torch state queued behind this tick
            self.torch = queued
        if self._in_crater_fill(plan):
            return self._fill(t_ns, k, plan)
        s_now = self.torch.s if self.torch is not None else (
            0.0 if plan.direction >= 0 else plan.path_length)
        res = self.core.step(
            k, s_now, prediction, horizon, prediction_input=u_pred, prediction_age_s=age,
            now=t_ns * 1e-9,
            model_available=((self._model_seen or self.model_announced()
                              or not self.strategy.needs_prediction)
                             and not (self.no_model_announced() and pred is None)),
            predicted_outputs=self._mask, u_prev=u_prev)
        out, s_target, u_prev = res.out, res.s_target, res.u_prev
        fell_back = res.fell_back
        cmd = ProcessCommand()
        cmd.header.stamp = to_stamp(t_ns * 1e-9)
        cmd.header.frame_id = PATH_FRAME
        sent = res.sent      # the strategy's u_k, with the layer's start program applied
        cmd.torch_speed, cmd.wire_feed_rate = float(sent[0]), float(sent[1])
        cmd.arc_on = True
        cmd.layer = plan.layer
        cmd.direction = 1 if plan.direction >= 0 else -1
        cmd.period = k
        cmd.mode = ProcessCommand.MODE_NOMINAL if not fell_back else (
            ProcessCommand.MODE_FALLBACK_LOGLOG if self.config.fallback == 'loglog'
            else ProcessCommand.MODE_FALLBACK_HOLD)
        self._cmd_pub.publish(cmd)
        step = ControlStep()
        step.header = cmd.header
        step.layer, step.period = plan.layer, k
        step.strategy = self.strategy.name
        step.s, step.s_target = float(s_now), float(s_target)
        step.input_previous = [float(v) for v in u_prev]
        step.input = [cmd.torch_speed, cmd.wire_feed_rate]
        step.target = [float(v) for v in out.y_target]
        step.predicted = [float(v) for v in out.predicted_y]
        step.qp_status = out.qp_status
        step.fallback_reason = out.reason.value if fell_back else ''
        step.model_version = version
        self._step_pub.publish(step)
        if fell_back:
            self.fallbacks[out.reason.value] = self.fallbacks.get(out.reason.value, 0) + 1
            self._report(step)

    def _in_crater_fill(self, plan: LayerPlan) -> bool:
        t = self.torch
        return (plan.crater_fill_time > 0.0 and t is not None and t.crater_fill
                and t.layer == plan.layer)

    def _fill(self, t_ns: int, k: int, plan: LayerPlan) -> None:
        """A period of the crater fill: the torch stands (v_T 0), v_W the fill's, chosen
        once from the layer's last command (core.ends.fill_feed: within [v_W,min, that
        v_W]); no QP, no control step."""
        if self._fill_feed is None:
            last = self.core.last_sent
            self._fill_feed = fill_feed(plan.crater_fill_feed_ratio,
                                        float(last[1]) if last is not None else math.nan,
                                        float(self.config.u_min[1]))
        cmd = ProcessCommand(torch_speed=0.0, wire_feed_rate=float(self._fill_feed),
                             arc_on=True, layer=plan.layer, period=k,
                             direction=1 if plan.direction >= 0 else -1,
                             mode=ProcessCommand.MODE_CRATER_FILL)
        cmd.header.stamp = to_stamp(t_ns * 1e-9)
        cmd.header.frame_id = PATH_FRAME
        self._cmd_pub.publish(cmd)

    def _check_mask(self, pred: ModelPrediction) -> None:
        mask = tuple(not bool(x) for x in pred.output_not_predicted)
        mask = None if all(mask) else mask
        if mask != self._mask:
            self._mask = mask
            if mask is not None:
                self.get_logger().warn(
                    'the model predicts %s only: %s dropped from the QP'
                    % (' and '.join(n for n, m in zip(('dh', 'w'), mask) if m) or 'nothing',
                       ' and '.join(n for n, m in zip(('dh', 'w'), mask) if not m)))

    def _target(self, s: float) -> np.ndarray:
        h_star = float(np.interp(s, self.target_s, self.target_h))
        dh = float(increment_target(h_star, self.prev.at(s), self.config.dh_max_target))
        return np.array([dh, self.width_target])

    def _report_text(self, message: str, layer: int) -> None:
        d = DiagnosticArray()
        d.header.stamp = self.get_clock().now().to_msg()
        st = DiagnosticStatus(level=DiagnosticStatus.ERROR, name='geometry_controller',
                              message=message, hardware_id='controller')
        st.values = [KeyValue(key='layer', value=str(layer))]
        d.status = [st]
        self._diag_pub.publish(d)

    def _report(self, step: ControlStep) -> None:
        d = DiagnosticArray()
        d.header.stamp = step.header.stamp
        st = DiagnosticStatus(level=DiagnosticStatus.WARN, name='geometry_controller',
                              message='fallback: ' + step.fallback_reason,
                              hardware_id='controller')
        st.values = [KeyValue(key=k, value=str(v)) for k, v in sorted(self.fallbacks.items())]
        st.values.append(KeyValue(key='layer', value=str(step.layer)))
        st.values.append(KeyValue(key='period', value=str(step.period)))
        d.status = [st]
        self._diag_pub.publish(d)


def main(args=None):
    raise SystemExit(run_node(GeometryController, args))


if __name__ == '__main__':
    main()

"""Build sequencer: the `build_part` action server that prints a thin wall layer by layer.

For each layer: publish the layer plan (targets and the previous layer's measured heights;
the robot positions the torch at the layer start, the controller takes its targets from
it), arc on, the controller streams commands at 10 Hz until the path end, arc off (the cell
stops the arc at the path end; the run-out lets the trailing scanner cover the end), record
the layer (`layer_record`), give feedback, and wait the inter-layer time on the node clock
(sim time in simulation). With the rnn_adaptive strategy it calls `fine_tune` during the
wait and waits until the prediction node runs the new version. Cancel turns the arc off at
once and deactivates the plan.
"""
import math
import threading
import time
import uuid
from typing import Optional

import numpy as np
from rclpy.action import ActionServer, CancelResponse, GoalResponse
from rclpy.node import Node
from rclpy.task import Future
from diagnostic_msgs.msg import DiagnosticStatus
from sensor_msgs.msg import Temperature
from std_srvs.srv import SetBool
from waam_common import qos
from waam_common.endpoints import publisher_names
from waam_common.frames import PATH_FRAME
from waam_common.node_main import run_node
from waam_common.params import declare_all, Param, ParameterError
from waam_common.stamps import sec_to_ns, to_ns
from waam_common.take import drain
from waam_interfaces.action import BuildPart
from waam_interfaces.msg import (ArcState, BeadGeometry, ControlStep, LayerPlan, LayerRecord,
                                 LayerStats, ModelInfo, TorchState, WireFeedState)
from waam_interfaces.srv import FineTune

from waam_controller.core.measurements import geometry_problem
from waam_controller.core.stats import build_summary, layer_statistics, LayerStatistics
from waam_controller.core.build_state import load_state, saved_offset, save_state
from waam_controller.core.goals import check_goal
from waam_controller.core.interpass import (InterpassConfig, MAX_TEMPERATURE, may_start,
                                             window)
from waam_controller.core.ends import (END_MODES, EndLearner, learn_end_programs,
                                       MAX_CRATER_FILL_TIME, sequencer_end_config)
from waam_controller.core.strategies import MODEL_STRATEGIES, PLAN_STRATEGIES
from waam_controller.core.targets import LayerPlanner, PreviousLayer, reference_offset

#: s (wall) after the graph shows the prediction path: the middleware completes each match
#: on the publisher's side moments after the subscriber's side is visible
PATH_SETTLE_S = 1.0
#: s (wall), longest wait for the prediction node's endpoints before the first layer
PATH_WAIT_S = 10.0
#: s, how long a node stopped mid-build stays on the graph after it aborted the goal: the
#: result is a service response, and one lost on a loaded machine is sent again only when
#: the client answers the writer's next heartbeat (Fast DDS: every 3 s)
RESULT_LINGER_S = 4.0
#: s (wall), the one deadline of the abort path of a node told to stop mid-build: the arc-off
#: request and the plan's deactivation together, then the goal is aborted whatever answered
#: (a power source that is going too turns its arc off on its own way out). With the linger
#: it stays below what the graph gives the sequencer (waam_tools.graph.SEQUENCER_STOP_S).
ABORT_DEADLINE_S = 2.0
STRATEGIES = PLAN_STRATEGIES

PARAMS = [
    Param('strategy', 'baseline', 'strategy when the goal names none', choices=STRATEGIES),
    Param('length', 0.110, 'm, wall length L', 0.01, 2.0),
    Param('target_width', 0.0052, 'm, w*', 1e-4, 0.05),
    Param('target_height', 0.050, 'm, total wall height H', 1e-4, 1.0),
    Param('layer_height', 0.0018, 'm, nominal dh* per layer', 1e-5, 0.02),
    Param('n_layers', 25, 'layers to print at most (0: until the target height)', 0, 10000),
    Param('dwell', 45.0, 's, inter-layer wait on the node clock', 0.0, 3600.0),
    Param('grid_step', 0.0005, 'm, path grid of the layer plan', 1e-5, 0.01),
    Param('layer_reference_gain', 0.25, "share of the wall's lag behind the plan a layer's "
          'target height takes on each layer (0: the plan, the paper; 1: one layer on top of '
          'the wall as laid; core.targets.reference_offset)', 0.0, 1.0),
    Param('edge_exclusion', 0.005, 'm, excluded at each end for the *_ex SDs', 0.0, 0.1),
    Param('pause_sim_during_finetune', True, 'hold the sim clock while fine-tuning (sim only)'),
    Param('layer_timeout', 600.0, 's (wall), longest a layer may take before abort',
          1.0, 86400.0),
    Param('last_geometry_wait', 2.0, 's (wall), longest wait after a layer for the bead '
          'geometry of its last period before the layer is recorded without it', 0.0, 600.0),
    Param('service_timeout', 60.0, 's (wall), longest wait for a service answer', 0.1, 3600.0),
    Param('finetune_layers', 2, 'layers the fine-tuning uses', 1, 100),
    Param('state_file', '', 'JSON file where the build state is kept after every layer; a '
          'restarted sequencer given the same build_id resumes from it ("": off)'),
    Param('control_rate', 10.0, 'Hz, control periods per second (layer starts on a '
          'period boundary)', 1.0, 100.0),
    Param('stop_on_recorder_error', False, 'abort the build when the bag recorder reports '
          'a write error (false: the build goes on, the recorder resumes in a new bag)'),
    Param('end_program', 'off', 'end programs (the start program at arc on, the crater fill '
          'at arc off): off, fixed or learned (core.ends)', choices=END_MODES),
    Param('crater_fill_time', 0.0, 's, t_cf at arc off (the first one when learned), at '
          'most crater_fill_time_max', 0.0, MAX_CRATER_FILL_TIME),
    Param('crater_fill_time_max', 3.0, 's, longest crater fill (0: none)', 0.0,
          MAX_CRATER_FILL_TIME),
    Param('crater_fill_feed_ratio', 1.0, "v_W of the fill over the layer's last v_W", 0.0, 1.0),
    Param('crater_fill_max_change', 0.5, 's, largest change of t_cf per layer', 1e-3,
          MAX_CRATER_FILL_TIME),
    Param('start_factor', 1.0, 'm_s, v_T multiplier at arc on (the first one when learned)',
          0.25, 4.0),
    Param('start_factor_range', [0.5, 2.0], '[min, max] of m_s (min <= 1 <= max)', 0.25, 4.0),
    Param('start_length', 0.008, 'm, travel over which m returns to 1', 1e-4, 0.05),
    Param('end_zone', 0.005, 'm, length at each wall end the learner measures', 1e-4, 0.02),
    Param('end_learning_gain', 0.5, 'learning gain of the start program', 1e-3, 1.0),
    Param('end_level_gain', 0.5, "share of an end's height step removed per layer", 0.0, 1.0),
    Param('start_factor_max_change', 0.15, 'largest change of m_s per layer', 1e-3, 3.75),
    Param('interpass_temperature', 0.0, 'degC, interpass wait: a layer starts when the '
          'interpass_temperature reading at its start point is at or below this (0: the '
          'fixed dwell)', 0.0, MAX_TEMPERATURE),
    Param('interpass_dwell', [10.0, 300.0], 's, [least, longest] wait between layers under '
          'the interpass wait', 0.0, 86400.0),
]

#: s (wall), how often the publishers of the measurement topics are counted while geometry
#: arrives
INTRUDER_CHECK_S = 0.1
NAME_WAIT_S = 0.5           # wall s for an intruder's name, with the arc off
#: the measurement path: each topic has one publisher (the scanner, the profile processor)
MEASUREMENT_TOPICS = ('bead_geometry', 'line_profile')


#: The parameter ranges a goal's fields are checked against.
GOAL_RANGES = {p.name: (p.low, p.high) for p in PARAMS
               if p.name in ('length', 'target_width', 'target_height', 'layer_height',
                             'dwell', 'n_layers')}


class BuildSequencer(Node):
    """Serves `build_part`."""

    def __init__(self, **kwargs):
        super().__init__('build_sequencer', **kwargs)
        self.p = declare_all(self, PARAMS)
        try:
            self.end_config = sequencer_end_config(self.p)
            self.interpass = InterpassConfig(self.p['interpass_temperature'],
                                             *self.p['interpass_dwell'])
            self.interpass.validate()
        except (ValueError, TypeError) as err:
            raise ParameterError(str(err))
        self.ends: Optional[EndLearner] = None    # the build's, made at its start
        self._lock = threading.Lock()
        self.torch = None
        self.arc = None
        self.active_model = None
        self._geometry, self._steps, self._applied, self._temps = [], {}, {}, []
        self._geometry_ns = -1              # newest bead geometry stamp of the layer, ns
        self._plan_length = 0.0             # m, path length of the layer being recorded
        self.refused_geometry = 0
        self._recording = False
        self._plan_pub = self.create_publisher(LayerPlan, 'layer_plan', qos.LATCHED)
        self._record_pub = self.create_publisher(LayerRecord, 'layer_record', qos.RECORD)
        self._torch_sub = self.create_subscription(TorchState, 'torch_state', self._on_torch,
                                                   qos.STATE)
        self.create_subscription(ArcState, 'arc_state', self._on_arc, qos.LATCHED)
        # every sample of these counts in the layer record and its statistics: a deep queue
        for cls, topic, cb in ((BeadGeometry, 'bead_geometry', self._on_geometry),
                               (ControlStep, 'control_step', self._on_step),
                               (WireFeedState, 'wire_feed_state', self._on_feed),
                               (Temperature, 'temperature_proxy', self._on_temp)):
            self.create_subscription(cls, topic, cb, qos.CONTROL_RECORD)
        self._interpass = []        # (stamp s, degC) of the interpass readings of a wait
        self.create_subscription(Temperature, 'interpass_temperature', self._on_interpass,
                                 qos.CONTROL)
        self.create_subscription(ModelInfo, 'active_model', self._on_model, qos.LATCHED)
        self.create_subscription(DiagnosticStatus, 'recorder_status', self._on_recorder,
                                 qos.LATCHED)
        self._intruder = None       # the measurement topic with a second publisher
        self._recorder_error = None
        self._intruder_checked = 0.0
        self.foreign_geometry_publishers = 0
        self._arc_client = self.create_client(SetBool, 'arc_enable')
        self._tune_client = self.create_client(FineTune, 'fine_tune')
        self._pause_client = self.create_client(SetBool, 'pause_simulation')
        self._server = ActionServer(self, BuildPart, 'build_part', self._execute,
                                    goal_callback=self._on_goal,
                                    cancel_callback=lambda _: CancelResponse.ACCEPT)
        self._busy = False
        self._stopping = None       # the reason once the node is stopping (SIGINT)
        self._abort_by = None       # time.monotonic() deadline of the abort path then
        self._ended_at = None       # time.monotonic() when the last build ended
        self._end_stamp = None

    # --- data ---------------------------------------------------------------------------
    def _on_torch(self, msg):
        self._torch_state(msg)
        for queued in drain(self._torch_sub, 100):  # a burst: one executor round for all
            self._torch_state(queued)

    def _torch_state(self, msg):
        self.torch = msg
        if msg.at_path_end and not msg.moving and self._end_stamp is None and \
                msg.layer == getattr(self, '_layer', None) and self._recording:
            self._end_stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9

    def _on_arc(self, msg):
        self.arc = msg

    def prepare_shutdown(self, reason: str, graceful: bool = True):
        """The node is stopping (a stop signal): a running build turns the arc off and
        aborts its goal with `reason`. Returns the predicate 'no build is running any more',
        and after a graceful stop (SIGINT) 'the aborted goal's result has had
        RESULT_LINGER_S to reach its client' too."""
        self._abort_by = time.monotonic() + ABORT_DEADLINE_S
        self._stopping = reason
        if not self._busy:
            return lambda: True
        self.get_logger().warn('%s: aborting the running build' % reason)
        linger = RESULT_LINGER_S if graceful else 0.0
        return lambda: (not self._busy and self._ended_at is not None
                        and time.monotonic() - self._ended_at >= linger)

    def _cut_short(self) -> bool:
        """The cell turned the arc off before the path end, with a reason (a watchdog, a
        fault), not at the end of the path."""
        a = self.arc
        return (a is not None and not a.arc_on and bool(a.reason)
                and a.reason not in ('path end', 'arc off'))

    def _on_model(self, msg):
        self.active_model = msg

    def _on_recorder(self, msg):
        # latched: the recorder's state now (ERROR until it records again)
        self._recorder_error = msg.message if msg.level == DiagnosticStatus.ERROR else None

    def _layer_stop(self, wait_s: float = 0.0) -> Optional[str]:
        """Why the running layer must stop (None: it need not); an intruder is named as
        the graph knows it, after up to `wait_s` s for its name (the arc is off then)."""
        if self._intruder is not None:
            return 'more than one publisher on %s (%s)' % (
                self._intruder, ', '.join(publisher_names(self, self._intruder, wait_s)))
        if self.p['stop_on_recorder_error'] and self._recorder_error is not None:
            return 'bag recorder: %s' % self._recorder_error
        return None

    def _check_geometry_publishers(self) -> None:
        """One measurement source: a second node publishing on bead_geometry or on
        line_profile (a replay, a stray processor or scanner, an intruder) stops the layer
        with the reason."""
        now = time.monotonic()
        if now - self._intruder_checked < INTRUDER_CHECK_S or self._intruder is not None:
            return
        self._intruder_checked = now
        for topic in MEASUREMENT_TOPICS:
            if self.count_publishers(topic) > 1:
                self.foreign_geometry_publishers += 1
                self._intruder = topic
                return

    def _on_geometry(self, msg):
        if self._recording:
            self._check_geometry_publishers()
        if self._recording and msg.layer == self._layer:
            why = geometry_problem(msg.valid, msg.layer_height, msg.width, msg.total_height,
                                   msg.s, to_ns(msg.header.stamp), self._geometry_ns,
                                   self._plan_length)
            if why:
                self.refused_geometry += 1
                if self.refused_geometry in (1, 10, 100, 1000) or \
                        self.refused_geometry % 10000 == 0:
                    self.get_logger().warn('bead_geometry refused (%d so far): %s'
                                           % (self.refused_geometry, why))
                return
            with self._lock:
                self._geometry.append(msg)
                self._geometry_ns = max(self._geometry_ns, to_ns(msg.header.stamp))

    def _on_step(self, msg):
        if self._recording and msg.layer == self._layer:
            with self._lock:
                self._steps[msg.period] = msg

    def _on_feed(self, msg):
        if self._recording and msg.layer == self._layer and msg.period > 0:
            with self._lock:
                self._applied[msg.period - 1] = msg.applied

    def _may_start(self, plan: LayerPlan):
        """(whether the layer of `plan` may start now, the interpass reading it starts on)."""
        if plan.interpass_temperature <= 0.0:
            return self.now() >= plan.start_time, math.nan
        with self._lock:
            readings = list(self._interpass)
        return may_start(self.now(), plan.start_time, plan.start_deadline,
                         plan.interpass_temperature, readings)

    def _on_interpass(self, msg):
        with self._lock:
            self._interpass = (self._interpass + [(to_ns(msg.header.stamp) * 1e-9,
                                                   float(msg.temperature))])[-10:]

    def _on_temp(self, msg):
        # kept with its stamp and assigned to the layer by it in _record: whether the
        # arc_state "on" (another topic, not ordered against this one) has been taken yet
        # must not decide whether a sample counts
        if self._recording:
            with self._lock:
                self._temps.append((to_ns(msg.header.stamp), msg.temperature))

    # --- helpers ------------------------------------------------------------------------
    def now(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _wait(self, predicate, timeout: float, goal=None, stoppable: bool = True) -> bool:
        """Poll `predicate` until true (True) or `timeout` wall seconds (False); a stop of
        the node (when `stoppable`) or a cancel of `goal` ends the wait early (False)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            if (stoppable and self._stopping) or \
                    (goal is not None and goal.is_cancel_requested):
                return False
            time.sleep(0.01)
        return predicate()

    def _nodes_on(self, topic: str, publishers: bool = False) -> set:
        """Names of the nodes the graph shows subscribing to (publishing on) `topic`."""
        infos = (self.get_publishers_info_by_topic if publishers
                 else self.get_subscriptions_info_by_topic)(topic)
        return {i.node_name for i in infos}

    def _prediction_path_known(self) -> bool:
        """The graph holds the control path through the prediction node: boundaries in,
        predictions out to the controller. (The node creates these endpoints after it
        loaded its model or failed to: a node without a model needs no waiting for.)"""
        return ('rnn_prediction' in self._nodes_on('wire_feed_state')
                and 'rnn_prediction' in self._nodes_on('prediction', publishers=True)
                and 'geometry_controller' in self._nodes_on('prediction'))

    def _wait_prediction_path(self, goal_handle) -> None:
        """Bounded wait before the first layer of a build that needs predictions: the
        prediction node loads torch and its model at start-up, and a build started before
        its endpoints are matched runs its first periods without predictions (fallbacks).
        The graph shows each side of a match before the other side completes it, hence the
        settle time after it."""
        if self._wait(self._prediction_path_known, PATH_WAIT_S, goal_handle):
            time.sleep(PATH_SETTLE_S)
        else:
            self.get_logger().warn('no rnn_prediction node on the control path: the build '
                                   'runs without predictions (the controller falls back)')

    def _call(self, client, request):
        """The service's answer, or None. While the node stops, every call shares the one
        deadline of the abort path (ABORT_DEADLINE_S) and waits for its answer within it."""
        by = self._abort_by
        if by is None:
            find_s = min(5.0, self.p['service_timeout'])
        else:
            find_s = max(0.0, by - time.monotonic())
        if not client.wait_for_service(timeout_sec=find_s):
            return None
        future = client.call_async(request)
        # while stopping, the answer is waited for up to the deadline, not cut short
        answer_s = self.p['service_timeout'] if by is None else max(0.0, by - time.monotonic())
        if not self._wait(future.done, answer_s, stoppable=by is None):
            client.remove_pending_request(future)
            return None
        return future.result()

    def _arc(self, on: bool):
        return self._call(self._arc_client, SetBool.Request(data=on))

    def _pause(self, on: bool) -> None:
        if self.p['pause_sim_during_finetune'] and self._pause_client.service_is_ready():
            self._call(self._pause_client, SetBool.Request(data=on))

    def _on_goal(self, goal):
        if self._stopping:
            self.get_logger().warn('build_part refused: %s' % self._stopping)
            return GoalResponse.REJECT
        if self._busy:
            self.get_logger().warn('build_part refused: a build is running')
            return GoalResponse.REJECT
        why = check_goal(goal, GOAL_RANGES, self.p)
        if why is not None:
            self.get_logger().warn('build_part refused: %s' % why)
            return GoalResponse.REJECT
        return GoalResponse.ACCEPT

    # --- the build ----------------------------------------------------------------------
    async def _execute(self, goal_handle):
        """Run the build in a worker thread and await it: the executor stays free.

        The build blocks (it waits on the clock, the torch and service answers) while
        one single-threaded executor keeps serving the data callbacks, the service
        answers and the action; a MultiThreadedExecutor costs about ten times as much
        CPU per message (measured on this graph), which a 250 Hz cell cannot spare.
        """
        self._busy = True
        done = Future()
        executor = self.executor

        def work():
            try:
                done.set_result(self._build(goal_handle))
            except BaseException as err:  # surfaces in the action server's task
                done.set_exception(err)
            finally:
                self._ended_at = time.monotonic()
                self._busy = False
                self._recording = False
                if executor is not None:
                    executor.wake()
        threading.Thread(target=work, name='build', daemon=True).start()
        return await done

    def _build(self, goal_handle):
        g = goal_handle.request
        p = self.p
        strategy = g.strategy or p['strategy']
        length = g.length or p['length']
        width = g.target_width or p['target_width']
        planner = LayerPlanner(length=length, width=width,
                               total_height=g.target_height or p['target_height'],
                               layer_height=g.layer_height or p['layer_height'])
        # n_layers 0 in the goal: until target_height, as the action defines it
        n_layers = min(planner.n_layers, g.n_layers or planner.n_layers)
        dwell = g.dwell if g.dwell >= 0.0 else p['dwell']
        build_id = g.build_id or 'build-' + uuid.uuid4().hex[:8]
        grid = np.arange(0.0, length + 0.5 * p['grid_step'], p['grid_step'])
        grid[-1] = length
        prev = PreviousLayer.substrate()
        offset = 0.0    # m, the layer reference's offset below the plan (reference_offset)
        result = BuildPart.Result()
        start_time = deadline = self._period_ceil(self.now() + 0.5)
        t_prev, t_first = math.nan, math.nan
        stats = []
        first = 0
        saved = self._load_state(build_id)
        if saved is not None:
            first = int(saved['layers_done'])
            prev = PreviousLayer(saved['previous_s'], saved['previous_height'])
            offset, why = saved_offset(saved)
            if why:
                self.get_logger().warn('build %s: %s' % (build_id, why))
            stats = [LayerStatistics(**x) for x in saved['stats']]
            self.get_logger().info('build %s: resuming after layer %d from %s'
                                   % (build_id, first - 1, self.p['state_file']))
        self.get_logger().info('build %s: %d layers, strategy %s' % (build_id, n_layers, strategy))
        self.ends = None
        if self.end_config.active:
            try:
                self.ends = EndLearner(self.end_config, length)
            except ValueError as err:
                return self._abort(goal_handle, result, stats, first, 'end program: %s' % err)
        if not self._wait(lambda: 'geometry_controller' in self._nodes_on(
                self._plan_pub.topic_name), 10.0, goal_handle):
            self.get_logger().warn('no geometry_controller listens to the layer plan yet')
        if strategy in MODEL_STRATEGIES:
            self._wait_prediction_path(goal_handle)
        for i in range(first, n_layers):
            direction = planner.direction(i)
            plan = LayerPlan()
            plan.header.stamp = self.get_clock().now().to_msg()
            plan.header.frame_id = PATH_FRAME
            plan.build_id, plan.strategy, plan.layer, plan.n_layers = build_id, strategy, i, n_layers
            plan.direction, plan.path_length, plan.target_width = direction, length, width
            plan.s = grid.tolist()
            prev_h = prev.at(grid) if not prev.empty else planner.target_height(i - 1, grid)
            plan.previous_height = [float(v) for v in prev_h]
            # on the plan's own grid, so that a reader of the plan finds the same offset
            on_grid = PreviousLayer(grid, prev_h) if not prev.empty else prev
            offset = reference_offset(planner, i, on_grid, p['layer_reference_gain'], offset)
            plan.target_height = (planner.target_height(i, grid) - offset).tolist()
            if strategy == 'program':
                sel = np.asarray(g.program_layer) == i
                plan.program_fraction = np.asarray(g.program_fraction)[sel].tolist()
                plan.program_torch_speed = np.asarray(g.program_torch_speed)[sel].tolist()
                plan.program_wire_feed_rate = np.asarray(g.program_wire_feed_rate)[sel].tolist()
            le = self.ends.for_layer(direction) if self.ends is not None else None
            if le is not None:
                plan.start_factor, plan.start_length = le.start_factor, le.start_length
                plan.crater_fill_time = le.crater_fill_time
                plan.crater_fill_feed_ratio = le.crater_fill_feed_ratio
            else:
                plan.start_factor, plan.start_length = 1.0, 0.0
            plan.start_time, plan.start_deadline = start_time, deadline
            plan.interpass_temperature = (self.interpass.temperature
                                          if self.interpass.active and i > first else 0.0)
            plan.active = True
            with self._lock:
                self._layer = i
                self._plan_length = length
                self._geometry, self._steps, self._applied, self._temps = [], {}, {}, []
                self._geometry_ns = -1
            self._end_stamp = None
            self._intruder = None
            self._recording = True
            self._interpass = []
            self._plan_pub.publish(plan)
            start = 0.0 if direction > 0 else length
            ready = self._wait(lambda: self.torch is not None and self.torch.layer == i
                               and abs(self.torch.s - start) < 1e-4 and not self.torch.moving,
                               p['service_timeout'], goal_handle)
            ready = ready and self._wait(lambda: self._may_start(plan)[0], p['layer_timeout'],
                                         goal_handle)
            t_ip, t_start = self._may_start(plan)[1], self.now()
            t_first = t_first if math.isfinite(t_first) else t_start
            if self._stopping:
                return self._abort(goal_handle, result, stats, i, self._stopping)
            if (why := self._layer_stop(NAME_WAIT_S)) is not None:
                return self._abort(goal_handle, result, stats, i, 'layer %d: %s' % (i, why))
            answer = self._arc(True) if ready else None
            if answer is None or not answer.success:
                why = ('torch did not reach the layer start' if not ready else
                       'power source did not answer' if answer is None else answer.message)
                return self._abort(goal_handle, result, stats, i, 'arc on refused: ' + why)
            t_on = self.now()
            # Printing: until the arc is off and the run-out has ended.
            done = self._wait(lambda: self._layer_stop() is not None or (
                self.arc is not None and not self.arc.arc_on
                and (self._cut_short() or (
                    self.torch is not None and self.torch.at_path_end
                    and not self.torch.moving)) and self.now() > t_on),
                p['layer_timeout'], goal_handle)
            self._arc(False)
            if self._stopping:
                return self._abort(goal_handle, result, stats, i, self._stopping)
            if (why := self._layer_stop(NAME_WAIT_S)) is not None:
                return self._abort(goal_handle, result, stats, i, 'layer %d: %s' % (i, why))
            if done and self._cut_short():
                return self._abort(goal_handle, result, stats, i,
                                   'layer %d: arc off before the path end (%s)'
                                   % (i, self.arc.reason))
            if goal_handle.is_cancel_requested:
                self._deactivate()
                goal_handle.canceled()
                return self._finish(result, stats, i, False, 'canceled')
            if not done:
                return self._abort(goal_handle, result, stats, i, 'layer %d timed out' % i)
            # The dwell counts from the end of the layer on the clock of the torch state
            # that reported it, not from when this node got round to it.
            t_off = self._end_stamp if self._end_stamp is not None else self.now()
            # Let the last measurements of the layer arrive (flush of the processor): the
            # geometry of the period that ends the run-out, or, when the scanner reports
            # nothing more (a dark or dead scanner), `last_geometry_wait` s of wall time.
            self._wait(lambda: self.now() >= t_off + min(1.0, dwell), p['layer_timeout'])
            self._wait(lambda: self._geometry_ns >= sec_to_ns(t_off) - 1000,
                       p['last_geometry_wait'])
            self._recording = False
            record, st = self._record(i, direction, length, strategy,
                                      (sec_to_ns(t_start), sec_to_ns(t_off)))
            record.build_id = build_id
            self._record_pub.publish(record)
            st.dwell, st.start_temperature = t_start - t_prev, t_ip
            stats.append(st)
            t_prev = result.build_time = t_off
            result.build_time -= t_first
            if self.ends is not None:
                self._learn_ends(i, direction, record, prev, le)
            prev = PreviousLayer(record.s, record.total_height)
            self._save_state(build_id, strategy, i + 1, n_layers, record, stats, offset)
            fb = BuildPart.Feedback()
            fb.layer, fb.n_layers, fb.stats, fb.state = i, n_layers, record.stats, 'dwell'
            goal_handle.publish_feedback(fb)
            if strategy == 'rnn_adaptive' and i + 1 < n_layers:
                self._fine_tune(i)
            start_time, deadline = window(t_off, dwell, self.interpass, self._period_ceil)
            if self._stopping:
                return self._abort(goal_handle, result, stats, i + 1, self._stopping)
            if goal_handle.is_cancel_requested:
                self._deactivate()
                goal_handle.canceled()
                return self._finish(result, stats, i + 1, False, 'canceled')
        self._deactivate()
        goal_handle.succeed()
        return self._finish(result, stats, n_layers, True, 'built %d layers' % n_layers)

    def _learn_ends(self, layer: int, direction: int, record: LayerRecord, prev, le) -> None:
        """The end programs learn from the layer just recorded (core.ends); `prev.at`
        gives 0 on the substrate and NaN after a layer without any reading. The crater
        fill's feed is taken as its ratio of the layer's last commanded v_W."""
        s = np.asarray(record.s, dtype=float)
        v_w = np.asarray(record.wire_feed_rate, dtype=float)
        feed = le.crater_fill_feed_ratio * float(v_w[-1]) if le and v_w.size else None
        text = learn_end_programs(self.ends, layer, direction, s, prev.at(s),
                                  record.total_height, record.width, crater_feed=feed)
        if text:
            self.get_logger().info('layer %d: %s' % (layer, text))

    def _load_state(self, build_id: str):
        """The persisted state of an unfinished build with this id, or None."""
        state, why = load_state(self.p['state_file'], build_id)
        if why:
            self.get_logger().warn(why)
        return state

    def _save_state(self, build_id, strategy, layers_done, n_layers, record, stats,
                    offset) -> None:
        if self.p['state_file']:
            save_state(self.p['state_file'], {
                'build_id': build_id, 'strategy': strategy, 'layers_done': layers_done,
                'n_layers': n_layers, 'model_version': record.model_version,
                'previous_s': list(record.s), 'previous_height': list(record.total_height),
                'stats': [x.as_dict() for x in stats], 'reference_offset': float(offset)})

    def _period_ceil(self, t: float) -> float:
        """The first control-period boundary at or after t (s)."""
        period = 1.0 / self.p['control_rate']
        return math.ceil(t / period - 1e-9) * period

    def _fine_tune(self, layer: int) -> None:
        self._pause(True)
        try:
            req = FineTune.Request(layer=layer, n_layers=self.p['finetune_layers'],
                                   activate=True)
            res = self._call(self._tune_client, req)
            if res is None:
                self.get_logger().warn('fine_tune did not answer; keeping the active model')
            elif res.accepted:
                self._wait(lambda: self.active_model is not None
                           and self.active_model.version == res.version,
                           self.p['service_timeout'])
            else:
                self.get_logger().info('fine-tuning after layer %d rejected: %s'
                                       % (layer, res.message))
        finally:
            self._pause(False)

    def _record(self, layer, direction, length, strategy, window):
        """LayerRecord and statistics of the layer; `window` (ns, ns): its start time and
        its end (torch at the path end), the stamps of the temperature samples it takes."""
        with self._lock:
            geoms = sorted((g for g in self._geometry if g.valid), key=lambda g: g.s)
            steps = [self._steps[k] for k in sorted(self._steps)]
            applied = dict(self._applied)
            temps = [v for stamp, v in self._temps if window[0] <= stamp <= window[1]]
        end = length if direction > 0 else 0.0
        s_end = np.array([st.s for st in steps[1:]] + [end]) if steps else np.empty(0)
        gs = np.array([g.s for g in geoms])
        rec = LayerRecord()
        rec.header.stamp = self.get_clock().now().to_msg()
        rec.header.frame_id = PATH_FRAME
        rec.strategy = strategy
        rec.model_version = steps[-1].model_version if steps else 0
        rec.s = s_end.tolist()
        rec.torch_speed = [st.input[0] for st in steps]
        rec.wire_feed_rate = [applied.get(st.period, st.input[1]) for st in steps]

        def at(values):
            if gs.size < 2:
                return [float('nan')] * len(s_end)
            v = np.interp(s_end, gs, np.array(values))
            v[(s_end < gs[0]) | (s_end > gs[-1])] = np.nan
            return v.tolist()
        rec.layer_height = at([g.layer_height for g in geoms])
        rec.width = at([g.width for g in geoms])
        rec.total_height = at([g.total_height for g in geoms])
        rec.predicted_layer_height = [st.predicted[0] for st in steps]
        rec.predicted_width = [st.predicted[1] for st in steps]
        rec.target_layer_height = [st.target[0] for st in steps]
        rec.target_width = [st.target[1] for st in steps]
        rec.temperature = temps
        st = layer_statistics(
            layer, direction, length, gs, [g.total_height for g in geoms],
            [g.width for g in geoms], rec.layer_height, rec.predicted_layer_height,
            rec.predicted_width, temps, sum(1 for x in steps if x.fallback_reason),
            self.p['edge_exclusion'], period_width=rec.width)
        rec.stats = to_msg(st)
        return rec, st

    def _deactivate(self) -> None:
        self._arc(False)
        plan = LayerPlan(active=False)
        plan.header.stamp = self.get_clock().now().to_msg()
        plan.header.frame_id = PATH_FRAME
        self._plan_pub.publish(plan)

    def _abort(self, goal_handle, result, stats, layers, message):
        self.get_logger().error(message)
        self._deactivate()
        goal_handle.abort()
        return self._finish(result, stats, layers, False, message)

    def _finish(self, result, stats, layers, success, message):
        result.success, result.message, result.layers_done = success, message, layers
        result.layers = [to_msg(s) for s in stats]
        summary = build_summary(stats)
        result.mean_height_sd = summary['mean_height_sd']
        result.mean_width_sd = summary['mean_width_sd']
        result.mean_height_sd_ex = summary['mean_height_sd_ex']
        result.mean_width_sd_ex = summary['mean_width_sd_ex']
        return result


def to_msg(st) -> LayerStats:
    m = LayerStats()
    for key, value in st.as_dict().items():
        setattr(m, key, value)
    return m


def main(args=None):
    raise SystemExit(run_node(BuildSequencer, args))


if __name__ == '__main__':
    main()

"""The simulated WAAM cell: process plant, sim clock and the simulated hardware nodes.

One process holds the physics (the plant chosen by the `plant` parameter) and drives, in
lockstep, the simulated hardware nodes that a real cell replaces by its drivers:
`robot_streaming`, `wire_feed_driver`, `power_source` and the `line_scanner`. They are
separate nodes with their own parameters and topics; they share this process only so that
the simulator can step them deterministically.

Time: the simulator publishes `/clock` at the end of every control period (the nodes'
timers and stale checks work at that resolution; the 250 Hz streams carry their own finer
stamps). In every control period k (t_k = k * period) while
the arc burns it first publishes the period boundary (`wire_feed_state`, the applied input
of period k-1), then waits for the `process_command` stamped t_k (lockstep), or for
`lockstep_timeout` seconds of wall time, which it reports and counts, holding the last
command. It then simulates the period at the robot feedback rate, streaming torch states,
joint states and laser lines. Between layers it runs free, at `real_time_factor` (0: as
fast as it can), and it stops the clock while `pause_simulation` holds it (used by the
sequencer while it fine-tunes, so sim builds stay deterministic). For the first
`hold_after_layer` seconds after a layer the clock keeps the control period; for the rest
of the dwell it steps by `idle_clock_step` (never past the next layer start), since every
node on sim time handles every /clock message and nothing runs between layers. With no
build running (no active layer plan) the clock runs at real time, one `idle_clock_step`
per second of wall time: an idle graph does not spin.

With `external_power_source` the power source and the wire feeder are a real driver's
(`fronius_power_source` with `lockstep`, on a Fronius TPS/i or `fronius_fake`): the
simulator hosts neither, takes the arc from `arc_state` and publishes no boundary; the
driver publishes them, and the one stamped t_k + T, which carries the feed the power source
gave while the command stamped t_k was in force, is the feed of the plant in period k: in
lockstep period k waits for that command and that boundary. The robot program still ends
the deposit where the run-out begins and asks the driver for arc off.
"""
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Temperature
from std_srvs.srv import SetBool
from waam_common import qos
from waam_common.endpoints import publisher_names
from waam_common.node_main import run_node
from waam_common.params import declare_all, Param, ParameterError
from waam_common.stamps import sec_to_ns, to_ns, to_stamp
from waam_interfaces.msg import (ArcState, BeadGeometry, LayerPlan, ProcessCommand,
                                 WireFeedState)
from waam_scanner.line_scanner import LineScanner

from waam_sim_hw.core import protocol
from waam_sim_hw.core.build import INTERPASS_STEP_S
from waam_sim_hw.core.plans import crater_fill_problem, interpass_problem, plan_problem
from waam_sim_hw.core.watchdog import CommandWatchdog
from waam_sim_hw.power_source import PowerSource
from waam_sim_hw.robot_streaming import RobotStreaming
from waam_sim_hw.wire_feed_driver import WireFeedDriver

#: s (wall), period of the simulation loop while a build runs and while none does
FAST_LOOP_S = 0.001
IDLE_LOOP_S = 0.5

PARAMS = [
    Param('plant', 'waam_sim_hw.core.plant:ThinWallPlant',
          'module:Class of the process plant (see docs/ARCHITECTURE.md, "Plant protocol")'),
    Param('material_preset', '', 'YAML material preset of the plant ("": the default)'),
    Param('seed', 0, 'seed of the process noise of the plant', 0, 2**31 - 1),
    Param('control_rate', 10.0, 'Hz, control periods per second', 1.0, 100.0),
    Param('feedback_rate', 250.0, 'Hz, robot feedback and laser lines per second',
          10.0, 1000.0),
    Param('real_time_factor', 0.0, 'sim seconds per wall second between layers (0: free)',
          0.0, 1e6),
    Param('lockstep', True, 'advance a control period only once its command arrived'),
    Param('lockstep_timeout', 2.0, 's (wall), how long to wait for a command', 0.001, 60.0),
    Param('command_watchdog', 5, 'control periods in a row with the arc on and no '
          'process_command before the power source turns the arc off and the robot stops',
          1, 10000),
    Param('wait_for_processing', True, 'in lockstep, also wait until the bead geometry of '
          'period k-2 is out before simulating period k (no laser line is dropped)'),
    Param('hold_after_layer', 2.0, 's (sim) the clock may run after a layer ends before the '
          'next layer plan arrives; it then waits for the plan, so the inter-layer time is '
          "the sequencer's dwell, however long the sequencer takes", 0.2, 60.0),
    Param('temperature_rate', 10.0, 'Hz, rate of the temperature proxy', 0.1, 250.0),
    Param('idle_report_rate', 1.0, 'Hz, torch, feed and arc reports between layers',
          0.1, 100.0),
    Param('idle_clock_step', 1.0, 's (sim), step of /clock while no layer runs and none has '
          'just ended (the dwell up to the next layer start; the plant cools in one call); '
          'the control period or less: /clock keeps the control rate throughout', 0.001, 60.0),
    Param('idle_clock_rate', 200.0, 'Hz (wall), most /clock messages per second while no '
          'layer runs (every node on sim time handles each one; unthrottled, a free-running '
          'clock floods them)', 1.0, 10000.0),
    Param('external_power_source', False, 'the power source and the wire feed are a real '
          "driver's (arc_state, wire_feed_state: fronius_power_source with lockstep): the "
          'feed of period k is that of its boundary stamped t_k + T'),
]


def load_plant(spec: str, preset: str):
    """`core.protocol.load_plant`, a failure stopping the node naming the parameter."""
    try:
        return protocol.load_plant(spec, preset)
    except (ValueError, OSError) as err:
        raise ParameterError("parameter 'plant' / 'material_preset': %s" % err)


class CellSim(Node):
    """Steps the plant and the simulated hardware nodes, publishes /clock."""

    def __init__(self, **kwargs):
        super().__init__('cell_sim', **kwargs)
        p = declare_all(self, PARAMS)
        self.plant = load_plant(p['plant'], p['material_preset'])
        self.seed = p['seed']
        self.plant.reset(self.seed)
        self.period_ns = int(round(1e9 / p['control_rate']))
        self.substeps = max(1, int(round(p['feedback_rate'] / p['control_rate'])))
        self.dt = self.period_ns * 1e-9 / self.substeps
        self.rtf = p['real_time_factor']
        self.lockstep = p['lockstep']
        self.timeout = p['lockstep_timeout']
        self.hold_after_ns = sec_to_ns(p['hold_after_layer'])
        self.wait_processing = p['wait_for_processing']
        self._geometry_ns = -1          # newest bead geometry stamp seen
        self._scanned = set()           # periods of this layer whose lines were published
        self.processing_timeouts = 0
        self.temp_every = max(1, int(round(p['control_rate'] / p['temperature_rate'])))
        self.idle_report_every = max(1, int(round(p['control_rate'] / p['idle_report_rate'])))
        self.idle_step_periods = max(1, int(round(p['idle_clock_step'] * p['control_rate'])))
        self.idle_wall_period = 1.0 / p['idle_clock_rate']
        self._idle_wall = 0.0
        self._last_idle_report = None

        ctx = {'context': self.context}  # the hosted nodes share this node's context
        self.robot = RobotStreaming(driven=True, **ctx)
        self.external = p['external_power_source']
        self.scanner = LineScanner(driven=True, **ctx)
        if self.external:
            self.feeder = ExternalFeeder(self)
            self.power = ExternalPowerSource(self)
            self.children = [self.robot, self.scanner]
        else:
            self.feeder = WireFeedDriver(driven=True, **ctx)
            self.power = PowerSource(driven=True, torch_state_source=self._torch_for_power,
                                     **ctx)
            self.children = [self.robot, self.feeder, self.power, self.scanner]

        self.k = 0                      # global control period index, t_k = k * period
        self.layer_period = 0           # period index within the layer
        self.build_id = None
        self.layer_in_progress = False  # between arc on and the end of the run-out
        self.paused = False
        self.missed_commands = 0
        self.refused_plans = 0
        self.foreign_commanders = 0
        # the hardware nodes it drives run no watchdog of their own: this one counts periods
        self.watchdog = CommandWatchdog(p['command_watchdog'], self.period_ns)
        self._commands = {}
        self._last_command = None
        self._boundary_done = False
        self._wait_since = None
        self._wall0 = time.monotonic()
        self._arc = False
        self._hold_ns = None            # do not pass this time before arc on (layer start)
        self._build_active = False      # a layer plan of a running build is out
        self._post_layer = False        # the hold is the end-of-layer one (fine steps)
        self._interpass = None          # (T_ip degC, deadline ns, start s, direction)
        self._interpass_read_ns = None  # clock time of the last interpass reading
        self._interpass_hot = False
        self._clock_msg = None
        self._clock_wall = 0.0

        self._clock_pub = self.create_publisher(ClockMsg, '/clock', qos.CLOCK)
        self._temp_pub = self.create_publisher(Temperature, 'temperature_proxy',
                                               qos.CONTROL_RECORD)
        self._diag_pub = self.create_publisher(DiagnosticArray, 'diagnostics', qos.CONTROL)
        self._interpass_pub = self.create_publisher(Temperature, 'interpass_temperature',
                                                    qos.CONTROL)
        self.create_subscription(ProcessCommand, 'process_command', self._on_command,
                                 qos.CONTROL)
        self.create_subscription(LayerPlan, 'layer_plan', self._on_plan, qos.LATCHED)
        self.create_subscription(BeadGeometry, 'bead_geometry', self._on_geometry, qos.CONTROL)
        self.create_service(SetBool, 'pause_simulation', self._on_pause)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._loop = self.create_timer(FAST_LOOP_S, self._run, clock=self._steady)

    # --- inputs -------------------------------------------------------------------------
    def _on_command(self, msg: ProcessCommand) -> None:
        self._commands[to_ns(msg.header.stamp)] = msg
        if len(self._commands) > 100:  # commands nobody will ask for (stale stamps)
            for key in sorted(self._commands)[:50]:
                del self._commands[key]
        if self._wait_since is not None and to_ns(msg.header.stamp) == self.k * self.period_ns:
            self._run()

    def _on_geometry(self, msg: BeadGeometry) -> None:
        self._geometry_ns = max(self._geometry_ns, to_ns(msg.header.stamp))
        if self._wait_since is not None and self._processing_done():
            self._run()

    def _processing_done(self) -> bool:
        """True when the geometry of period k-2 is out (or none is expected)."""
        if not (self.lockstep and self.wait_processing) or (self.k - 2) not in self._scanned:
            return True
        return self._geometry_ns >= (self.k - 1) * self.period_ns

    def _plan_problem(self, msg: LayerPlan) -> str:
        """Why a layer plan is not taken (a sentence), or '' (a plan is untrusted: a
        replayed or hand-made one must neither crash the cell nor take over a build)."""
        if not msg.active:
            if self._foreign_build(msg):
                return 'an end of build %r while build %r runs' % (msg.build_id[:64],
                                                                   self.build_id)
            return ''
        why = (plan_problem(msg.active, msg.start_time, msg.path_length, msg.direction)
               or interpass_problem(msg.interpass_temperature, msg.start_time,
                                    msg.start_deadline)
               or crater_fill_problem(msg.crater_fill_time, msg.crater_fill_feed_ratio))
        if why:
            return why
        if self._foreign_build(msg):
            return ('a plan of build %r while build %r runs (a replay or a second '
                    'sequencer?)' % (msg.build_id[:64], self.build_id))
        return ''

    def _foreign_build(self, msg: LayerPlan) -> bool:
        """A plan of another build while this one runs: during a layer always, between
        layers while the running build's sequencer is still there (more than one node
        publishes plans). A sequencer restarted after a crash is the only publisher left,
        and its new build is taken."""
        if not self._build_active or msg.build_id == self.build_id:
            return False
        if self.layer_in_progress or self.power.arc_on:
            return True
        return self.count_publishers('layer_plan') > 1

    def _on_plan(self, msg: LayerPlan) -> None:
        why = self._plan_problem(msg)
        if why:
            self.refused_plans += 1
            self.get_logger().warn('layer plan refused: %s' % why)
            self._report(DiagnosticStatus.WARN, 'layer plan refused: %s' % why)
            return
        self._build_active = bool(msg.active)
        if msg.active and (msg.build_id != self.build_id):
            self.build_id = msg.build_id
            if msg.layer == 0:
                self.plant.reset(self.seed)
        self.robot.on_plan(msg)
        # Report the new torch position at once: the sequencer waits for it, and the clock
        # may stand still (layer start) until the arc goes on.
        self.robot.publish_state(to_stamp(self.k * self.period_ns * 1e-9), force=True,
                                 joints=False)  # the period's joint state is out already
        if msg.active:
            self.plant.start_layer(msg.layer, 1 if msg.direction >= 0 else -1)
            start = sec_to_ns(msg.start_time)
            self._hold_ns = start if start > self.k * self.period_ns else None
            self._interpass = None if msg.interpass_temperature <= 0.0 else (
                msg.interpass_temperature, sec_to_ns(msg.start_deadline),
                0.0 if msg.direction >= 0 else msg.path_length, 1 if msg.direction >= 0 else -1)
            self._interpass_read_ns = None
            if self._interpass is not None:     # a wait always reads, even one due already
                self._hold_ns = max(start, self.k * self.period_ns)
        else:
            self._hold_ns = None
            self._interpass = None
        self._post_layer = False

    def _on_pause(self, request, response):
        self.paused = bool(request.data)
        response.success, response.message = True, 'paused' if self.paused else 'running'
        return response

    def _torch_for_power(self):
        r = self.robot.robot
        return (self.robot.s, r.direction, r.params.length, self.layer_in_progress)

    # --- the loop -----------------------------------------------------------------------
    def _run(self) -> None:
        # Poll fast while a build runs, slowly without one (an idle graph idles).
        period = int((FAST_LOOP_S if self._build_active or self.power.arc_on
                      or self.layer_in_progress else IDLE_LOOP_S) * 1e9)
        if self._loop.timer_period_ns != period:
            self._loop.timer_period_ns = period
        wall_end = time.monotonic() + 0.02  # stay responsive to callbacks
        if self.paused:
            self._refresh_clock()
        while not self.paused and time.monotonic() < wall_end:
            if self.rtf > 0.0 and not self.power.arc_on:
                if self.k * self.period_ns * 1e-9 > self.rtf * (time.monotonic() - self._wall0):
                    return
            idle = not (self.power.arc_on or self.layer_in_progress)
            # No build: the clock runs at real time (one idle step per its length of wall
            # time), so an idle graph idles; within a build it runs as fast as it may.
            wait = (self.idle_wall_period if self._build_active
                    else self.idle_step_periods * self.period_ns * 1e-9)
            if idle and time.monotonic() - self._idle_wall < wait:
                return
            if self._hold_ns is not None and not self.power.arc_on:
                if self.k * self.period_ns >= self._hold_ns:
                    if self._interpass_wait():
                        continue  # the layer waits a step more for its start point to cool
                    self._refresh_clock()
                    return  # the layer is due to start: the clock waits for arc on
            elif self._hold_ns is not None:
                self._hold_ns = None
            if not self._boundary_done:
                self._begin_period()
                if self.power.arc_on:
                    self._check_commanders()
            if self.layer_in_progress and not self._processing_done():
                if time.monotonic() - self._wait_since < self.timeout:
                    self._refresh_clock()
                    return
                self.processing_timeouts += 1
                self._scanned.clear()
                self._report(DiagnosticStatus.WARN, 'bead geometry of period %d not out within '
                             '%.3f s: going on' % (self.k - 2, self.timeout))
            if self.power.arc_on and self.lockstep:
                cmd = self._commands.get(self.k * self.period_ns)
                if (cmd is not None and self.external
                        and not self.feeder.has(self.feeder.due_ns())
                        and time.monotonic() - self._wait_since < self.timeout):
                    self._refresh_clock()
                    return  # the driver's boundary closing this period is not in yet
                if cmd is None:
                    if time.monotonic() - self._wait_since < self.timeout:
                        self._refresh_clock()
                        return
                    self.missed_commands += 1
                    self._report(DiagnosticStatus.WARN, 'no command for period %d of layer %d '
                                 'within %.3f s: holding the last one'
                                 % (self.layer_period, self.robot.layer, self.timeout))
                    self._missed()
                else:
                    del self._commands[self.k * self.period_ns]
                    self._apply(cmd)
                    self.watchdog.commanded()
            elif self.power.arc_on:
                cmd = self._commands.pop(max(self._commands), None) if self._commands else None
                if cmd is not None:
                    self._apply(cmd)
                    self.watchdog.commanded()
                else:
                    self._missed()
            self._simulate_period()
            self._boundary_done = False
            self._wait_since = None
            if idle:
                self._idle_wall = time.monotonic()

    def _begin_period(self) -> None:
        stamp = to_stamp(self.k * self.period_ns * 1e-9)
        arc = self.power.arc_on
        if arc and not self._arc:
            self.layer_period = 0
            self.layer_in_progress = True
            self._scanned.clear()
            self.feeder.layer = self.robot.layer
        self._arc = arc
        if arc or self.layer_in_progress or self._idle_report_due():
            self.feeder.publish_boundary(stamp, arc, self.layer_period)
            self.power.publish_state(stamp)
        self._boundary_done = True
        self._wait_since = time.monotonic()

    def _missed(self) -> None:
        """One more period with the arc on and no command: the watchdog may trip."""
        why = self.watchdog.missed_period()
        if why and self.power.arc_on:
            self._stop_arc(why)

    def _stop_arc(self, why: str) -> None:
        self.power.arc_off(why)
        self.plant.end_layer()
        self.robot.robot.set_speed(0.0)
        self.feeder.on_command(ProcessCommand(arc_on=False, layer=self.robot.layer))
        self._report(DiagnosticStatus.ERROR, why + ': arc off, torch stopped')

    def _check_commanders(self) -> None:
        """One commander: with the arc on, a second node publishing on process_command
        (a stray controller, a replay, an intruder) stops the layer with the reason; the
        sequencer aborts the build with it."""
        if self.count_publishers('process_command') <= 1:
            return
        self.foreign_commanders += 1
        names = publisher_names(self, 'process_command')    # no wait: the arc goes off
        self._stop_arc('more than one publisher on process_command (%s)' % ', '.join(names))

    def _apply(self, cmd: ProcessCommand) -> None:
        self._last_command = cmd
        self.robot.on_command(cmd)
        self.feeder.on_command(cmd)

    def _simulate_period(self) -> None:
        t0 = self.k * self.period_ns * 1e-9
        arc = self.power.arc_on
        robot = self.robot.robot
        if arc or self.layer_in_progress:
            v_w = self.feeder.feed_for_period(arc)
            direction = robot.direction
            for j in range(1, self.substeps + 1):
                stamp = to_stamp(t0 + j * self.dt)
                if self.power.arc_on:
                    # the plant takes the torch where the sub-step starts (and lays what
                    # the torch travelled beyond it in the next one)
                    s0, v0 = robot.s, robot.speed
                    self.robot.advance(self.dt)
                    self.plant.step(self.dt, s0, v0, v_w, True)
                    if self.robot.in_runout:
                        # The robot program ends the arc at the path end.
                        self.power.arc_off('path end')
                        self.plant.end_layer()
                        v_w = 0.0
                else:
                    self.robot.advance(self.dt)
                    self.plant.idle(self.dt)
                    if not self.robot.in_runout and self.layer_in_progress:
                        self.layer_in_progress = False
                        # Wait for the next plan: the dwell is counted from here.
                        self._hold_ns = self.period_ns * (
                            (self.k + 1) + -(-self.hold_after_ns // self.period_ns))
                        self._post_layer = True
                if j == self.substeps:
                    self._publish_clock(stamp)
                self.robot.publish_state(stamp, force=j == self.substeps)
                if self.layer_in_progress:
                    self.scanner.publish_line(stamp, self.robot.layer, direction, self.robot.s,
                                              self.plant.surface)
                    self._scanned.add(self.k)
            if arc and self.layer_period % self.temp_every == 0:
                self._publish_temperature(stamp, robot.s, direction)
            self.layer_period += 1
        else:
            n = self._idle_periods()
            self.feeder.feed_for_period(False)
            self.plant.idle(n * self.period_ns * 1e-9)
            stamp = to_stamp(t0 + n * self.period_ns * 1e-9)
            self._publish_clock(stamp)
            if self._idle_report_due():
                self._last_idle_report = self.k
                self.robot.publish_state(stamp, force=True)
            self.k += n
            return
        self.k += 1

    def _interpass_wait(self) -> bool:
        """At the held start of a layer under the interpass wait: publish the reading at its
        start point once per step; True when the start moves a step on (the reading is above
        T_ip, or not a number, and the deadline is not reached)."""
        if self._interpass is None:
            return False
        t_ip, deadline_ns, s_start, direction = self._interpass
        now_ns = self.k * self.period_ns
        if self._interpass_read_ns != now_ns:
            self._interpass_read_ns = now_ns
            m = Temperature()
            m.header.stamp = to_stamp(now_ns * 1e-9)
            m.header.frame_id = 'thermal_camera'
            m.temperature = float(self.plant.temperature_proxy(s_start, direction))
            self._interpass_pub.publish(m)
            self._interpass_hot = not m.temperature <= t_ip
        if self._interpass_hot and now_ns < deadline_ns:
            self._hold_ns = min(now_ns + sec_to_ns(INTERPASS_STEP_S), deadline_ns)
            return True
        return False

    def _idle_periods(self) -> int:
        """Control periods the next idle step spans: one right after a layer (the last
        measurements and the flush of the processor still run on the control period),
        else up to `idle_clock_step`, never past the held layer start."""
        if self._post_layer or self.rtf > 0.0:
            return 1
        n = self.idle_step_periods
        if self._hold_ns is not None:
            n = min(n, max(1, (self._hold_ns - self.k * self.period_ns) // self.period_ns))
        return n

    def _idle_report_due(self) -> bool:
        return (self._last_idle_report is None
                or self.k - self._last_idle_report >= self.idle_report_every)

    # --- outputs ------------------------------------------------------------------------
    def _publish_clock(self, stamp) -> None:
        m = ClockMsg()
        m.clock = stamp
        self._clock_pub.publish(m)
        self._clock_msg = m
        self._clock_wall = time.monotonic()

    def _refresh_clock(self) -> None:
        """While the clock stands, repeat it now and then: /clock is best effort."""
        if self._clock_msg is not None and time.monotonic() - self._clock_wall > 0.05:
            self._clock_pub.publish(self._clock_msg)
            self._clock_wall = time.monotonic()

    def _publish_temperature(self, stamp, s, direction) -> None:
        m = Temperature()
        m.header.stamp = stamp
        m.header.frame_id = 'thermal_camera'
        m.temperature = float(self.plant.temperature_proxy(s, direction))
        m.variance = 0.0
        self._temp_pub.publish(m)

    def _report(self, level, message: str) -> None:
        self.get_logger().warn(message)
        d = DiagnosticArray()
        d.header.stamp = to_stamp(self.k * self.period_ns * 1e-9)
        st = DiagnosticStatus(level=level, name='cell_sim', message=message,
                              hardware_id='simulated_cell')
        st.values = [KeyValue(key='missed_commands', value=str(self.missed_commands))]
        d.status = [st]
        self._diag_pub.publish(d)


class ExternalPowerSource:
    """The arc of a real driver (`arc_state`) as the hosted power source's interface: the
    robot program's arc off (the path end, the watchdog) ends the deposit here at once and
    asks the driver for arc off (`arc_enable`), as the robot program does."""

    def __init__(self, sim: CellSim):
        self._driver_on = False
        self._ended = False
        sim.create_subscription(ArcState, 'arc_state', self._on_arc, qos.LATCHED)
        self._client = sim.create_client(SetBool, 'arc_enable')

    def _on_arc(self, msg: ArcState) -> None:
        self._driver_on = bool(msg.arc_on)
        if not msg.arc_on:
            self._ended = False

    @property
    def arc_on(self) -> bool:
        return self._driver_on and not self._ended

    def arc_off(self, reason: str) -> None:
        if self._driver_on and not self._ended:
            self._ended = True
            self._client.call_async(SetBool.Request(data=False))

    def publish_state(self, stamp=None) -> None:
        pass  # the driver publishes arc_state


class ExternalFeeder:
    """The wire feed of a real driver: the plant's feed in period k is the applied feed of
    the driver's boundary stamped t_k + T; missing, the last one."""

    def __init__(self, sim: CellSim):
        self._sim = sim
        self._feeds = {}
        self._last = 0.0
        self.layer = 0
        self.missing = 0
        sim.create_subscription(WireFeedState, 'wire_feed_state', self._on_feed,
                                qos.CONTROL_RECORD)

    def _on_feed(self, msg: WireFeedState) -> None:
        self._feeds[to_ns(msg.header.stamp)] = msg.applied
        if len(self._feeds) > 100:
            for key in sorted(self._feeds)[:50]:
                del self._feeds[key]
        sim = self._sim
        if sim._wait_since is not None and to_ns(msg.header.stamp) == self.due_ns():
            sim._run()

    def due_ns(self) -> int:
        return (self._sim.k + 1) * self._sim.period_ns

    def has(self, stamp_ns: int) -> bool:
        return stamp_ns in self._feeds

    def on_command(self, cmd) -> None:
        pass  # the driver takes process_command itself

    def feed_for_period(self, arc_on: bool) -> float:
        if not arc_on:
            return 0.0
        feed = self._feeds.pop(self.due_ns(), None)
        if feed is None:
            self.missing += 1
            self._sim._report(DiagnosticStatus.WARN, 'no wire_feed_state stamped %.1f s '
                              'within %.3f s: holding the last feed'
                              % (self.due_ns() * 1e-9, self._sim.timeout))
            feed = self._last
        self._last = feed
        return feed

    def publish_boundary(self, stamp, arc_on: bool, period: int) -> None:
        pass  # the driver publishes the boundaries


def main(args=None):
    # the simulator and the hardware nodes it hosts (self.children), in one executor
    raise SystemExit(run_node(CellSim, args))


if __name__ == '__main__':
    main()

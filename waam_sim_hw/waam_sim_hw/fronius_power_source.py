"""Power-source driver for a Fronius TPS/i over Modbus TCP (robot interface RI FB Inside/i):
the real-cell replacement of the simulated `power_source` and `wire_feed_driver` together.

It offers the graph exactly what those two do: the service `arc_enable` (std_srvs/SetBool),
`arc_state` (latched, on change and at `state_rate`), `wire_feed_state` at the control-
period boundaries (`control_rate`; the feed applied is the power source's measured wire
feed, averaged over the period), `diagnostics`, and it takes `process_command` (the wire
feed setpoint) and `torch_state` (the arc-on interlock at the layer start, arc off at the
path end).

The process image and its SI conversions are in `core.fronius` (check the register map
against the unit before use), the exchange thread in `core.fronius_link` (it writes the
input image and reads the output image every `poll_period`; the executor never waits on
the network).

- arc on: refused at once without a connection, with a power-source error, a stale image,
  the power source not ready or the torch away from the layer start; otherwise Welding
  Start (with Robot ready) goes out and the answer waits until Arc stable (success) or
  `arc_timeout` (refused: Welding Start cleared, `arc_state` says why).
- every setpoint is checked before it is written: a wire feed that is not finite or lies
  outside [`min_rate`, `max_rate`] is refused (the last good one stays, `clipped` in
  `wire_feed_state`, the first refusal of a layer on `diagnostics`), never sent.
- faults (the connection lost, no answer within `response_timeout`, a Modbus exception
  reply, a non-zero error number, the arc lost, a heartbeat that stands still): the arc is
  off (Welding Start cleared where the connection still carries it), `arc_state` has
  `arc_on: false`, `fault: true` while the fault blocks arc on, and the reason; an ERROR
  on `diagnostics`. The link connects again with a back-off; nothing commanded before a
  loss is written after it, and no command is applied while disconnected.
- the command watchdog (as the simulated drivers): with the arc on, after
  `command_watchdog` control periods without a `process_command`, arc off (reason
  `watchdog: ...`) and the wire setpoint to 0 until the next command.

Timeouts of the power source (arc, heartbeat) count wall time; the watchdog counts the
node clock.

With `lockstep` (the simulated cell with the real driver: cell_sim's
`external_power_source`, `waam build --power-source fronius`) the boundaries follow the
commands instead of a timer: at arc on the boundary of period 0, stamped at the node clock
(sim time, on the control-period grid); for the command stamped t_k the boundary stamped
t_k + T, published once the command has been in force `lockstep_window` seconds of wall
time, its applied feed the mean of the actual feeds read over that window (the power
source's feeder runs on wall time: one window is one control period of its feed). Between
layers the timer publishes boundaries with the arc off, period 0.
"""
import math
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.callback_groups import ReentrantCallbackGroup
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.task import Future
from rclpy.time import Time
from std_srvs.srv import SetBool
from waam_common import qos
from waam_common.frames import PATH_FRAME
from waam_common.node_main import run_node
from waam_common.params import declare_all, Param, ParameterError
from waam_common.stamps import to_ns
from waam_interfaces.msg import ArcState, ProcessCommand, TorchState, WireFeedState

from waam_sim_hw.core.fronius import (check_setpoint, INPUT, parse_overrides, RangeError,
                                      RegisterMap)
from waam_sim_hw.core.fronius_link import LinkConfig, ModbusLink, quiet_pymodbus
from waam_sim_hw.core.watchdog import CommandWatchdog

NODE_NAME = 'fronius_power_source'

PARAMS = [
    Param('host', '127.0.0.1', 'IP address or host name of the power source (Modbus TCP '
          'bus module of the robot interface)'),
    Param('port', 502, 'TCP port of the Modbus server (502 on the unit; fronius_fake: 1502)',
          1, 65535),
    Param('unit_id', 1, 'Modbus unit id', 0, 255),
    Param('poll_period', 0.02, 's, one exchange (write the input image, read the output '
          'image) per period', 0.002, 1.0),
    Param('connect_timeout', 0.5, 's, longest wait for a TCP connection', 0.01, 10.0),
    Param('response_timeout', 0.2, 's, a request not answered within this is a stale link '
          '(fault)', 0.005, 5.0),
    Param('reconnect_min', 0.5, 's, first wait before connecting again after a fault '
          '(doubles per failed attempt)', 0.01, 60.0),
    Param('reconnect_max', 5.0, 's, longest wait between connection attempts', 0.01, 600.0),
    Param('input_start', 0, 'Modbus address of the first word of the input image (robot -> '
          'power source)', 0, 65535),
    Param('output_start', 0, 'Modbus address of the first word of the output image (power '
          'source -> robot)', 0, 65535),
    Param('register_overrides', '', "rows of the register map that differ from "
          "core/fronius.py: 'name=word;name=word.bit' (offsets in the image)"),
    Param('working_mode', 8, 'Working mode written with Robot ready (value table of the '
          'operating instructions)', 0, 31),
    Param('min_rate', 0.0212, 'm/s, slowest wire feed setpoint sent (slower is refused)',
          0.0, 5.0),
    Param('max_rate', 0.1058, 'm/s, fastest wire feed setpoint sent (faster is refused)',
          0.001, 5.0),
    Param('arc_timeout', 1.0, 's, Welding Start without Arc stable for this long: arc on '
          'refused', 0.01, 10.0),
    Param('arc_loss_timeout', 0.1, 's, Arc stable low for this long while the arc is on: '
          'arc lost (fault)', 0.0, 5.0),
    Param('heartbeat_timeout', 0.0, 's, Heartbeat Powersource unchanged for this long: '
          'stale process image (fault; 0: not checked)', 0.0, 60.0),
    Param('torch_interlock', True, 'arc on only with the torch at rest at a layer start '
          '(torch_state)'),
    Param('start_tolerance', 0.001, 'm, how close to the path start the torch must be',
          0.0, 0.05),
    Param('arc_off_at_path_end', True, 'arc off when torch_state reports the path end '
          "(arc_state reason 'path end')"),
    Param('state_rate', 10.0, 'Hz, republish rate of arc_state', 0.1, 100.0),
    Param('control_rate', 10.0, 'Hz, control periods per second: wire_feed_state at each '
          'boundary, a process_command due in each while the arc burns', 1.0, 100.0),
    Param('command_watchdog', 5, 'control periods in a row with the arc on and no '
          'process_command before the arc is turned off', 1, 10000),
    Param('lockstep', False, 'boundaries from the commands (a simulated cell in lockstep): '
          'the one stamped t_k + T once the command stamped t_k has been in force '
          'lockstep_window s'),
    Param('lockstep_window', 0.1, 's (wall), how long a command is in force before the '
          'boundary that closes its period (lockstep; 1/control_rate: the feeder at real '
          'time)', 0.005, 10.0),
]


class FroniusPowerSource(Node):
    """arc_enable, arc_state, wire_feed_state and the wire feed setpoint on a TPS/i."""

    def __init__(self, node_name: str = NODE_NAME, link_factory=ModbusLink, **kwargs):
        super().__init__(node_name, **kwargs)
        p = self.p = declare_all(self, PARAMS)
        for lo, hi in (('min_rate', 'max_rate'), ('reconnect_min', 'reconnect_max')):
            if p[lo] > p[hi] or (lo == 'min_rate' and p[lo] == p[hi]):
                raise ParameterError("parameter '%s' (%r) must be below '%s' (%r)"
                                     % (lo, p[lo], hi, p[hi]))
        try:
            self.map = RegisterMap(input_start=p['input_start'], output_start=p['output_start'],
                                   overrides=parse_overrides(p['register_overrides']))
        except ValueError as err:
            raise ParameterError('register map: %s' % err)
        for name, limit in (('min_rate', 'wire_feed_setpoint'), ('max_rate',
                                                                  'wire_feed_setpoint')):
            try:
                self.map.to_raw(limit, p[name])
            except RangeError as err:
                raise ParameterError("parameter '%s': %s" % (name, err))
        quiet_pymodbus()
        self.safe_words = self.map.encode(INPUT, {'working_mode': p['working_mode']})
        self.link = link_factory(LinkConfig(
            host=p['host'], port=p['port'], unit=p['unit_id'], poll_period=p['poll_period'],
            connect_timeout=p['connect_timeout'], response_timeout=p['response_timeout'],
            reconnect_min=p['reconnect_min'], reconnect_max=p['reconnect_max']),
            self.map, self.safe_words)
        # state
        self.epoch = 0                # the connection the commands are for
        self.connected = False
        self.outputs = None           # last output image (decoded)
        self._stamp = None            # its time (monotonic)
        self.link_reason = 'not connected yet'
        self.arc_on = False
        self.reason = ''
        self.starting = None          # (t0 monotonic, Future) while arc on waits for Arc stable
        self.setpoint = p['min_rate']  # m/s, the last accepted wire feed setpoint
        self.commanded = 0.0          # the last process_command's wire feed (may be refused)
        self.refused = False          # a command of the current period was refused
        self.refused_commands = 0
        self.stopped = False          # the watchdog stopped the wire until the next command
        self.layer = 0
        self.period_index = 0
        self._feed_sum, self._feed_n = 0.0, 0
        self._window = None           # lockstep: (wall t0, boundary stamp ns) of a command
        self.period_ns = int(round(1e9 / p['control_rate']))
        self._torch = None
        self._torch_layer = None      # the layer the robot runs (torch_state)
        self._arc_low_since = None
        self._beat = None             # (value, monotonic time it last changed)
        self._errors_reported = set()  # fault texts on diagnostics since the last recovery
        self._reported = set()        # (kind, layer) refusals already on diagnostics
        self._blocked = 'not connected yet'
        self.watchdog = CommandWatchdog(p['command_watchdog'],
                                        int(round(1e9 / p['control_rate'])))
        # ROS
        self._pub = self.create_publisher(ArcState, 'arc_state', qos.LATCHED)
        self._feed_pub = self.create_publisher(WireFeedState, 'wire_feed_state',
                                               qos.CONTROL_RECORD)
        self._diag = self.create_publisher(DiagnosticArray, 'diagnostics', qos.CONTROL)
        # an arc-on request waits (as a task) for Arc stable: a group of its own, so that
        # the timers that see the arc (default group) run meanwhile, and arc off is
        # answered at once
        self.create_service(SetBool, 'arc_enable', self._on_request,
                            callback_group=ReentrantCallbackGroup())
        self.create_subscription(ProcessCommand, 'process_command', self._on_command,
                                 qos.CONTROL)
        self.create_subscription(TorchState, 'torch_state', self._on_torch, qos.STATE)
        # the link is supervised on wall time (the node clock may be a sim clock that
        # stands while the arc starts)
        self.create_timer(p['poll_period'], self._supervise,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.create_timer(1.0 / p['control_rate'], self._tick)
        # the watchdog on the steady clock: no node clock can stop it
        self.create_timer(1.0 / p['control_rate'], self._watch,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.create_timer(1.0 / p['state_rate'], self.publish_state)
        self.get_logger().info('Fronius TPS/i at %s:%d unit %d; register map (check it '
                               'against the unit):\n%s' % (p['host'], p['port'], p['unit_id'],
                                                          self.map.table()))
        self.link.start()
        self.publish_state()

    # --- inputs from the graph ----------------------------------------------------------
    def _on_torch(self, msg: TorchState) -> None:
        self._torch = (msg.s, msg.direction, msg.path_length, msg.moving)
        self._torch_layer = msg.layer
        if msg.at_path_end and self.arc_on and self.p['arc_off_at_path_end']:
            self.get_logger().info('path end: arc off')
            self._arc_off('path end')

    def _on_command(self, msg: ProcessCommand) -> None:
        self.watchdog.commanded(self.get_clock().now().nanoseconds, time.monotonic_ns())
        self.stopped = False
        self.layer = msg.layer
        self.commanded = msg.wire_feed_rate
        why = check_setpoint('wire feed setpoint', msg.wire_feed_rate, self.p['min_rate'],
                             self.p['max_rate'])
        if why is None:
            self.setpoint = float(msg.wire_feed_rate)
        else:
            self.refused = True
            self.refused_commands += 1
            if self.arc_on or self.starting is not None or not math.isfinite(
                    msg.wire_feed_rate):
                self._report_once('refused', msg.layer, '%s: refused, not sent; the power '
                                  'source keeps %.1f mm/s' % (why, self.setpoint * 1e3))
        if self.p['lockstep'] and self.arc_on:
            # the command's period: from now for lockstep_window s of the feeder
            self._window = (time.monotonic(),
                            to_ns(msg.header.stamp) + self.period_ns)
            self._feed_sum, self._feed_n = 0.0, 0
        self._write()

    def torch_refusal(self) -> str:
        if not self.p['torch_interlock']:
            return ''
        t = self._torch
        if t is None:
            return 'no torch state received'
        s, direction, length, moving = t
        start = 0.0 if direction >= 0 else length
        if moving or abs(s - start) > self.p['start_tolerance']:
            return 'torch not at a layer start (s=%.4f m, start %.4f m)' % (s, start)
        return ''

    async def _on_request(self, request, response):
        if not request.data:
            if self.starting is not None:
                self._end_start('arc off requested')
            self.arc_on = False
            self._window = None
            self._write()
            self.publish_state()
            response.success, response.message = True, 'arc off'
            return response
        if self.arc_on:
            response.success, response.message = True, 'arc on'
            return response
        why = self._blocked or self.torch_refusal()
        if why:
            self.get_logger().warn('arc on refused: ' + why)
            self.reason = why
            self.publish_state()
            response.success, response.message = False, why
            return response
        if self.starting is None:
            self.starting = (time.monotonic(), Future())
            self._write()
        why = await self.starting[1]
        response.success, response.message = not why, why or 'arc on'
        return response

    # --- the power source -----------------------------------------------------------------
    def blocking(self) -> str:
        """Why arc on would be refused now by the power source side, or ''."""
        if not self.connected:
            return 'no connection to the power source (%s)' % self.link_reason
        o = self.outputs or {}
        if o.get('error_number'):
            return 'power source error %d' % o['error_number']
        if self._beat_stale():
            return ('process image stale: Heartbeat Powersource unchanged for more than '
                    '%.2f s' % self.p['heartbeat_timeout'])
        if not o.get('power_source_ready'):
            return 'power source not ready'
        return ''

    def _beat_stale(self) -> bool:
        limit = self.p['heartbeat_timeout']
        return bool(limit > 0.0 and self._beat is not None
                    and time.monotonic() - self._beat[1] > limit)

    def _supervise(self) -> None:
        """Every poll period: take what the link saw, turn faults into arc off, command."""
        now = time.monotonic()
        failures = [ev.text for ev in self.link.events() if ev.kind != 'connected']
        if failures:
            self.connected, self.link_reason = False, failures[-1]
        snap = self.link.snapshot()
        if not snap.connected:
            self.connected = False
            self.link_reason = snap.reason or self.link_reason
        elif snap.epoch != self.epoch:
            self.epoch, self.connected = snap.epoch, True
            self._beat, self._arc_low_since = None, None
            self.outputs, self._stamp = snap.outputs, None
            self.get_logger().info('connected to the power source at %s:%d (connection %d)'
                                   % (self.p['host'], self.p['port'], snap.epoch))
        if self.connected and snap.stamp != self._stamp and snap.outputs is not None:
            self._stamp, self.outputs = snap.stamp, snap.outputs
            self._feed_sum += float(snap.outputs['wire_feed_actual'])
            self._feed_n += 1
            beat = snap.outputs['heartbeat']
            if self._beat is None or beat != self._beat[0]:
                self._beat = (beat, now)
        blocked, was = self.blocking(), self._blocked
        self._blocked = blocked
        for text in failures:
            self._fault('power source link: ' + text, once=True)
        if blocked and blocked != was and self.connected:
            self._fault(blocked, once=True)
        elif not blocked and was:
            self._errors_reported.clear()
            self._report(DiagnosticStatus.OK, 'power source ready (%s:%d)'
                         % (self.p['host'], self.p['port']))
            self.publish_state()
        o = self.outputs or {}
        if self.starting is not None and not blocked:
            if o.get('arc_stable'):
                self._end_start('')
            elif now - self.starting[0] > self.p['arc_timeout']:
                self._end_start('no arc stable within %.2f s of Welding Start'
                                % self.p['arc_timeout'])
        elif self.arc_on and self.connected:
            if o.get('arc_stable'):
                self._arc_low_since = None
            elif self._arc_low_since is None:
                self._arc_low_since = now
            elif now - self._arc_low_since >= self.p['arc_loss_timeout']:
                self._fault('arc lost (Arc stable low for %.2f s)' % (now - self._arc_low_since))
        if self._window is not None and now - self._window[0] >= self.p['lockstep_window']:
            stamp = self._window[1]
            self._window = None
            self.period_index += 1
            self._publish_boundary(stamp)
        self._write()

    def _end_start(self, why: str, report: bool = True) -> None:
        """Arc on is decided: '' (Arc stable) or why it was refused."""
        t0, future = self.starting
        self.starting = None
        if why:
            self.reason = why
            if report:
                self._report(DiagnosticStatus.ERROR, 'arc on refused: ' + why)
        else:
            self.arc_on, self.reason = True, ''
            self._arc_low_since = None
            self.period_index = 0
            if self._torch_layer is not None:   # the boundaries name the layer begun
                self.layer = self._torch_layer
            self.get_logger().info('arc stable %.3f s after Welding Start'
                                   % (time.monotonic() - t0))
            if self.p['lockstep']:   # period 0 begins at the clock's period boundary
                now = self.get_clock().now().nanoseconds
                self._publish_boundary(int(round(now / self.period_ns)) * self.period_ns)
        if not future.done():
            future.set_result(why)
        self._write()
        self.publish_state()

    def _fault(self, why: str, once: bool = False) -> None:
        """A fault: arc off with the reason, an ERROR on diagnostics (`once`: a condition
        that lasts, reported once until the power source is ready again)."""
        if self.starting is not None:
            self._end_start(why, report=False)
        self.arc_on = False
        self._window = None
        self.reason = why
        if not (once and why in self._errors_reported):
            self._errors_reported.add(why)
            self._report(DiagnosticStatus.ERROR, why + ': arc off')
        self._write()
        self.publish_state()

    def _arc_off(self, why: str) -> None:
        if self.arc_on:
            self.arc_on, self.reason = False, why
            self._window = None
            self._write()
            self.publish_state()

    def _write(self) -> None:
        """The input image for the connection in force (never while disconnected)."""
        if not self.connected:
            return
        on = self.arc_on or self.starting is not None
        feed = self.setpoint if on and not self.stopped else 0.0
        values = {'robot_ready': True, 'working_mode': self.p['working_mode'],
                  'welding_start': on, 'wire_feed_setpoint': 0.0}
        if feed:
            why = check_setpoint('wire feed setpoint', feed, self.p['min_rate'],
                                 self.p['max_rate'])
            if why is None:
                values['wire_feed_setpoint'] = feed
        try:
            words = self.map.encode(INPUT, values)
        except RangeError as err:           # cannot happen with checked values
            self._report(DiagnosticStatus.ERROR, 'not written: %s' % err)
            words = self.safe_words
        self.link.command(self.epoch, words)

    # --- the control period ---------------------------------------------------------------
    def _watch(self) -> None:
        why = self.watchdog.check(self.get_clock().now().nanoseconds,
                                  self.arc_on and not self.stopped, time.monotonic_ns())
        if why:
            self.stopped = True
            self._fault(why)

    def _tick(self) -> None:
        now = self.get_clock().now()
        if self.p['lockstep']:
            if not self.arc_on:      # the commands bring the boundaries while it burns
                self.period_index = 0
                self._publish_boundary(now.nanoseconds)
            return
        self._publish_boundary(now.nanoseconds)
        self.period_index = self.period_index + 1 if self.arc_on else 0

    def _publish_boundary(self, stamp_ns: int) -> None:
        """wire_feed_state stamped `stamp_ns`: the mean actual feed since the last one."""
        m = WireFeedState()
        m.header.stamp = Time(nanoseconds=stamp_ns).to_msg()
        m.header.frame_id = PATH_FRAME
        m.layer = self.layer
        m.period = self.period_index
        m.commanded = float(self.commanded)
        if self._feed_n:
            m.applied = self._feed_sum / self._feed_n
        elif not self.p['lockstep']:
            m.applied = 0.0
        else:                        # no new reading in the window: the last one
            m.applied = float((self.outputs or {}).get('wire_feed_actual', 0.0)) \
                if self.connected else 0.0
        m.clipped = bool(self.refused)
        m.arc_on = bool(self.arc_on)
        self._feed_pub.publish(m)
        self._feed_sum, self._feed_n, self.refused = 0.0, 0, False

    # --- out ------------------------------------------------------------------------------
    def state(self) -> str:
        if not self.connected:
            return 'disconnected'
        if self._blocked:
            return 'fault'
        if self.starting is not None:
            return 'arc starting'
        return 'arc on' if self.arc_on else 'ready'

    def publish_state(self) -> None:
        m = ArcState()
        m.header.stamp = self.get_clock().now().to_msg()
        m.header.frame_id = PATH_FRAME
        m.arc_on = self.arc_on
        m.fault = bool(self._blocked)
        m.reason = self.reason
        self._pub.publish(m)

    def _report_once(self, kind: str, layer: int, text: str) -> None:
        if (kind, layer) not in self._reported:
            self._reported.add((kind, layer))
            self._report(DiagnosticStatus.WARN, text)

    def _report(self, level, text: str) -> None:
        log = self.get_logger()      # one call site per severity (rclpy's rule)
        if level == DiagnosticStatus.ERROR:
            log.error(text)
        elif level == DiagnosticStatus.WARN:
            log.warn(text)
        else:
            log.info(text)
        o = self.outputs or {}
        st = DiagnosticStatus(level=level, name=self.get_name(), message=text,
                              hardware_id='fronius_tpsi %s:%d/%d' % (
                                  self.p['host'], self.p['port'], self.p['unit_id']))
        st.values = [KeyValue(key=k, value=str(v)) for k, v in (
            ('state', self.state()), ('connection', self.epoch),
            ('error_number', o.get('error_number', '')),
            ('welding_current_A', o.get('welding_current', '')),
            ('welding_voltage_V', o.get('welding_voltage', '')),
            ('wire_feed_actual_m_s', o.get('wire_feed_actual', '')),
            ('layer', self.layer), ('refused_commands_total', self.refused_commands))]
        d = DiagnosticArray()
        d.header.stamp = self.get_clock().now().to_msg()
        d.status = [st]
        self._diag.publish(d)

    def destroy_node(self):
        """Welding Start and Robot ready off on the way out (if still connected)."""
        self.link.stop(self.safe_words)
        super().destroy_node()


def main(args=None):
    raise SystemExit(run_node(FroniusPowerSource, args))


if __name__ == '__main__':
    main()

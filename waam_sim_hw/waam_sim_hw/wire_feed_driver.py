"""Wire-feed driver node (simulated): wire feed setpoints in at 10 Hz, applied feed out.

Enforces the hardware bounds and the setpoint quantisation of the feeder and publishes,
at each control-period boundary, the feed actually applied during the period that ended.
The first clipped setpoint of a layer, and the first ignored one when the feeder rejects
commands, are reported on `diagnostics` (the applied feed is in every `wire_feed_state`).
Stand-alone it runs on a 10 Hz timer; inside `cell_sim` the simulator calls it at the
period boundaries.

Stand-alone it also runs the command watchdog (`core.watchdog`) on the node clock: with the
arc on (`arc_state`), a `process_command` is due every control period; after
`command_watchdog` periods without one it stops the wire (applied feed 0, reported on
`diagnostics`) until the next command. Inside `cell_sim` the simulator runs the watchdog.
"""
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from waam_common import qos
from waam_common.frames import PATH_FRAME
from waam_common.node_main import run_node
from waam_common.params import declare_all, Param
from waam_interfaces.msg import ArcState, ProcessCommand, WireFeedState

from waam_sim_hw.core.feeder import apply_feed, FeederParams
from waam_sim_hw.core.watchdog import CommandWatchdog

PARAMS = [
    Param('min_rate', 0.0212, 'm/s, slowest wire feed the feeder applies', 0.0, 1.0),
    Param('max_rate', 0.1058, 'm/s, fastest wire feed the feeder applies', 0.001, 1.0),
    Param('quantisation_step', 0.0001, 'm/s, setpoint resolution (0: none)', 0.0, 0.01),
    Param('control_rate', 10.0, 'Hz, rate of wire feed setpoints and reports', 1.0, 100.0),
    Param('reject_commands', False, 'fault injection: ignore every command (hold)'),
    Param('command_watchdog', 5, 'control periods in a row with the arc on and no '
          'process_command before the wire is stopped (stand-alone; inside cell_sim, '
          "cell_sim's command_watchdog applies)", 1, 10000),
]


class WireFeedDriver(Node):
    """Applies wire feed setpoints within the hardware limits."""

    def __init__(self, driven: bool = False, **kwargs):
        super().__init__('wire_feed_driver', **kwargs)
        p = declare_all(self, PARAMS)
        if p['min_rate'] >= p['max_rate']:
            from waam_common.params import ParameterError
            raise ParameterError("parameter 'min_rate' (%r) must be below 'max_rate' (%r)"
                                 % (p['min_rate'], p['max_rate']))
        self.params = FeederParams(p['min_rate'], p['max_rate'], p['quantisation_step'])
        self.reject = p['reject_commands']
        self.commanded = 0.0          # latest command received
        self.period_commanded = 0.0   # the command in force during the current period
        self.applied = 0.0
        self.clipped = False
        self.arc_on = False
        self.layer = 0
        self.period_index = 0
        self._pub = self.create_publisher(WireFeedState, 'wire_feed_state', qos.CONTROL_RECORD)
        self._diag = self.create_publisher(DiagnosticArray, 'diagnostics', qos.CONTROL)
        self._reported = set()        # (kind, layer) already on diagnostics
        self.clipped_periods = 0
        self.ignored_commands = 0
        self.watchdog = CommandWatchdog(p['command_watchdog'],
                                        int(round(1e9 / p['control_rate'])))
        self.stopped = False          # the watchdog stopped the wire until the next command
        self._driven = driven
        if not driven:
            self.create_subscription(ProcessCommand, 'process_command', self.on_command,
                                     qos.CONTROL)
            self.create_subscription(ArcState, 'arc_state', self._on_arc, qos.LATCHED)
            self.create_timer(1.0 / p['control_rate'], self._tick)
            if self.watchdog.enabled:   # steady clock: no node clock can stop it
                self.create_timer(1.0 / p['control_rate'], self._watch,
                                  clock=Clock(clock_type=ClockType.STEADY_TIME))

    def on_command(self, msg: ProcessCommand) -> None:
        if not self._driven:
            self.watchdog.commanded(self.get_clock().now().nanoseconds, time.monotonic_ns())
        self.stopped = False
        if self.reject:
            self.ignored_commands += 1
            self._report_once('ignored', msg.layer, 'wire feed command %.1f mm/s ignored '
                              '(the feeder rejects commands): it keeps %.1f mm/s'
                              % (msg.wire_feed_rate * 1e3,
                                 apply_feed(self.commanded, self.params)[0] * 1e3))
            return
        self.commanded = msg.wire_feed_rate
        self.layer = msg.layer

    def feed_for_period(self, arc_on: bool) -> float:
        """The feed [m/s] applied from now until the next boundary."""
        self.period_commanded = self.commanded
        if arc_on and not self.stopped:
            self.applied, self.clipped = apply_feed(self.commanded, self.params)
            if self.clipped:
                self.clipped_periods += 1
                p = self.params
                self._report_once('clipped', self.layer, 'wire feed command %.1f mm/s clipped '
                                  'to %.1f mm/s (feeder limits %.1f-%.1f mm/s)'
                                  % (self.commanded * 1e3, self.applied * 1e3,
                                     p.min_rate * 1e3, p.max_rate * 1e3))
        else:
            self.applied, self.clipped = 0.0, False
        return self.applied

    def publish_boundary(self, stamp, arc_on: bool, period: int) -> None:
        """Report the feed applied in the period that ended at `stamp`; `period` starts now."""
        m = WireFeedState()
        m.header.stamp = stamp
        m.header.frame_id = PATH_FRAME
        m.layer = self.layer
        m.period = period
        m.commanded = float(self.period_commanded)
        m.applied = float(self.applied)
        m.clipped = bool(self.clipped)
        m.arc_on = bool(arc_on)
        self._pub.publish(m)

    def _report_once(self, kind: str, layer: int, text: str) -> None:
        if (kind, layer) in self._reported:
            return
        self._reported.add((kind, layer))
        self._report(DiagnosticStatus.WARN, text, layer)

    def _report(self, level, text: str, layer=None) -> None:
        """`text` in the log and on `diagnostics` at `level`."""
        if level == DiagnosticStatus.ERROR:
            self.get_logger().error(text)
        else:
            self.get_logger().warn(text)
        d = DiagnosticArray()
        d.header.stamp = self.get_clock().now().to_msg()
        st = DiagnosticStatus(level=level, name='wire_feed_driver',
                              message=text, hardware_id='wire_feeder')
        st.values = [KeyValue(key='layer', value=str(self.layer if layer is None else layer)),
                     KeyValue(key='clipped_periods_total', value=str(self.clipped_periods)),
                     KeyValue(key='ignored_commands_total', value=str(self.ignored_commands))]
        d.status = [st]
        self._diag.publish(d)

    def _on_arc(self, msg: ArcState) -> None:
        if msg.arc_on and not self.arc_on:
            self.period_index = 0
        self.arc_on = msg.arc_on

    def _watch(self) -> None:
        why = self.watchdog.check(self.get_clock().now().nanoseconds,
                                  self.arc_on and not self.stopped, time.monotonic_ns())
        if why:
            self.stopped = True
            self._report(DiagnosticStatus.ERROR, why + ': wire stopped')

    def _tick(self) -> None:
        now = self.get_clock().now()
        self.publish_boundary(now.to_msg(), self.arc_on, self.period_index)
        self.feed_for_period(self.arc_on)
        self.period_index = self.period_index + 1 if self.arc_on else 0


def main(args=None):
    raise SystemExit(run_node(WireFeedDriver, args))


if __name__ == '__main__':
    main()

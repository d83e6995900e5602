"""Power source node (simulated): arc on/off on request, refused with a reason.

`arc_enable` (std_srvs/SetBool) turns the arc on only when the torch is at the start of a
layer path and no fault is active; arc off is always accepted. `arc_state` is latched and
republished on every change.

Stand-alone it runs the command watchdog (`core.watchdog`) on a timer of the node clock:
with the arc on, a `process_command` is due every control period (`control_rate`); after
`command_watchdog` periods without one it turns the arc off and publishes `arc_state` with
the reason `watchdog: ...`. Inside `cell_sim` the simulator runs the watchdog instead.
"""
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_srvs.srv import SetBool
from waam_common import qos
from waam_common.frames import PATH_FRAME
from waam_common.node_main import run_node
from waam_common.params import declare_all, Param
from waam_interfaces.msg import ArcState, ProcessCommand, TorchState

from waam_sim_hw.core.watchdog import CommandWatchdog

PARAMS = [
    Param('start_tolerance', 0.001, 'm, how close to the path start the torch must be',
          0.0, 0.05),
    Param('fault', False, 'fault injection: a fault is active and arc on is refused'),
    Param('state_rate', 10.0, 'Hz, republish rate of arc_state (stand-alone)', 0.1, 100.0),
    Param('control_rate', 10.0, 'Hz, control periods per second: a process_command is due '
          'in each while the arc burns (stand-alone)', 1.0, 100.0),
    Param('command_watchdog', 5, 'control periods in a row with the arc on and no '
          'process_command before the arc is turned off (stand-alone; inside '
          "cell_sim, cell_sim's command_watchdog applies)", 1, 10000),
]


class PowerSource(Node):
    """Arc on/off with interlocks."""

    def __init__(self, driven: bool = False, torch_state_source=None, **kwargs):
        super().__init__('power_source', **kwargs)
        p = declare_all(self, PARAMS)
        self.tolerance = p['start_tolerance']
        self.fault = p['fault']
        self.arc_on = False
        self.reason = ''
        self._torch = None
        self._torch_source = torch_state_source
        self._pub = self.create_publisher(ArcState, 'arc_state', qos.LATCHED)
        self.create_service(SetBool, 'arc_enable', self._on_request)
        period_ns = int(round(1e9 / p['control_rate']))
        self.watchdog = CommandWatchdog(p['command_watchdog'], period_ns)
        if not driven:
            self.create_subscription(TorchState, 'torch_state', self._on_torch, qos.STATE)
            self.create_subscription(ProcessCommand, 'process_command', self._on_command,
                                     qos.CONTROL)
            self.create_timer(1.0 / p['state_rate'], self.publish_state)
            if self.watchdog.enabled:
                # on the steady clock: no node clock (a sim clock that stands) stops it
                self.create_timer(period_ns * 1e-9, self._watch,
                                  clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.publish_state()

    def _on_torch(self, msg: TorchState) -> None:
        self._torch = (msg.s, msg.direction, msg.path_length, msg.moving)

    def _on_command(self, msg: ProcessCommand) -> None:
        self.watchdog.commanded(self.get_clock().now().nanoseconds, time.monotonic_ns())

    def _watch(self) -> None:
        """The watchdog (stand-alone): the arc goes off after `command_watchdog` control
        periods in a row without a process_command."""
        why = self.watchdog.check(self.get_clock().now().nanoseconds, self.arc_on,
                                  time.monotonic_ns())
        if why:
            self.get_logger().error(why + ': arc off')
            self.arc_off(why)

    def torch(self):
        return self._torch_source() if self._torch_source is not None else self._torch

    def refusal(self) -> str:
        """Why arc on would be refused now, or '' if it would be accepted."""
        if self.fault:
            return 'fault active'
        t = self.torch()
        if t is None:
            return 'no torch state received'
        s, direction, length, moving = t
        start = 0.0 if direction >= 0 else length
        if moving or abs(s - start) > self.tolerance:
            return 'torch not at a layer start (s=%.4f m, start %.4f m)' % (s, start)
        return ''

    def _on_request(self, request, response):
        if request.data:
            reason = self.refusal()
            response.success = not reason
            response.message = reason or 'arc on'
            if reason:
                self.get_logger().warn('arc on refused: ' + reason)
                self.reason = reason
            else:
                self.arc_on, self.reason = True, ''
        else:
            self.arc_on = False
            response.success, response.message = True, 'arc off'
        self.publish_state()
        return response

    def arc_off(self, reason: str) -> None:
        """Arc off from the cell itself (the robot reached the path end, a watchdog)."""
        if self.arc_on:
            self.arc_on, self.reason = False, reason
            self.publish_state()

    def publish_state(self, stamp=None) -> None:
        m = ArcState()
        m.header.stamp = stamp or self.get_clock().now().to_msg()
        m.header.frame_id = PATH_FRAME
        m.arc_on = self.arc_on
        m.fault = self.fault
        m.reason = self.reason
        self._pub.publish(m)


def main(args=None):
    raise SystemExit(run_node(PowerSource, args))


if __name__ == '__main__':
    main()

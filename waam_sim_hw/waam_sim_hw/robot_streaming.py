"""Robot streaming node (simulated): torch-speed setpoints in, torch state and joints out.

Replaceable by a MotoROS2-based driver that speaks the same topics: it subscribes to
`process_command` (torch speed setpoint, layer, direction) and `layer_plan` (where the next
layer starts), and streams `torch_state` and `joint_states` at the robot feedback rate.
Stand-alone it integrates its own kinematics on a timer; inside `cell_sim` the simulator
drives it in lockstep with the process plant.

Stand-alone it also runs the command watchdog (`core.watchdog`) on the node clock: while
the torch moves under a command, a `process_command` is due every control period
(`control_rate`); after `command_watchdog` periods without one it stops the torch (speed
setpoint 0) until the next command. Inside `cell_sim` the simulator runs the watchdog.
"""
import math
import time

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState
from waam_common import qos
from waam_common.node_main import run_node
from waam_common.params import declare_all, Param
from waam_interfaces.msg import LayerPlan, ProcessCommand, TorchState

from waam_sim_hw.core.plans import crater_fill_problem, plan_problem
from waam_sim_hw.core.robot import RobotParams, SimRobot
from waam_sim_hw.core.watchdog import CommandWatchdog

JOINT_NAMES = ['joint_1_s', 'joint_2_l', 'joint_3_u', 'joint_4_r', 'joint_5_b', 'joint_6_t']

PARAMS = [
    Param('feedback_rate', 250.0, 'Hz, rate of joint_states (the robot feedback)', 1.0, 1000.0),
    Param('torch_state_rate', 50.0, 'Hz, rate of torch_state (at most feedback_rate)',
          1.0, 1000.0),
    Param('path_length', 0.110, 'm, layer path length L (a layer plan overrides it)',
          0.01, 2.0),
    Param('max_speed', 0.05, 'm/s, fastest torch speed the robot accepts', 0.001, 0.5),
    Param('acceleration', 0.5, 'm/s^2, acceleration limit along the path', 0.01, 20.0),
    Param('tracking_time_constant', 0.05, 's, first-order speed tracking lag', 0.0, 1.0),
    Param('runout_length', 0.018, 'm, travel past the path end (arc off) so the trailing '
          'scanner covers the layer end', 0.0, 0.2),
    Param('runout_speed', 0.01, 'm/s, torch speed of the run-out', 0.001, 0.1),
    Param('frame_id', 'waam_base', 'frame of the streamed states'),
    Param('control_rate', 10.0, 'Hz, control periods per second: a process_command is due '
          'in each while the torch moves under a command (stand-alone)', 1.0, 100.0),
    Param('command_watchdog', 5, 'control periods in a row without a process_command while '
          'the torch moves under one before the torch is stopped (stand-alone; inside '
          "cell_sim, cell_sim's command_watchdog applies)", 1, 10000),
]


class RobotStreaming(Node):
    """Streams the torch state of the simulated robot."""

    def __init__(self, driven: bool = False, **kwargs):
        super().__init__('robot_streaming', **kwargs)
        p = declare_all(self, PARAMS)
        self._frame = p['frame_id']
        self.robot = SimRobot(RobotParams(
            length=p['path_length'], max_speed=p['max_speed'], accel=p['acceleration'],
            tracking_time_constant=p['tracking_time_constant']))
        self.runout_length = p['runout_length']
        self.runout_speed = p['runout_speed']
        self.runout_left = 0.0
        self.runout_done = 0.0
        self.crater_fill_time = 0.0     # s, of the layer plan
        self.fill_left = 0.0            # s, of the crater fill under way
        self.layer = 0
        self.layer_active = False
        self.rejected_commands = 0
        self.refused_plans = 0
        self._build_id = None
        self._state_pub = self.create_publisher(TorchState, 'torch_state', qos.STATE)
        self._joint_pub = self.create_publisher(JointState, 'joint_states', qos.SENSOR)
        self._joint_msg = JointState(name=list(JOINT_NAMES))
        self.period = 1.0 / p['feedback_rate']
        self._state_every = max(1, int(round(p['feedback_rate'] / p['torch_state_rate'])))
        self._tick_count = 0
        self.watchdog = CommandWatchdog(p['command_watchdog'],
                                        int(round(1e9 / p['control_rate'])),
                                        'while the torch moves')
        self._driven = driven
        if not driven:
            self.create_subscription(ProcessCommand, 'process_command', self.on_command,
                                     qos.CONTROL)
            self.create_subscription(LayerPlan, 'layer_plan', self.on_plan, qos.LATCHED)
            self.create_timer(self.period, self._tick)
            if self.watchdog.enabled:   # steady clock: no node clock can stop it
                self.create_timer(1.0 / p['control_rate'], self._watch,
                                  clock=Clock(clock_type=ClockType.STEADY_TIME))

    def on_plan(self, msg: LayerPlan) -> None:
        """Position the torch at the start of the planned layer (arc off)."""
        if not self._driven:    # cell_sim checks the plans it passes on
            why = (plan_problem(msg.active, msg.start_time, msg.path_length, msg.direction)
                   or (msg.active and crater_fill_problem(msg.crater_fill_time,
                                                          msg.crater_fill_feed_ratio)))
            if not why and self.layer_active and msg.build_id != self._build_id and (
                    self.robot.speed > 0.0 or self.count_publishers('layer_plan') > 1):
                why = 'a plan of build %r while build %r runs' % (msg.build_id[:64],
                                                                  self._build_id)
            if why:
                self.refused_plans += 1
                self.get_logger().warn('layer plan refused: %s' % why)
                return
            self._build_id = msg.build_id
        if not msg.active:
            self.layer_active = False
            self.robot.set_speed(0.0)
            return
        if msg.path_length > 0.0:
            self.robot.params.length = msg.path_length
        self.layer = msg.layer
        self.layer_active = True
        self.runout_left = self.runout_done = self.fill_left = 0.0
        self.crater_fill_time = msg.crater_fill_time
        self.robot.start_layer(msg.layer, 1 if msg.direction >= 0 else -1)

    def on_command(self, msg: ProcessCommand) -> None:
        """Track the commanded torch speed while the command is for the current layer."""
        v = msg.torch_speed
        if not math.isfinite(v) or v < 0.0:
            self.rejected_commands += 1
            self.get_logger().warn('rejected torch speed %r, holding %.4f m/s'
                                   % (v, self.robot.commanded_speed))
            return
        if not self._driven:
            self.watchdog.commanded(self.get_clock().now().nanoseconds, time.monotonic_ns())
        moving = (self.layer_active and msg.arc_on and msg.layer == self.layer
                  and not self.in_crater_fill)
        self.robot.set_speed(min(v, self.robot.params.max_speed) if moving else 0.0)

    @property
    def in_runout(self) -> bool:
        return self.runout_left > 0.0

    @property
    def in_crater_fill(self) -> bool:
        """The torch stands at the path end for the plan's crater fill (arc still on)."""
        return self.fill_left > 0.0

    @property
    def s(self) -> float:
        """Torch path position [m], past the path end during the run-out."""
        return self.robot.s + self.robot.direction * self.runout_done

    @property
    def layer_finished(self) -> bool:
        """True once the path end and the run-out after it have been reached."""
        return (self.robot.at_end and self.runout_left <= 0.0 and self.fill_left <= 0.0
                and self.layer_active)

    def advance(self, dt: float) -> None:
        if self.fill_left > 0.0:
            # the crater fill: the torch stands at the path end; the run-out follows
            self.fill_left -= dt
            if self.fill_left < 0.5 * dt:
                self.fill_left = 0.0
                self.runout_left = self.runout_length
            return
        if self.runout_left > 0.0:
            ds = min(self.runout_speed * dt, self.runout_left)
            self.runout_left -= ds
            self.runout_done += ds
            return
        was_at_end = self.robot.at_end
        self.robot.step(dt)
        if self.robot.at_end and not was_at_end and self.layer_active:
            self.robot.set_speed(0.0)
            if self.crater_fill_time > 0.0:
                self.fill_left = self.crater_fill_time
            else:
                self.runout_left = self.runout_length

    def publish_state(self, stamp, force: bool = False, joints: bool = True) -> None:
        """Publish torch_state every `torch_state_rate` (or if forced) and, unless `joints` is
        False (the caller publishes them later with `publish_joints`), joint_states."""
        self._tick_count += 1
        if force or self._tick_count % self._state_every == 0:
            self._publish_torch(stamp)
        if joints:
            self.publish_joints(stamp, self.robot.s)

    def publish_joints(self, stamp, path_s: float) -> None:
        """Publish joint_states for the robot at path position `path_s` [m] (0..L)."""
        j = self._joint_msg
        j.header.stamp = stamp
        j.header.frame_id = self._frame
        j.position = [float(q) for q in self.robot.joint_positions(path_s)]
        self._joint_pub.publish(j)

    def _publish_torch(self, stamp) -> None:
        r = self.robot
        m = TorchState()
        m.header.stamp = stamp
        m.header.frame_id = self._frame
        m.layer = self.layer
        m.direction = r.direction
        m.s = self.s
        m.speed = self.runout_speed if self.in_runout else r.speed
        m.commanded_speed = self.runout_speed if self.in_runout else r.commanded_speed
        m.path_length = r.params.length
        m.moving = m.speed > 1e-6
        m.at_path_end = self.layer_finished
        m.crater_fill = self.in_crater_fill
        self._state_pub.publish(m)

    def _watch(self) -> None:
        why = self.watchdog.check(self.get_clock().now().nanoseconds,
                                  self.robot.commanded_speed > 0.0, time.monotonic_ns())
        if why:
            self.get_logger().error(why + ': torch stopped')
            self.robot.set_speed(0.0)

    def _tick(self) -> None:
        self.advance(self.period)
        self.publish_state(self.get_clock().now().to_msg())


def main(args=None):
    raise SystemExit(run_node(RobotStreaming, args))


if __name__ == '__main__':
    main()

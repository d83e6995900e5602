"""The command watchdog: the arc must not burn without control. The core counts and times
missed control periods; the stand-alone drivers, driven through their real topics by fake
publishers, turn the arc off, stop the torch and stop the wire when `process_command`
stops; inside cell_sim only the simulator's watchdog runs."""
import time

import pytest

from waam_sim_hw.core.watchdog import CommandWatchdog

MS = 1_000_000  # ns


def test_counted_watchdog_trips_after_n_missed_periods_in_a_row():
    w = CommandWatchdog(3, 100 * MS)
    assert w.missed_period() is None and w.missed_period() is None
    w.commanded()                                   # a command: the count starts again
    assert w.missed_period() is None and w.missed_period() is None
    why = w.missed_period()
    assert why == 'watchdog: no process_command for 3 periods with the arc on'
    assert w.missed == 0 and w.trips == 1
    off = CommandWatchdog(0, 100 * MS)
    assert not off.enabled and all(off.missed_period() is None for _ in range(100))
    with pytest.raises(ValueError):
        CommandWatchdog(-1, 100 * MS)


def test_timed_watchdog_counts_from_the_later_of_arming_and_the_last_command():
    w = CommandWatchdog(5, 100 * MS, 'while the torch moves')
    assert w.check(0, armed=False) is None
    assert w.check(1000 * MS, armed=True) is None          # armed now: counts from here
    assert w.check(1499 * MS, armed=True) is None          # 4.99 periods
    w.commanded(1450 * MS)
    assert w.check(1949 * MS, armed=True) is None
    why = w.check(1950 * MS, armed=True)                    # 5 periods after the command
    assert why == 'watchdog: no process_command for 5 periods while the torch moves'
    # disarmed (arc off), then armed again long after the last command: no instant trip
    assert w.check(2000 * MS, armed=False) is None
    assert w.check(9000 * MS, armed=True) is None
    assert w.check(9400 * MS, armed=True) is None
    assert w.check(9500 * MS, armed=True) is not None
    # a clock that steps back (a sim clock reset) starts the count again
    assert w.check(10000 * MS, armed=True) is None
    assert w.check(500 * MS, armed=True) is None
    assert w.check(999 * MS, armed=True) is None
    assert w.check(1000 * MS, armed=True) is not None
    assert w.trips == 3


pytest.importorskip('rclpy')
from builtin_interfaces.msg import Time  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from std_srvs.srv import SetBool  # noqa: E402
from waam_common import qos  # noqa: E402
from waam_interfaces.msg import (ArcState, LayerPlan, ProcessCommand, TorchState,  # noqa
                                 WireFeedState)
from waam_sim_hw.power_source import PowerSource  # noqa: E402
from waam_sim_hw.robot_streaming import RobotStreaming  # noqa: E402
from waam_sim_hw.wire_feed_driver import WireFeedDriver  # noqa: E402

RATE = 50.0                     # Hz, control rate of the tests
PERIODS = 5
WATCH_S = PERIODS / RATE        # 0.1 s
#: s (wall), the most a trip may come after the watchdog time on a loaded machine
SLACK_S = 1.0
WALL = {'use_sim_time': False, 'command_watchdog': PERIODS}


def _collect(fake, msg_type, topic, q):
    got = []
    fake.create_subscription(msg_type, topic, got.append, q)
    return got


class Commander:
    """Publishes process_command at the control rate until stopped, as a controller does;
    `last` is the wall time of the last one sent."""

    def __init__(self, ros, fake, **fields):
        self.pub = fake.create_publisher(ProcessCommand, 'process_command', qos.CONTROL)
        self.msg = ProcessCommand(arc_on=True, layer=0, direction=1, **fields)
        self.last = None
        self.sent = 0
        self._timer = fake.create_timer(1.0 / RATE, self._send)
        self._timer.cancel()
        self.ros = ros

    def _send(self):
        self.pub.publish(self.msg)
        self.last = time.monotonic()
        self.sent += 1

    def run(self, seconds):
        """Command for `seconds` of wall time, then stop."""
        assert self.ros.spin_until(lambda: self.pub.get_subscription_count() > 0, 10.0)
        self._timer.reset()
        self.ros.spin_for(seconds)
        self._timer.cancel()
        assert self.sent >= seconds * RATE * 0.5, self.sent


def _arc_on(ros, fake):
    """Torch at the path start, arc on through arc_enable."""
    torch = fake.create_publisher(TorchState, 'torch_state', qos.STATE)
    client = fake.create_client(SetBool, 'arc_enable')
    assert ros.spin_until(lambda: torch.get_subscription_count() > 0, 10.0)
    torch.publish(TorchState(s=0.0, direction=1, path_length=0.11, moving=False))
    ros.spin_for(0.2)
    assert ros.spin_until(client.service_is_ready, 10.0)
    future = client.call_async(SetBool.Request(data=True))
    assert ros.spin_until(future.done, 10.0)
    assert future.result().success, future.result().message


def test_power_source_turns_the_arc_off_when_commands_stop(ros):
    ros.make(PowerSource, dict(WALL, control_rate=RATE, state_rate=50.0))
    fake = ros.fake()
    states = _collect(fake, ArcState, 'arc_state', qos.LATCHED)
    cmd = Commander(ros, fake)
    _arc_on(ros, fake)
    cmd.run(5 * WATCH_S)                            # five watchdog times of control
    assert states and all(m.arc_on for m in states[-10:])
    assert not any(m.reason.startswith('watchdog') for m in states)
    assert ros.spin_until(lambda: not states[-1].arc_on, WATCH_S + SLACK_S)
    after = time.monotonic() - cmd.last
    off = states[-1]
    assert off.reason == 'watchdog: no process_command for %d periods with the arc on' \
        % PERIODS, off.reason
    assert after >= WATCH_S - 0.02, after           # it waited the watchdog time


def test_power_source_watchdog_runs_on_the_sim_clock_and_the_wall_clock(ros):
    """On sim time the watchdog counts sim seconds, and wall seconds whatever the sim clock
    does: a clock that runs trips it after 5 periods of sim time; a clock that stands still
    trips it after its wall limit (max(5 periods, WALL_MIN_NS))."""
    from waam_sim_hw.core.watchdog import WALL_MIN_NS
    ros.make(PowerSource, {'use_sim_time': True, 'control_rate': RATE,
                           'command_watchdog': PERIODS})
    fake = ros.fake()
    clock = fake.create_publisher(Clock, '/clock', qos.CLOCK)
    states = _collect(fake, ArcState, 'arc_state', qos.LATCHED)
    t = [100.0]

    def tick(dt=0.0):
        t[0] += dt
        clock.publish(Clock(clock=Time(sec=int(t[0]), nanosec=int(round(t[0] % 1 * 1e9)))))
        ros.spin_for(0.02)
    assert ros.spin_until(lambda: clock.get_subscription_count() > 0, 10.0)
    tick()
    _arc_on(ros, fake)
    start, steps = t[0], 0
    while states[-1].arc_on and steps < 50:
        tick(1.0 / RATE)
        steps += 1
    assert not states[-1].arc_on and states[-1].reason.startswith('watchdog:')
    # tripped after the watchdog time of sim time (one period to arm, one to see it)
    assert WATCH_S - 1e-9 <= t[0] - start <= WATCH_S + 3.0 / RATE, t[0] - start
    # arc on again; the sim clock stands still from here on
    n = len(states)
    _arc_on(ros, fake)
    assert ros.spin_until(lambda: len(states) > n and states[-1].arc_on, 10.0)
    t_on = time.monotonic()
    assert ros.spin_until(lambda: not states[-1].arc_on, WALL_MIN_NS * 1e-9 + SLACK_S + 1.0)
    waited = time.monotonic() - t_on
    assert states[-1].reason.startswith('watchdog:') and 'wall time' in states[-1].reason
    assert WALL_MIN_NS * 1e-9 - 0.25 <= waited <= WALL_MIN_NS * 1e-9 + SLACK_S, waited


def test_use_sim_time_change_on_a_running_power_source_is_refused(ros):
    """`ros2 param set /power_source use_sim_time true` on a stand-alone power source on the
    wall clock: the parameter service answers not successful, the clock stays the wall
    clock, and the arc still goes off by the watchdog when the commands stop."""
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient
    node = ros.make(PowerSource, dict(WALL, control_rate=RATE, state_rate=50.0))
    fake = ros.fake()
    client = AsyncParameterClient(fake, 'power_source')
    assert ros.spin_until(client.services_are_ready, 10.0)
    future = client.set_parameters([Parameter('use_sim_time', value=True)])
    assert ros.spin_until(future.done, 10.0)
    res = future.result().results[0]
    assert not res.successful and 'fixed at start-up' in res.reason, res.reason
    assert not node.get_clock().ros_time_is_active
    states = _collect(fake, ArcState, 'arc_state', qos.LATCHED)
    cmd = Commander(ros, fake)
    _arc_on(ros, fake)
    cmd.run(3 * WATCH_S)
    assert ros.spin_until(lambda: states and not states[-1].arc_on, WATCH_S + SLACK_S)
    assert states[-1].reason.startswith('watchdog:'), states[-1].reason


def test_timed_watchdog_trips_on_the_wall_clock_when_the_node_clock_stands():
    from waam_sim_hw.core.watchdog import WALL_MIN_NS
    w = CommandWatchdog(5, 100 * MS)
    assert w.wall_limit_ns == WALL_MIN_NS
    assert w.check(7 * MS, armed=True, wall_ns=0) is None
    assert w.check(7 * MS, armed=True, wall_ns=WALL_MIN_NS - 1) is None
    why = w.check(7 * MS, armed=True, wall_ns=WALL_MIN_NS)
    assert why.startswith('watchdog: no process_command for 5 periods') and 'wall' in why
    # a command restarts both counts; a long watchdog gets its own periods on the wall
    w.commanded(7 * MS, 5 * WALL_MIN_NS)
    assert w.check(7 * MS, armed=True, wall_ns=6 * WALL_MIN_NS - 1) is None
    assert CommandWatchdog(50, 100 * MS).wall_limit_ns == 5 * WALL_MIN_NS


def test_robot_stops_the_torch_when_commands_stop(ros):
    ros.make(RobotStreaming, dict(WALL, control_rate=RATE, feedback_rate=250.0,
                                  torch_state_rate=250.0, acceleration=5.0))
    fake = ros.fake()
    states = _collect(fake, TorchState, 'torch_state', qos.STATE)
    plan = fake.create_publisher(LayerPlan, 'layer_plan', qos.LATCHED)
    plan.publish(LayerPlan(layer=0, direction=1, path_length=1.0, active=True))
    assert ros.spin_until(lambda: states and states[-1].s == 0.0, 10.0)
    cmd = Commander(ros, fake, torch_speed=0.01)
    cmd.run(5 * WATCH_S)
    assert states[-1].commanded_speed == pytest.approx(0.01) and states[-1].moving
    assert ros.spin_until(lambda: states[-1].commanded_speed == 0.0, WATCH_S + SLACK_S)
    assert time.monotonic() - cmd.last >= WATCH_S - 0.02
    assert ros.spin_until(lambda: not states[-1].moving, 2.0)   # decelerated to rest
    s_stop = states[-1].s
    ros.spin_for(0.3)
    assert states[-1].s == pytest.approx(s_stop, abs=1e-6) and not states[-1].at_path_end
    # the next command moves it again
    cmd.run(2 * WATCH_S)
    assert states[-1].s > s_stop


def test_wire_feeder_stops_the_wire_when_commands_stop(ros):
    ros.make(WireFeedDriver, dict(WALL, control_rate=RATE))
    fake = ros.fake()
    feeds = _collect(fake, WireFeedState, 'wire_feed_state', qos.CONTROL)
    diags = _collect(fake, DiagnosticArray, 'diagnostics', qos.CONTROL)
    arc = fake.create_publisher(ArcState, 'arc_state', qos.LATCHED)
    arc.publish(ArcState(arc_on=True))
    cmd = Commander(ros, fake, wire_feed_rate=0.06)
    cmd.run(5 * WATCH_S)
    assert feeds[-1].applied == pytest.approx(0.06) and feeds[-1].arc_on

    def tripped():
        return [s for d in diags for s in d.status if 'watchdog' in s.message]
    assert not tripped()
    assert ros.spin_until(lambda: feeds[-1].applied == 0.0, WATCH_S + SLACK_S)
    assert time.monotonic() - cmd.last >= WATCH_S - 0.02
    assert feeds[-1].arc_on                          # the power source still says on
    assert ros.spin_until(tripped, 2.0)
    status = tripped()
    assert len(status) == 1 and status[0].level == DiagnosticStatus.ERROR
    assert status[0].message == ('watchdog: no process_command for %d periods with the arc '
                                 'on: wire stopped' % PERIODS)
    ros.spin_for(0.3)
    assert all(m.applied == 0.0 for m in feeds[-5:]) and len(tripped()) == 1
    cmd.run(2 * WATCH_S)                             # the next command feeds again
    assert feeds[-1].applied == pytest.approx(0.06)


def test_driven_nodes_leave_the_watchdog_to_cell_sim(ros):
    """Inside cell_sim (driven) the power source runs no watchdog of its own: the arc stays
    on without commands (cell_sim counts its periods and turns it off)."""
    power = ros.make(PowerSource, dict(WALL, control_rate=RATE), driven=True,
                     torch_state_source=lambda: (0.0, 1, 0.11, False))
    feeder = ros.make(WireFeedDriver, dict(WALL, control_rate=RATE), driven=True)
    fake = ros.fake()
    client = fake.create_client(SetBool, 'arc_enable')
    assert ros.spin_until(client.service_is_ready, 10.0)
    future = client.call_async(SetBool.Request(data=True))
    assert ros.spin_until(future.done, 10.0) and future.result().success
    feeder.on_command(ProcessCommand(wire_feed_rate=0.06, arc_on=True))
    ros.spin_for(5 * WATCH_S)
    assert power.arc_on and power.watchdog.trips == 0
    assert feeder.feed_for_period(True) == pytest.approx(0.06) and not feeder.stopped


def test_cell_sim_watchdog_turns_the_arc_off_after_its_periods(ros):
    """cell_sim's own watchdog (counted periods, free running, no controller): the arc goes
    off after `command_watchdog` periods, with the reason on arc_state and diagnostics."""
    from waam_sim_hw.cell_sim import CellSim
    cell = ros.make(CellSim, {'lockstep': False, 'command_watchdog': 3})
    for child in cell.children:
        ros.add(child)
    fake = ros.fake()
    states = _collect(fake, ArcState, 'arc_state', qos.LATCHED)
    diags = _collect(fake, DiagnosticArray, 'diagnostics', qos.CONTROL)
    plan = fake.create_publisher(LayerPlan, 'layer_plan', qos.LATCHED)
    assert ros.spin_until(lambda: plan.get_subscription_count() > 0, 10.0)
    plan.publish(LayerPlan(layer=0, direction=1, path_length=0.11, active=True,
                           build_id='wd'))
    assert ros.spin_until(lambda: cell.robot.layer_active, 10.0)
    client = fake.create_client(SetBool, 'arc_enable')
    assert ros.spin_until(client.service_is_ready, 10.0)
    future = client.call_async(SetBool.Request(data=True))
    assert ros.spin_until(future.done, 10.0) and future.result().success
    assert ros.spin_until(lambda: any(m.reason.startswith('watchdog') for m in states), 10.0)
    off = [m for m in states if m.reason.startswith('watchdog')][0]
    assert not off.arc_on
    assert off.reason == 'watchdog: no process_command for 3 periods with the arc on'
    assert ros.spin_until(lambda: any('watchdog' in s.message for d in diags
                                      for s in d.status), 5.0)
    assert cell.watchdog.trips == 1 and cell.power.watchdog.trips == 0

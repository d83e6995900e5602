"""The simulated hardware nodes, driven through their real topics by fake publishers."""
import pytest

pytest.importorskip('rclpy')
from std_srvs.srv import SetBool  # noqa: E402
from waam_common import qos  # noqa: E402
from waam_interfaces.msg import (ArcState, LayerPlan, LineProfile, ProcessCommand,  # noqa
                                 TorchState, WireFeedState)
from waam_scanner.line_scanner import LineScanner  # noqa: E402
from waam_sim_hw.power_source import PowerSource  # noqa: E402
from waam_sim_hw.robot_streaming import RobotStreaming  # noqa: E402
from waam_sim_hw.wire_feed_driver import WireFeedDriver  # noqa: E402

WALL = {'use_sim_time': False}


def _collect(fake, msg_type, topic, q):
    got = []
    fake.create_subscription(msg_type, topic, got.append, q)
    return got


def _command(v_t=0.0075, v_w=0.0635, arc=True, layer=0, direction=1):
    return ProcessCommand(torch_speed=v_t, wire_feed_rate=v_w, arc_on=arc, layer=layer,
                          direction=direction)


@pytest.mark.parametrize('commanded,applied,clipped', [
    (0.2, 0.1058, True),          # above the hardware bound
    (0.001, 0.0212, True),        # below it
    (0.05004, 0.0500, False),     # quantised to the 0.1 mm/s step
    (float('nan'), 0.0212, True),  # never passed on
])
def test_feeder_bounds_and_quantisation(ros, commanded, applied, clipped):
    ros.make(WireFeedDriver, dict(WALL, control_rate=50.0))
    fake = ros.fake()
    got = _collect(fake, WireFeedState, 'wire_feed_state', qos.CONTROL)
    cmd = fake.create_publisher(ProcessCommand, 'process_command', qos.CONTROL)
    arc = fake.create_publisher(ArcState, 'arc_state', qos.LATCHED)
    arc.publish(ArcState(arc_on=True))
    assert ros.spin_until(lambda: cmd.get_subscription_count() > 0, 10.0)
    cmd.publish(_command(v_w=commanded))

    def reported():  # a boundary closing a period in which the command was in force
        return [m for m in got if m.commanded == commanded or
                (m.commanded != m.commanded and commanded != commanded)]
    assert ros.spin_until(lambda: reported(), 10.0)
    assert reported()[0].applied == pytest.approx(applied, abs=1e-12)
    assert reported()[0].clipped == clipped


def test_robot_reaches_path_end_then_reverses(ros):
    # one command drives the whole layer: a watchdog far longer than the layer (test_watchdog.py
    # tests it)
    ros.make(RobotStreaming, dict(WALL, feedback_rate=250.0, runout_length=0.002,
                                  command_watchdog=10000))
    fake = ros.fake()
    states = _collect(fake, TorchState, 'torch_state', qos.STATE)
    plan = fake.create_publisher(LayerPlan, 'layer_plan', qos.LATCHED)
    cmd = fake.create_publisher(ProcessCommand, 'process_command', qos.CONTROL)
    plan.publish(LayerPlan(layer=0, direction=1, path_length=0.01, active=True))
    assert ros.spin_until(lambda: states and states[-1].s == 0.0, 10.0)
    cmd.publish(_command(v_t=0.02))
    assert ros.spin_until(lambda: states[-1].at_path_end, 10.0), states[-1]
    end = states[-1]
    assert end.s == pytest.approx(0.012, abs=1e-6) and not end.moving  # L + run-out
    assert max(m.commanded_speed for m in states) == pytest.approx(0.02)
    plan.publish(LayerPlan(layer=1, direction=-1, path_length=0.01, active=True))
    assert ros.spin_until(lambda: states[-1].layer == 1, 10.0)
    assert states[-1].s == pytest.approx(0.01) and states[-1].direction == -1
    cmd.publish(_command(v_t=0.02, layer=1, direction=-1))
    assert ros.spin_until(lambda: states[-1].at_path_end, 10.0)
    assert states[-1].s == pytest.approx(-0.002, abs=1e-6)
    # a non-finite setpoint is rejected, the robot holds
    n = len(states)
    cmd.publish(_command(v_t=float('nan'), layer=1))
    assert ros.spin_until(lambda: len(states) > n + 5, 10.0)


def _call(ros, client, on):
    assert ros.spin_until(client.service_is_ready, 10.0)
    future = client.call_async(SetBool.Request(data=on))
    assert ros.spin_until(future.done, 10.0)
    return future.result()


def test_power_source_refuses_arc_away_from_layer_start(ros):
    ros.make(PowerSource, WALL)
    fake = ros.fake()
    torch = fake.create_publisher(TorchState, 'torch_state', qos.STATE)
    arc_states = _collect(fake, ArcState, 'arc_state', qos.LATCHED)
    client = fake.create_client(SetBool, 'arc_enable')
    assert ros.spin_until(lambda: torch.get_subscription_count() > 0, 10.0)
    res = _call(ros, client, True)
    assert not res.success and 'no torch state' in res.message
    torch.publish(TorchState(s=0.05, direction=1, path_length=0.11, moving=True))
    ros.spin_for(0.2)
    res = _call(ros, client, True)
    assert not res.success and 'not at a layer start' in res.message
    torch.publish(TorchState(s=0.11, direction=-1, path_length=0.11, moving=False))
    ros.spin_for(0.2)
    res = _call(ros, client, True)
    assert res.success
    assert ros.spin_until(lambda: arc_states and arc_states[-1].arc_on, 5.0)
    assert _call(ros, client, False).success
    assert ros.spin_until(lambda: not arc_states[-1].arc_on, 5.0)


def test_power_source_refuses_arc_on_fault(ros):
    ros.make(PowerSource, dict(WALL, fault=True))
    fake = ros.fake()
    torch = fake.create_publisher(TorchState, 'torch_state', qos.STATE)
    client = fake.create_client(SetBool, 'arc_enable')
    assert ros.spin_until(lambda: torch.get_subscription_count() > 0, 10.0)
    torch.publish(TorchState(s=0.0, direction=1, path_length=0.11, moving=False))
    ros.spin_for(0.2)
    res = _call(ros, client, True)
    assert not res.success and res.message == 'fault active'


@pytest.mark.parametrize('direction,expected', [(1, 0.035), (-1, 0.065)])
def test_scanner_line_trails_the_torch(ros, direction, expected):
    ros.make(LineScanner, dict(WALL, rate=100.0, trailing_offset=0.015))
    fake = ros.fake()
    lines = _collect(fake, LineProfile, 'line_profile', qos.SENSOR)
    torch = fake.create_publisher(TorchState, 'torch_state', qos.STATE)
    assert ros.spin_until(lambda: torch.get_subscription_count() > 0, 10.0)
    torch.publish(TorchState(layer=3, s=0.05, direction=direction, moving=True, speed=0.0075))
    assert ros.spin_until(lambda: len(lines) >= 3, 10.0)
    line = lines[-1]
    assert line.s == pytest.approx(expected)
    assert line.torch_s == pytest.approx(0.05) and line.layer == 3
    assert len(line.y) == len(line.z) == 160

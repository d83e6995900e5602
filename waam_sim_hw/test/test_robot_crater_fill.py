"""The robot program's crater fill (robot_streaming, with fake publishers): at the path end
the torch stands for the plan's crater_fill_time, reporting it, whatever speed is
commanded; then it runs out and reports the path end. A plan asking for more than the
longest fill is refused."""
import math

import pytest

pytest.importorskip('rclpy')
from waam_interfaces.msg import LayerPlan, ProcessCommand  # noqa: E402

DT = 0.02


def _plan(**kw):
    return LayerPlan(build_id='cf', layer=0, n_layers=1, direction=1, path_length=0.03,
                     active=True, **kw)


def test_the_torch_stands_for_the_fill_then_runs_out(ros):
    from waam_sim_hw.robot_streaming import RobotStreaming
    robot = ros.make(RobotStreaming, {'use_sim_time': False})
    robot.on_plan(_plan(crater_fill_time=1.0, crater_fill_feed_ratio=0.5))
    go = ProcessCommand(torch_speed=0.01, wire_feed_rate=0.06, arc_on=True, layer=0)
    robot.on_command(go)
    steps = 0
    while not robot.in_crater_fill and steps < 10000:
        robot.advance(DT)
        steps += 1
    assert robot.in_crater_fill and not robot.layer_finished and not robot.in_runout
    s_end, standing = robot.s, 0
    while robot.in_crater_fill:
        robot.on_command(go)                # a command to move does not move it
        robot.advance(DT)
        standing += 1
        assert robot.s == s_end and robot.robot.speed == 0.0
    assert standing == pytest.approx(1.0 / DT, abs=1)
    assert robot.in_runout and not robot.layer_finished
    while robot.in_runout:
        robot.advance(DT)
    assert robot.layer_finished


def test_no_fill_runs_out_at_once(ros):
    from waam_sim_hw.robot_streaming import RobotStreaming
    robot = ros.make(RobotStreaming, {'use_sim_time': False})
    robot.on_plan(_plan())
    robot.on_command(ProcessCommand(torch_speed=0.01, wire_feed_rate=0.06, arc_on=True))
    for _ in range(10000):
        robot.advance(DT)
        assert not robot.in_crater_fill
        if robot.in_runout:
            break
    assert robot.in_runout


@pytest.mark.parametrize('bad', [dict(crater_fill_time=10.5), dict(crater_fill_time=math.nan),
                                 dict(crater_fill_time=1.0, crater_fill_feed_ratio=2.0)])
def test_a_plan_with_an_unreadable_fill_is_refused(ros, bad):
    from waam_sim_hw.robot_streaming import RobotStreaming
    robot = ros.make(RobotStreaming, {'use_sim_time': False})
    n = robot.refused_plans
    robot.on_plan(_plan(**bad))
    assert robot.refused_plans == n + 1 and not robot.layer_active

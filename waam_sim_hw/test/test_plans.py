"""Layer plans the cell refuses: unreadable fields (a NaN start time once crashed cell_sim)
and a plan of another build while one runs (a replay into a live graph), through the real
cell_sim and robot_streaming nodes with fake publishers."""
import math

import pytest

from waam_sim_hw.core.plans import crater_fill_problem, interpass_problem, plan_problem

pytest.importorskip('rclpy')
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from waam_common import qos  # noqa: E402
from waam_interfaces.msg import LayerPlan, TorchState  # noqa: E402


def test_plan_fields_are_checked():
    assert plan_problem(True, 0.0, 0.11, 1) == ''
    assert plan_problem(False, math.nan, math.nan, 0) == ''   # an end of build
    for args, word in (((True, math.nan, 0.11, 1), 'start_time'),
                       ((True, math.inf, 0.11, 1), 'start_time'),
                       ((True, -1.0, 0.11, 1), 'start_time'),
                       ((True, 0.0, math.nan, 1), 'path_length'),
                       ((True, 0.0, 11.0, 1), 'path_length'),
                       ((True, 0.0, 0.11, 0), 'direction')):
        assert word in plan_problem(*args)
    assert interpass_problem(0.0, 10.0, math.nan) == ''      # no wait: the deadline unread
    assert interpass_problem(250.0, 10.0, 310.0) == ''
    for args, word in (((math.nan, 10.0, 310.0), 'interpass_temperature'),
                       ((-5.0, 10.0, 310.0), 'interpass_temperature'),
                       ((1600.0, 10.0, 310.0), 'interpass_temperature'),
                       ((250.0, 10.0, 5.0), 'start_deadline'),
                       ((250.0, 10.0, math.inf), 'start_deadline'),
                       ((250.0, 10.0, 1e6), 'start_deadline')):
        assert word in interpass_problem(*args), args
    assert crater_fill_problem(0.0, math.nan) == '' and crater_fill_problem(10.0, 1.0) == ''
    for args, word in (((10.5, 1.0), 'crater_fill_time'), ((math.inf, 1.0), 'crater_fill_time'),
                       ((-0.1, 1.0), 'crater_fill_time'), ((2.0, 1.1), 'crater_fill_feed_ratio'),
                       ((2.0, math.nan), 'crater_fill_feed_ratio')):
        assert word in crater_fill_problem(*args), args


def _plan(build, layer=0, active=True, **kw):
    fields = dict(layer=layer, direction=1 if layer % 2 == 0 else -1, path_length=0.11,
                  active=active, build_id=build, n_layers=3)
    fields.update(kw)
    return LayerPlan(**fields)


def test_cell_sim_refuses_bad_plans_and_plans_of_another_build(ros):
    from waam_sim_hw.cell_sim import CellSim
    cell = ros.make(CellSim, {'lockstep': False})
    for child in cell.children:
        ros.add(child)
    fake = ros.fake()
    diags = []
    fake.create_subscription(DiagnosticArray, 'diagnostics', diags.append, qos.CONTROL)
    plan = fake.create_publisher(LayerPlan, 'layer_plan', qos.LATCHED)
    assert ros.spin_until(lambda: plan.get_subscription_count() > 0, 10.0)
    for bad in (dict(start_time=math.nan), dict(start_time=math.inf),
                dict(path_length=math.nan), dict(direction=0),
                dict(interpass_temperature=math.nan),
                dict(interpass_temperature=250.0, start_time=10.0, start_deadline=5.0),
                dict(crater_fill_time=11.0), dict(crater_fill_time=2.0,
                                                  crater_fill_feed_ratio=math.nan)):
        n = cell.refused_plans
        plan.publish(_plan('bad', **bad))
        assert ros.spin_until(lambda: cell.refused_plans > n, 10.0), bad
    assert cell.build_id is None and not cell.robot.layer_active
    assert ros.spin_until(lambda: any('layer plan refused: start_time' in s.message
                                      for d in diags for s in d.status), 10.0)
    # a build runs: layer 1 of it positions the torch at s = L
    plan.publish(_plan('mine', layer=0))
    assert ros.spin_until(lambda: cell.build_id == 'mine' and cell.robot.layer_active, 10.0)
    plan.publish(_plan('mine', layer=1))
    assert ros.spin_until(lambda: cell.robot.layer == 1, 10.0)
    # a second node plays an old build's plan (layer 0, a reset of the plant) into it
    other = ros.fake('replayer')
    replay = other.create_publisher(LayerPlan, 'layer_plan', qos.LATCHED)
    assert ros.spin_until(lambda: fake.count_publishers('layer_plan') == 2, 10.0)
    n = cell.refused_plans
    replay.publish(_plan('old', layer=0))
    assert ros.spin_until(lambda: cell.refused_plans > n, 10.0)
    assert cell.build_id == 'mine' and cell.robot.layer == 1
    n = cell.refused_plans
    replay.publish(_plan('old', active=False))          # nor may it end the build
    assert ros.spin_until(lambda: cell.refused_plans > n, 10.0)
    assert cell._build_active
    # the build ends; the next build's plan is taken
    plan.publish(_plan('mine', layer=1, active=False))
    assert ros.spin_until(lambda: not cell._build_active, 10.0)
    plan.publish(_plan('next', layer=0))
    assert ros.spin_until(lambda: cell.build_id == 'next' and cell.robot.layer == 0, 10.0)


def test_stand_alone_robot_refuses_a_plan_with_a_non_finite_path(ros):
    from waam_sim_hw.robot_streaming import RobotStreaming
    robot = ros.make(RobotStreaming, {'use_sim_time': False})
    fake = ros.fake()
    states = []
    fake.create_subscription(TorchState, 'torch_state', states.append, qos.STATE)
    plan = fake.create_publisher(LayerPlan, 'layer_plan', qos.LATCHED)
    assert ros.spin_until(lambda: plan.get_subscription_count() > 0, 10.0)
    plan.publish(_plan('a', path_length=math.nan))
    assert ros.spin_until(lambda: robot.refused_plans == 1, 10.0)
    assert robot.robot.params.length == pytest.approx(0.11) and not robot.layer_active
    plan.publish(_plan('a', layer=1))
    assert ros.spin_until(lambda: robot.layer_active and robot.layer == 1, 10.0)

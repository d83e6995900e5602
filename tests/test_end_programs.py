"""The start program through the graph: the sequencer learns it layer to layer from the
scanner's heights, carries it in the layer plan, and the controller applies it to the
commands it sends over the first millimetres of each layer, inside the box and the rate
limits."""
import os
import sys

import numpy as np
import pytest

rclpy = pytest.importorskip('rclpy')

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from test_faults import GraphRun  # noqa: E402
from test_graph_build import check_commands, read_bag  # noqa: E402


def test_the_sequencer_learns_the_start_program_and_the_controller_sends_it(tmp_path):
    from waam_common import qos
    from waam_controller.core.ends import start_multiplier
    from waam_controller.core.qp import ControllerConfig
    from waam_interfaces.msg import LayerPlan, ProcessCommand
    run = GraphRun(tmp_path, extra={'build_sequencer': {
        'end_program': 'learned', 'start_length': 0.008, 'end_learning_gain': 1.0,
        'crater_fill_time_max': 0.0}})      # the start program alone
    try:
        plans, cmds = {}, []
        run.node.create_subscription(LayerPlan, 'layer_plan',
                                     lambda m: plans.__setitem__(m.layer, m) if m.active
                                     else None, qos.LATCHED)
        sub = run.node.create_subscription(ProcessCommand, 'process_command', cmds.append,
                                           qos.CONTROL)
        assert run.spin_until(lambda: sub.get_publisher_count() > 0, 60.0)
        run.spin_until(lambda: False, 1.5)   # the publisher's side of the match completes
    except BaseException:
        run.close()
        raise
    run.build_and_close(build_id='ends', strategy='baseline', n_layers=4, dwell=5.0)
    assert sorted(plans) == [0, 1, 2, 3]
    # the first layer at each end starts from the parameter, the next learned from it
    assert plans[0].start_factor == plans[1].start_factor == 1.0
    assert all(p.start_length == pytest.approx(0.008) for p in plans.values())
    assert plans[2].start_factor != 1.0 and plans[3].start_factor != 1.0
    assert all(0.5 <= plans[i].start_factor <= 2.0 for i in (2, 3))
    assert abs(plans[2].start_factor - 1.0) <= 0.15 + 1e-12   # the change per layer
    cfg = ControllerConfig()
    for layer in (2, 3):
        lc = [c for c in cmds if c.layer == layer and c.arc_on]
        assert len(lc) > 20
        v = np.array([c.torch_speed for c in lc])
        w = np.array([c.wire_feed_rate for c in lc])
        # constant inputs but for the start program: u* times m(d) from the arc on, within
        # the rate limit of u* at the first period
        m0 = start_multiplier(0.0, plans[layer].start_factor, 0.008)
        u0, du = cfg.u_nominal[0], cfg.du_max[0]
        assert v[0] == pytest.approx(min(max(u0 * m0, u0 - du, cfg.u_min[0]), u0 + du,
                                         cfg.u_max[0]), rel=2e-2)
        assert v[0] != u0
        assert v[-1] == pytest.approx(cfg.u_nominal[0], rel=1e-12)
        assert np.all(w == cfg.u_nominal[1])
    for layer in range(4):
        v = np.array([cfg.u_nominal[0]] +
                     [c.torch_speed for c in cmds if c.layer == layer and c.arc_on])
        assert np.all((v >= cfg.u_min[0]) & (v <= cfg.u_max[0]))
        assert np.all(np.abs(np.diff(v)) <= cfg.du_max[0] + 1e-12)   # from u* on


def _fill_run(tmp_path, fill_time):
    from waam_common import qos
    from waam_interfaces.msg import ArcState, TorchState
    run = GraphRun(tmp_path, extra={'build_sequencer': {
        'end_program': 'fixed', 'crater_fill_time': fill_time, 'crater_fill_time_max': 10.0,
        'crater_fill_feed_ratio': 0.5}})
    torches, arcs = [], []
    run.node.create_subscription(TorchState, 'torch_state', torches.append, qos.STATE)
    run.node.create_subscription(ArcState, 'arc_state', arcs.append, qos.LATCHED)
    return run, torches, arcs


def _t(m):
    return m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec


def test_a_crater_fill_stands_the_torch_at_the_path_end_with_the_arc_on(tmp_path):
    """A fixed crater fill of 1.5 s: at each path end the torch stands with the arc on for
    that long (torch_state crater_fill), the controller commands v_T 0 and half the last
    v_W (at least v_W,min), then the robot runs out and the arc goes off."""
    from waam_controller.core.qp import ControllerConfig
    from waam_interfaces.msg import ProcessCommand
    run, torches, arcs = _fill_run(tmp_path, 1.5)
    run.build_and_close(build_id='fill', strategy='baseline', n_layers=2, dwell=5.0)
    topics = read_bag(run.bag)
    by_layer = check_commands(topics, 'baseline')
    cfg = ControllerConfig()
    for layer in (0, 1):
        fill = [m for m in by_layer[layer] if m.mode == ProcessCommand.MODE_CRATER_FILL]
        assert 13 <= len(fill) <= 17, len(fill)           # 1.5 s of 0.1 s periods
        assert all(m.torch_speed == 0.0 for m in fill)
        assert all(m.wire_feed_rate == pytest.approx(max(0.5 * cfg.u_nominal[1],
                                                         cfg.u_min[1])) for m in fill)
        standing = [m for _, m in topics['/torch_state'] if m.layer == layer and m.crater_fill]
        assert standing and _t(standing[-1]) - _t(standing[0]) == pytest.approx(1.5, abs=0.15)
        end = 0.11 if layer % 2 == 0 else 0.0
        assert all(abs(m.s - end) < 1e-6 and not m.moving for m in standing)
    assert [a.reason for _, a in topics['/arc_state'] if not a.arc_on][-1] in ('path end',
                                                                                 'arc off')


def test_the_arc_goes_off_when_the_controller_dies_mid_fill(tmp_path):
    """The controller killed while the torch stands for a 5 s crater fill: no command comes,
    the cell's watchdog turns the arc off within its periods, the goal is aborted."""
    run, torches, arcs = _fill_run(tmp_path, 5.0)
    try:
        result = run.send(build_id='fillkill', strategy='baseline', n_layers=2, dwell=5.0)
        assert run.spin_until(lambda: any(m.crater_fill for m in torches), 300.0), 'no fill'
        run.graph.kill('geometry_controller')
        killed = max(_t(m) for m in torches)
        assert run.spin_until(lambda: arcs and not arcs[-1].arc_on, 60.0), 'the arc stayed on'
        assert 'watchdog' in arcs[-1].reason, arcs[-1].reason
        # off before the fill would have ended: within the watchdog's 5 periods of sim time
        assert _t(arcs[-1]) - killed < 1.0, (_t(arcs[-1]), killed)
        assert run.spin_until(result.done, 60.0), 'the goal got no result'
        r = result.result()
        assert r.status == 6 and 'watchdog' in r.result.message, r.result.message
    finally:
        run.close()

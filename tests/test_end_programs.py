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


def test_the_sequencer_learns_the_start_program_and_the_controller_sends_it(tmp_path):
    from waam_common import qos
    from waam_controller.core.ends import start_multiplier
    from waam_controller.core.qp import ControllerConfig
    from waam_interfaces.msg import LayerPlan, ProcessCommand
    run = GraphRun(tmp_path, extra={'build_sequencer': {
        'end_program': 'learned', 'start_length': 0.008, 'end_learning_gain': 1.0}})
    try:
        plans, cmds = {}, []
        run.node.create_subscription(LayerPlan, 'layer_plan',
                                     lambda m: plans.__setitem__(m.layer, m) if m.active
                                     else None, qos.LATCHED)
        sub = run.node.create_subscription(ProcessCommand, 'process_command', cmds.append,
                                           qos.CONTROL)
        assert run.spin_until(lambda: sub.get_publisher_count() > 0, 60.0)
        run.spin_until(lambda: False, 1.5)   # the publisher's side of the match completes
        result = run.send(build_id='ends', strategy='baseline', n_layers=4, dwell=5.0)
        assert run.spin_until(result.done, 400.0)
        res = result.result().result
        assert res.success, res.message
    finally:
        run.close()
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

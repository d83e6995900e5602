"""The interpass wait through the graph: the sequencer starts each layer after the first
when the interpass reading at its start point is at or below T_ip (within the least and
the longest dwell), the cell's clock stands there, and the waits are those of the
in-process build on the same plant.  The same build's layer plans carry the installed
layer reference (each layer's target height moved toward the wall as laid)."""
import math
import os
import sys

import pytest

rclpy = pytest.importorskip('rclpy')

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from test_faults import GraphRun  # noqa: E402
from test_graph_build import read_bag  # noqa: E402

T_IP, LEAST, LONGEST = 350.0, 2.0, 200.0


def test_layers_start_when_their_start_point_has_cooled(tmp_path):
    from waam_sim_hw.core.build import run_open_loop_build
    from waam_sim_hw.core.plant import ThinWallPlant
    from waam_sim_hw.core.robot import SimRobot
    run = GraphRun(tmp_path, extra={'build_sequencer': {
        'interpass_temperature': T_IP, 'interpass_dwell': [LEAST, LONGEST]}})
    res = run.build_and_close(build_id='interpass', strategy='baseline', n_layers=3, dwell=5.0)
    layers = res.layers
    assert math.isnan(layers[0].dwell) and math.isnan(layers[0].start_temperature)
    inproc = run_open_loop_build(ThinWallPlant(), SimRobot(), n_layers=3,
                                 interpass=(T_IP, LEAST, LONGEST)).dwells
    print('dwells: graph %s, in process %s' % ([round(st.dwell, 1) for st in layers[1:]],
                                                inproc[:2]))
    for st, wait in zip(layers[1:], inproc):
        # the goal's fixed dwell (5 s) is not used; the wait ends on a cool enough reading
        assert LEAST + 10.0 < st.dwell < LONGEST, st.dwell
        assert st.start_temperature <= T_IP, st.start_temperature
        # the graph counts the dwell from the end of the robot's run-out, after the arc off
        assert abs(st.dwell - wait) <= 3.0, (st.dwell, wait)
    assert res.build_time > sum(st.dwell for st in layers[1:])
    msgs = read_bag(run.bag)
    readings = [(m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, m.temperature)
                for _, m in msgs.get('/interpass_temperature', [])]
    plans = {m.layer: m for _, m in msgs['/layer_plan'] if m.active}
    for layer in (1, 2):
        p = plans[layer]
        assert p.interpass_temperature == T_IP
        assert p.start_deadline - p.start_time == pytest.approx(LONGEST - LEAST, abs=0.11)
        until = plans[layer + 1].start_time if layer + 1 in plans else p.start_deadline
        mine = [(t, v) for t, v in readings if p.start_time - 1e-6 <= t < until - 1e-6]
        # one reading a second from start_time on; the layer started on the first cool one
        assert [v <= T_IP for _, v in mine] == [False] * (len(mine) - 1) + [True], mine
        assert [t for t, _ in mine] == pytest.approx(
            [p.start_time + k for k in range(len(mine))], abs=1e-6)
        assert mine[-1][1] == pytest.approx(layers[layer].start_temperature)
    # the installed layer_reference_gain: the plan moved by the wall's filtered median lag
    import numpy as np
    from waam_controller.core.targets import LayerPlanner, PreviousLayer, reference_offset
    from waam_tools.graph import config_path, read_node_params
    gain = read_node_params(config_path('waam_controller:build_sequencer.yaml'))[
        'layer_reference_gain']
    assert 0.0 < gain <= 1.0
    planner = LayerPlanner(length=plans[0].path_length, width=plans[0].target_width)
    np.testing.assert_allclose(plans[0].target_height, planner.target_height(0, plans[0].s))
    offset = 0.0
    for layer in (1, 2):
        p = plans[layer]
        offset = reference_offset(planner, layer, PreviousLayer(p.s, p.previous_height), gain,
                                  offset)
        assert offset != 0.0    # the constant-input wall does not lay the plan exactly
        np.testing.assert_allclose(p.target_height,
                                   planner.target_height(layer, p.s) - offset, atol=1e-12)

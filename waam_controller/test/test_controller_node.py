"""The geometry controller node through its real topics, with fake plan, boundaries,
torch state and predictions: each strategy's path, and the safety invariants when the
prediction is NaN, missing or stale."""
import math

import numpy as np
import pytest

pytest.importorskip('rclpy')
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from std_msgs.msg import Header  # noqa: E402
from waam_common import qos  # noqa: E402
from waam_common.stamps import to_stamp  # noqa: E402
from waam_controller.core.qp import ControllerConfig, OneStepQP  # noqa: E402
from waam_controller.geometry_controller import GeometryController  # noqa: E402
from waam_interfaces.msg import (ControlStep, LayerPlan, ModelPrediction,  # noqa: E402
                                 ProcessCommand, TorchState, WireFeedState)
from waam_model.core.loglog import LogLogModel  # noqa: E402

U_MIN, U_MAX = np.array([0.002, 0.0212]), np.array([0.015, 0.1058])
DU_MAX = np.array([0.002, 0.00423])
J = [[-0.079, 0.0069], [-0.46, 0.062]]  # m per m/s, about the plant's at u*


@pytest.fixture
def loglog_file(tmp_path):
    m = LogLogModel(alpha=[-0.33, 0.25, -4.9], beta=[-0.66, 0.75, -3.5])
    return str(m.save(str(tmp_path / 'loglog.json')))


class Rig:
    def __init__(self, ros, strategy, params):
        self.ros = ros
        self.node = ros.make(GeometryController, dict({'use_sim_time': False,
                                                       'prediction_timeout': 0.05}, **params))
        f = self.fake = ros.fake()
        self.cmds, self.steps, self.diags = [], [], []
        f.create_subscription(ProcessCommand, 'process_command', self.cmds.append, qos.CONTROL)
        f.create_subscription(ControlStep, 'control_step', self.steps.append, qos.CONTROL)
        f.create_subscription(DiagnosticArray, 'diagnostics', self.diags.append, qos.CONTROL)
        self.plan = f.create_publisher(LayerPlan, 'layer_plan', qos.LATCHED)
        self.wfs = f.create_publisher(WireFeedState, 'wire_feed_state', qos.CONTROL)
        self.torch = f.create_publisher(TorchState, 'torch_state', qos.STATE)
        self.pred = f.create_publisher(ModelPrediction, 'prediction', qos.CONTROL)
        assert ros.spin_until(lambda: self.wfs.get_subscription_count() > 0
                              and self.pred.get_subscription_count() > 0, 10.0)
        grid = np.linspace(0.0, 0.11, 221)
        self.plan.publish(LayerPlan(build_id='t', strategy=strategy, layer=0, n_layers=1,
                                    direction=1, path_length=0.11, target_width=0.0052,
                                    s=grid.tolist(), target_height=[0.0018] * 221,
                                    previous_height=[0.0] * 221, active=True))
        ros.spin_for(0.2)

    def period(self, k, ybar=None, applied=None, s=None, input_applied=(0.0, 0.0),
               horizon=(0, 0)):
        """Boundary of period k (and the prediction stamped t_k); return its command."""
        stamp = to_stamp(k * 0.1)
        self.torch.publish(TorchState(s=0.00075 * k if s is None else s, direction=1,
                                      path_length=0.11, moving=True))
        self.ros.spin_for(0.01)
        last = self.cmds[-1].wire_feed_rate if self.cmds else 0.0
        self.wfs.publish(WireFeedState(header=Header(stamp=stamp), period=k, arc_on=True,
                                       applied=last if applied is None else applied))
        if ybar is not None:
            self.pred.publish(ModelPrediction(header=Header(stamp=stamp), period=k, valid=True,
                                              free_response=ybar, jacobian=np.ravel(J),
                                              model_version=1, input_applied=input_applied,
                                              horizon=horizon))
        n, m = len(self.cmds), len(self.steps)
        assert self.ros.spin_until(lambda: len(self.cmds) > n and len(self.steps) > m, 5.0), \
            'no command'
        cmd = self.cmds[-1]
        assert cmd.header.stamp == stamp and cmd.period == k
        return cmd


def _check_invariants(cmds):
    u = np.array([[c.torch_speed, c.wire_feed_rate] for c in cmds])
    assert np.all(np.isfinite(u))
    assert np.all(u >= U_MIN - 1e-12) and np.all(u <= U_MAX + 1e-12)
    assert np.all(np.abs(np.diff(u, axis=0)) <= DU_MAX + 1e-12)


def test_baseline_answers_each_boundary_with_u_star(ros):
    rig = Rig(ros, 'baseline', {})
    for k in range(5):
        c = rig.period(k)
        assert (c.torch_speed, c.wire_feed_rate) == (0.0075, 0.0635) and c.mode == 0


def test_rnn_command_is_the_qp_solution(ros):
    rig = Rig(ros, 'rnn', {})
    qp = OneStepQP(ControllerConfig())
    u_prev = np.array([0.0075, 0.0635])
    for k in range(6):
        ybar = [0.0016 + 0.0001 * k, 0.0055]
        c = rig.period(k, ybar=ybar)
        step = rig.steps[-1]
        res = qp.solve(ybar, J, list(step.target), u_prev)
        assert res.ok
        assert [c.torch_speed, c.wire_feed_rate] == pytest.approx(list(res.u_next), abs=1e-9)
        assert step.qp_status == 'solved' and not step.fallback_reason
        assert c.header.frame_id == step.header.frame_id == 'waam_path'
        u_prev = np.array([c.torch_speed, c.wire_feed_rate])
    _check_invariants(rig.cmds)


@pytest.mark.parametrize('start, taken', [((0.003, 0.03), True), ((0.0005, 0.03), False),
                                          ((math.nan, 0.03), False)])
def test_layer_starts_from_the_input_of_the_period0_prediction(ros, start, taken):
    """Period 0 is solved about the input the prediction was made with (the prediction
    node's layer start input) when it lies in the input box; one outside it, or not
    finite, is not taken and the layer starts from u*."""
    rig = Rig(ros, 'rnn', {})
    qp = OneStepQP(ControllerConfig())
    c = rig.period(0, ybar=[0.0016, 0.0055], input_applied=start)
    u0 = np.array(start) if taken else np.array([0.0075, 0.0635])
    step = rig.steps[-1]
    assert list(step.input_previous) == pytest.approx(list(u0))
    res = qp.solve([0.0016, 0.0055], J, list(step.target), u0)
    assert [c.torch_speed, c.wire_feed_rate] == pytest.approx(list(res.u_next), abs=1e-9)
    c = rig.period(1, ybar=[0.0017, 0.0053])
    _check_invariants(rig.cmds)


@pytest.mark.parametrize('horizon', [(1, 1), (4, 9), (60000, 1)])
def test_dh_target_is_taken_where_the_torch_is_when_the_prediction_is_for(ros, horizon):
    """A prediction for N periods ahead is compared with dh* at s + N v_T T (N capped at
    the longest horizon a model may have, 50)."""
    rig = Rig(ros, 'rnn', {})
    rig.period(0, ybar=[0.0016, 0.0055], horizon=horizon)
    step = rig.steps[-1]
    n = min(horizon[0], 50)
    assert step.s_target == pytest.approx(min(step.s + n * 0.0075 * 0.1, 0.11), abs=1e-9)


def test_loglog_strategy_inverts_the_static_model(ros, loglog_file):
    rig = Rig(ros, 'loglog', {'loglog_path': loglog_file})
    for k in range(8):
        rig.period(k)
    _check_invariants(rig.cmds)
    assert rig.steps[-1].strategy == 'loglog' and not rig.steps[-1].fallback_reason


@pytest.mark.parametrize('fault', ['nan', 'inf', 'missing', 'late'])
def test_bad_or_missing_prediction_falls_back_safely(ros, fault):
    rig = Rig(ros, 'rnn', {})
    for k in range(3):
        rig.period(k, ybar=[0.0018, 0.0052])
    bad = {'nan': [math.nan, 0.0052], 'inf': [math.inf, -math.inf]}.get(fault)
    for k in range(3, 8):
        if fault == 'late':  # a prediction stamped for an older period only
            rig.pred.publish(ModelPrediction(header=Header(stamp=to_stamp((k - 3) * 0.1)),
                                             period=k - 3, valid=True,
                                             free_response=[0.0018, 0.0052],
                                             jacobian=np.ravel(J)))
        c = rig.period(k, ybar=bad)
        assert c.mode == ProcessCommand.MODE_FALLBACK_HOLD
        assert rig.steps[-1].fallback_reason
    _check_invariants(rig.cmds)
    held = rig.cmds[2]
    assert all((c.torch_speed, c.wire_feed_rate) == (held.torch_speed, held.wire_feed_rate)
               for c in rig.cmds[3:])
    assert ros.spin_until(lambda: rig.diags, 2.0)
    assert 'fallback' in rig.diags[-1].status[0].message
    assert sum(rig.node.fallbacks.values()) == 5


@pytest.mark.parametrize('announced', [True, False])
def test_period_zero_waits_longer_only_for_an_announced_model(ros, announced):
    """At period 0 the first boundary of a build may reach the prediction node late: with a
    live node that announced its model (latched active_model) the controller waits up to
    `first_prediction_timeout` for it; without one it falls back after `prediction_timeout`
    (the model is unavailable) and never waits for a prediction that cannot come."""
    from waam_interfaces.msg import ModelInfo
    rig = Rig(ros, 'rnn', {'first_prediction_timeout': 1.0})
    if announced:
        info = rig.fake.create_publisher(ModelInfo, 'active_model', qos.LATCHED)
        info.publish(ModelInfo(version=1, structure='rnn', size=16))
        assert ros.spin_until(rig.node.model_announced, 5.0)
    stamp = to_stamp(0.0)
    rig.torch.publish(TorchState(s=0.0, direction=1, path_length=0.11, moving=True))
    rig.wfs.publish(WireFeedState(header=Header(stamp=stamp), period=0, arc_on=True,
                                  applied=0.0635))
    ros.spin_for(0.3)  # well past prediction_timeout (0.05 s), within the first one
    rig.pred.publish(ModelPrediction(header=Header(stamp=stamp), period=0, valid=True,
                                     free_response=[0.0018, 0.0052], jacobian=np.ravel(J),
                                     model_version=1))
    assert ros.spin_until(lambda: rig.steps, 5.0)
    step = rig.steps[0]
    if announced:
        assert not step.fallback_reason and step.model_version == 1
    else:
        assert step.fallback_reason == 'model_unavailable'
    _check_invariants(rig.cmds)


@pytest.mark.parametrize('bad', [
    {'path_length': 0.0}, {'path_length': float('nan')}, {'s': []},
    {'previous_height': [0.0] * 5}, {'target_height': [float('inf')] * 221},
    {'direction': 3}, {'target_width': float('nan')},
    {'start_length': 0.06}, {'start_length': float('nan')}, {'start_length': -0.001},
    {'start_length': 0.008, 'start_factor': 5.0},
    {'start_length': 0.008, 'start_factor': float('inf')},
    {'crater_fill_time': 11.0}, {'crater_fill_time': float('nan')},
    {'crater_fill_time': -1.0}, {'crater_fill_time': 2.0, 'crater_fill_feed_ratio': 1.5},
    {'crater_fill_time': 2.0, 'crater_fill_feed_ratio': float('nan')}])
def test_hostile_layer_plan_is_refused_and_the_node_lives_on(ros, bad):
    rig = Rig(ros, 'rnn', {})
    grid = np.linspace(0.0, 0.11, 221)
    good = dict(build_id='t', strategy='rnn', layer=1, n_layers=2, direction=-1,
                path_length=0.11, target_width=0.0052, s=grid.tolist(),
                target_height=[0.0036] * 221, previous_height=[0.0018] * 221, active=True)
    rig.plan.publish(LayerPlan(**dict(good, **bad)))
    assert ros.spin_until(lambda: any('refused' in d.status[0].message for d in rig.diags), 5.0)
    assert rig.node.plan is None
    rig.wfs.publish(WireFeedState(header=Header(stamp=to_stamp(5.0)), layer=1, period=0,
                                  arc_on=True, applied=0.0635))
    ros.spin_for(0.3)
    assert not rig.cmds                      # nothing commanded on a refused plan
    rig.plan.publish(LayerPlan(**good))      # a good plan afterwards is used
    ros.spin_for(0.2)
    assert rig.node.plan is not None and rig.node.plan.layer == 1


@pytest.mark.parametrize('ratio, feed', [(0.5, 0.5 * 0.0635), (0.1, 0.0212)])
def test_the_crater_fill_stands_the_torch_at_a_bounded_feed(ros, ratio, feed):
    """While the robot reports the plan's crater fill, each boundary is answered with v_T
    0 and the fill's v_W: the ratio of the layer's last command, at least v_W,min, chosen
    once (it does not shrink period by period); no control step, no QP."""
    rig = Rig(ros, 'baseline', {})
    grid = np.linspace(0.0, 0.11, 221)
    rig.plan.publish(LayerPlan(build_id='t', strategy='baseline', layer=0, n_layers=1,
                               direction=1, path_length=0.11, target_width=0.0052,
                               s=grid.tolist(), target_height=[0.0018] * 221,
                               previous_height=[0.0] * 221, active=True,
                               crater_fill_time=2.0, crater_fill_feed_ratio=ratio))
    assert ros.spin_until(lambda: rig.node.plan is not None
                          and rig.node.plan.crater_fill_time == 2.0, 5.0)
    for k in range(3):
        assert rig.period(k).mode == ProcessCommand.MODE_NOMINAL
    steps = len(rig.steps)
    for k in range(3, 8):
        rig.torch.publish(TorchState(s=0.11, direction=1, path_length=0.11, moving=False,
                                     crater_fill=True))
        ros.spin_for(0.01)
        rig.wfs.publish(WireFeedState(header=Header(stamp=to_stamp(k * 0.1)), period=k,
                                      arc_on=True, applied=rig.cmds[-1].wire_feed_rate))
        n = len(rig.cmds)
        assert ros.spin_until(lambda: len(rig.cmds) > n, 5.0)
        c = rig.cmds[-1]
        assert c.mode == ProcessCommand.MODE_CRATER_FILL and c.period == k and c.arc_on
        assert c.torch_speed == 0.0 and c.wire_feed_rate == pytest.approx(feed, rel=1e-9)
    assert len(rig.steps) == steps


def test_height_only_model_gives_height_only_control(ros):
    rig = Rig(ros, 'rnn', {})
    for k in range(6):
        stamp = to_stamp(k * 0.1)
        rig.torch.publish(TorchState(s=0.00075 * k, direction=1, path_length=0.11,
                                     moving=True))
        last = rig.cmds[-1].wire_feed_rate if rig.cmds else 0.0635
        rig.wfs.publish(WireFeedState(header=Header(stamp=stamp), period=k, arc_on=True,
                                      applied=last))
        rig.pred.publish(ModelPrediction(
            header=Header(stamp=stamp), period=k, valid=True, model_version=1,
            free_response=[0.0015, math.nan], jacobian=[-0.2, 0.0, math.nan, math.nan],
            output_not_predicted=[False, True]))
        n = len(rig.cmds)
        assert ros.spin_until(lambda: len(rig.cmds) > n, 5.0)
    assert all(not s.fallback_reason for s in rig.steps)
    v_t = [c.torch_speed for c in rig.cmds]
    assert v_t[-1] < v_t[0]                                      # slows to lay more height
    assert all(c.wire_feed_rate == pytest.approx(0.0635) for c in rig.cmds)  # holds v_W
    _check_invariants(rig.cmds)


def test_observer_takes_the_scanner_measurement_into_the_qp(ros):
    from waam_interfaces.msg import BeadGeometry
    rig = Rig(ros, 'rnn', {'observer_gain': [0.5, 0.5]})
    geo = rig.fake.create_publisher(BeadGeometry, 'bead_geometry', qos.CONTROL)
    assert ros.spin_until(lambda: geo.get_subscription_count() > 0, 5.0)
    used = []
    for k in range(30):
        rig.period(k, ybar=[0.0018, 0.0052], s=0.00075 * k)
        used.append(rig.node.feedback.observer.d.copy())   # the correction of this tick
        if k >= 10:   # the bead laid 10 periods ago is 0.4 mm lower than the model said
            model = np.array(rig.steps[k - 10].predicted) - used[k - 10]
            geo.publish(BeadGeometry(layer=0, direction=1, s=rig.steps[k - 10].s_target,
                                     layer_height=model[0] - 0.0004, width=model[1],
                                     valid=True))
            ros.spin_for(0.02)
        if k == 15:   # hostile measurements are ignored
            geo.publish(BeadGeometry(layer=0, s=0.005, layer_height=math.nan, width=1e9,
                                     valid=True))
            geo.publish(BeadGeometry(layer=0, s=0.005, layer_height=1.0, valid=False))
    assert rig.node.feedback.observer.updates >= 15
    d = rig.node.feedback.observer.d
    assert d[0] == pytest.approx(-0.0004, abs=5e-5) and abs(d[1]) < 5e-5
    # the QP now sees the corrected (lower) free response and slows down to make it up
    assert rig.steps[-1].predicted[0] < 0.0018
    assert rig.cmds[-1].torch_speed < rig.cmds[5].torch_speed
    _check_invariants(rig.cmds)


@pytest.mark.parametrize('node_cls', ['geometry_controller', 'wire_feed_driver'])
def test_parameters_are_read_only_at_runtime_and_describe_their_ranges(ros, node_cls):
    """`ros2 param set` must not answer "successful" for a value the node never applies:
    every parameter is read at start-up, so every one is read-only afterwards."""
    from rclpy.parameter import Parameter
    if node_cls == 'geometry_controller':
        node = ros.make(GeometryController, {'use_sim_time': False})
        tries = [Parameter('strategy', value='bogus'), Parameter('weights', value=[1.0]),
                 Parameter('regularisation', value=[-1.0, 0.1]),
                 Parameter('input_min', value=[0.02, 0.2]), Parameter('step_size', value=0.5)]
        array = 'weights'
    else:
        from waam_sim_hw.wire_feed_driver import WireFeedDriver
        node = ros.make(WireFeedDriver, {'use_sim_time': False})
        tries = [Parameter('max_rate', value=0.05), Parameter('min_rate', value=0.5)]
        array = None
    before = {p.name: node.get_parameter(p.name).value for p in tries}
    for p in tries:
        res = node.set_parameters([p])[0]
        assert not res.successful and 'read-only' in res.reason
        assert node.get_parameter(p.name).value == before[p.name]
    for name in before:
        desc = node.describe_parameter(name)
        assert desc.read_only and desc.description
    if array:
        assert 'each element: [0.0, 1000000.0]' in node.describe_parameter(array) \
            .additional_constraints

"""The prediction node, driven by fake period boundaries and commands on its real topics:
one prediction per control period, stamped t_k, with ybar and J from the model, state reset
at arc on, and the active model version latched."""
import numpy as np
import pytest

pytest.importorskip('rclpy')
from waam_common import qos  # noqa: E402
from waam_common.stamps import to_stamp  # noqa: E402
from waam_interfaces.msg import (LayerPlan, ModelInfo, ModelPrediction,  # noqa: E402
                                 ProcessCommand, WireFeedState)
from waam_model.core.fastpath import OnlinePredictor  # noqa: E402
from waam_model.core.horizon import layer_input, predict_ahead, rise_horizon  # noqa: E402
from waam_model.core.io import save_model  # noqa: E402
from waam_model.core.models import make_model  # noqa: E402
from waam_model.rnn_prediction import RnnPrediction  # noqa: E402

NORM = {'u_mean': [0.0075, 0.0635], 'u_std': [0.003, 0.02],
        'y_mean': [0.0018, 0.0052], 'y_std': [0.0004, 0.0008]}


@pytest.fixture
def model_file(tmp_path):
    model = make_model('rnn', 8, norm=NORM, seed=3)
    return str(save_model(model, str(tmp_path / 'rnn8'), {'version': 7})), model


def _boundary(k, applied, arc=True, layer=0):
    return WireFeedState(layer=layer, period=k, applied=applied, commanded=applied,
                         arc_on=arc, header=_hdr(k))


def _hdr(k):
    from std_msgs.msg import Header
    return Header(stamp=to_stamp(k * 0.1))


@pytest.mark.parametrize('horizon', [(1, 1), (2, 5)])
def test_one_prediction_per_period_matching_the_model(ros, model_file, horizon):
    """(1, 1): the paper's one-step prediction; (2, 5): each output that many periods
    ahead with the input held, J its sensitivity (core.horizon.predict_ahead)."""
    path, model = model_file
    ros.make(RnnPrediction, {'use_sim_time': False, 'model_path': path,
                             'prediction_horizon': list(horizon),
                             'layer_start_input': 'nominal'})
    fake = ros.fake()
    preds, infos = [], []
    fake.create_subscription(ModelPrediction, 'prediction', preds.append, qos.CONTROL)
    fake.create_subscription(ModelInfo, 'active_model', infos.append, qos.LATCHED)
    cmd = fake.create_publisher(ProcessCommand, 'process_command', qos.CONTROL)
    wfs = fake.create_publisher(WireFeedState, 'wire_feed_state', qos.CONTROL)
    assert ros.spin_until(lambda: wfs.get_subscription_count() > 0 and infos, 10.0)
    assert infos[-1].version == 7 and infos[-1].structure == 'rnn' and infos[-1].size == 8
    ref = OnlinePredictor.from_model(model)
    u = [(0.0075, 0.0635), (0.006, 0.0635), (0.006, 0.07), (0.009, 0.05)]
    for k in range(4):
        if k > 0:  # the command of period k-1, then the boundary that closes it
            c = ProcessCommand(torch_speed=u[k][0], wire_feed_rate=u[k][1], arc_on=True,
                               period=k - 1, header=_hdr(k - 1))
            cmd.publish(c)
            ros.spin_for(0.05)
        wfs.publish(_boundary(k, u[k][1] if k > 0 else 0.0))
        assert ros.spin_until(lambda: len(preds) == k + 1, 5.0)
    for k, p in enumerate(preds):
        assert p.period == k and p.header.stamp == to_stamp(k * 0.1) and p.valid
        assert p.model_version == 7
        assert tuple(p.horizon) == horizon
        if k == 0:  # x_0 = 0 at arc on, u_{-1} = nominal input
            ref.reset()
            ybar, jac = predict_ahead(ref, np.array([0.0075, 0.0635]), None, horizon)
        else:
            ref.advance(np.array(u[k]))
            ybar, jac = predict_ahead(ref, np.array(u[k]), None, horizon)
        assert list(p.input_applied) == pytest.approx(list(u[k]) if k else [0.0075, 0.0635])
        assert list(p.free_response) == pytest.approx(list(ybar), rel=1e-9)
        assert list(p.jacobian) == pytest.approx(list(np.asarray(jac).ravel()), rel=1e-9)
    # arc off, then a new layer: the state is reset again
    wfs.publish(_boundary(5, 0.0, arc=False))
    wfs.publish(_boundary(0, 0.0, layer=1))
    assert ros.spin_until(lambda: len(preds) == 5, 5.0)
    assert list(preds[-1].free_response) == pytest.approx(list(preds[0].free_response))


def _plan(layer, dh, width=0.0052, length=0.11):
    s = np.linspace(0.0, length, 23)
    return LayerPlan(layer=layer, direction=1 if layer % 2 == 0 else -1, path_length=length,
                     target_width=width, s=s.tolist(),
                     target_height=np.full(23, (layer + 1) * 0.0018).tolist(),
                     previous_height=np.full(23, (layer + 1) * 0.0018 - dh).tolist(),
                     active=True)


def test_layer_starts_from_the_model_inverted_for_its_plan(ros, model_file):
    """layer_start_input 'model': period 0 is predicted about the constant input that the
    model says lays the plan's mean dh and w* (within the input box), the horizon found
    from the model's step response; without a plan of that layer, the nominal input."""
    path, model = model_file
    node = ros.make(RnnPrediction, {'use_sim_time': False, 'model_path': path,
                                    'prediction_horizon': [0, 0]})
    fake = ros.fake()
    preds = []
    fake.create_subscription(ModelPrediction, 'prediction', preds.append, qos.CONTROL)
    plans = fake.create_publisher(LayerPlan, 'layer_plan', qos.LATCHED)
    wfs = fake.create_publisher(WireFeedState, 'wire_feed_state', qos.CONTROL)
    assert ros.spin_until(lambda: wfs.get_subscription_count() > 0
                          and plans.get_subscription_count() > 0, 10.0)
    ref = OnlinePredictor.from_model(model)
    auto = rise_horizon(ref, [0.0075, 0.0635])
    wfs.publish(_boundary(0, 0.0, layer=0))          # no plan yet: nominal
    assert ros.spin_until(lambda: len(preds) == 1, 5.0)
    assert list(preds[0].input_applied) == pytest.approx([0.0075, 0.0635])
    assert tuple(preds[0].horizon) == auto and auto != (1, 1)
    wfs.publish(_boundary(9, 0.0, arc=False, layer=0))
    plans.publish(_plan(1, 0.0021))
    ros.spin_for(1.0)
    wfs.publish(_boundary(0, 0.0, layer=1))
    assert ros.spin_until(lambda: len(preds) == 2, 5.0)
    want = layer_input(ref, (0.0021, 0.0052), node.u_min, node.u_max, 0.11, 0.1,
                       fallback=node.u_nominal, regularisation=node.start_rho)
    got = np.array(preds[1].input_applied)
    assert got == pytest.approx(want, rel=1e-6)
    assert np.all(got >= node.u_min) and np.all(got <= node.u_max)
    assert not np.allclose(got, [0.0075, 0.0635])
    ref.reset()
    ybar, _ = predict_ahead(ref, got, None, auto)
    assert list(preds[1].free_response) == pytest.approx(list(ybar), rel=1e-9)


def test_bad_horizon_and_bounds_stop_the_node_naming_them(ros, model_file):
    from waam_common.params import ParameterError
    path, _ = model_file
    with pytest.raises(Exception, match='prediction_horizon'):
        ros.make(RnnPrediction, {'use_sim_time': False, 'model_path': path,
                                 'prediction_horizon': [3, 99]})
    with pytest.raises(ParameterError, match='input_min'):
        ros.make(RnnPrediction, {'use_sim_time': False, 'model_path': path,
                                 'input_min': [0.02, 0.0212]})


def test_missing_model_file_publishes_nothing_and_keeps_running(ros, tmp_path):
    node = ros.make(RnnPrediction, {'use_sim_time': False,
                                    'model_path': str(tmp_path / 'none.pt')})
    fake = ros.fake()
    preds = []
    fake.create_subscription(ModelPrediction, 'prediction', preds.append, qos.CONTROL)
    wfs = fake.create_publisher(WireFeedState, 'wire_feed_state', qos.CONTROL)
    assert ros.spin_until(lambda: wfs.get_subscription_count() > 0, 10.0)
    wfs.publish(_boundary(0, 0.0))
    ros.spin_for(0.3)
    assert preds == [] and node.predictor is None


@pytest.mark.parametrize('command_late_by, expected_speed', [(0.005, 0.006), (0.5, 0.0075)])
def test_boundary_before_its_command_waits_for_it(ros, model_file, command_late_by,
                                                  expected_speed):
    """The command of period k-1 and the boundary of period k come on different topics, so
    the boundary can come first: the node waits up to `command_wait` for the command and
    advances with it; a command later than that is taken as lost (the hardware held the
    previous speed), and the prediction still goes out."""
    path, _ = model_file
    node = ros.make(RnnPrediction, {'use_sim_time': False, 'model_path': path,
                                    'command_wait': 0.1})
    fake = ros.fake()
    preds = []
    fake.create_subscription(ModelPrediction, 'prediction', preds.append, qos.CONTROL)
    cmd = fake.create_publisher(ProcessCommand, 'process_command', qos.CONTROL)
    wfs = fake.create_publisher(WireFeedState, 'wire_feed_state', qos.CONTROL)
    assert ros.spin_until(lambda: wfs.get_subscription_count() > 0
                          and cmd.get_subscription_count() > 0, 10.0)
    wfs.publish(_boundary(0, 0.0))
    assert ros.spin_until(lambda: len(preds) == 1, 5.0)
    wfs.publish(_boundary(1, 0.0635))           # before the command of period 0
    ros.spin_for(command_late_by)
    cmd.publish(ProcessCommand(torch_speed=0.006, wire_feed_rate=0.0635, arc_on=True,
                               period=0, header=_hdr(0)))
    assert ros.spin_until(lambda: len(preds) == 2, 5.0)
    assert preds[1].period == 1
    assert list(preds[1].input_applied) == pytest.approx([expected_speed, 0.0635])
    assert node.held_inputs == (0 if expected_speed == 0.006 else 1)

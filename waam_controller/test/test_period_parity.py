"""The geometry_controller node and the ROS-free control period decide alike.

The node is driven through its real topics (fake plan, torch state, boundaries, predictions
and bead geometry); `core.period.ControlPeriod` gets the same inputs directly. Over two
layers (a layer start in each direction, one with a start input the prediction node chose,
one with a start input outside the box that must be ignored) every command, every control
step and every record of the measurement feedback must be the same, with the feedback on
and off and with the one-step and a longer prediction horizon; with the feedback on, the
plans also carry a start program (a faster start, then a slower one), which both apply
to the command sent and not to the law's own decision."""
import numpy as np
import pytest

pytest.importorskip('rclpy')
from std_msgs.msg import Header  # noqa: E402
from waam_common import qos  # noqa: E402
from waam_common.stamps import to_stamp  # noqa: E402
from waam_controller.core.ends import plan_start_program  # noqa: E402
from waam_controller.core.feedback import LayerFeedback  # noqa: E402
from waam_controller.core.period import ControlPeriod  # noqa: E402
from waam_controller.core.strategies import make_strategy  # noqa: E402
from waam_controller.core.targets import increment_target, PreviousLayer  # noqa: E402
from waam_controller.geometry_controller import GeometryController  # noqa: E402
from waam_interfaces.msg import (BeadGeometry, ControlStep, LayerPlan,  # noqa: E402
                                 ModelPrediction, ProcessCommand, TorchState, WireFeedState)

L = 0.11
GRID = np.linspace(0.0, L, 221)
J = np.array([[-0.079, 0.0069], [-0.46, 0.062]])   # m per m/s, about the plant's at u*
PERIODS = 30
#: s, the longest wait for one message to be taken (a reliable sample lost on the wire of a
#: loaded machine is sent again at the writer's next heartbeat, 3 s later)
WAIT_S = 20.0


def plans():
    rng = np.random.default_rng(3)
    bumpy = 0.0018 + 0.0003 * np.sin(GRID * 90.0) + 0.0001 * rng.standard_normal(GRID.size)
    return [dict(layer=0, direction=1, target_height=np.full(GRID.size, 0.0018),
                 previous_height=np.zeros(GRID.size), start_input=(0.0082, 0.0601),
                 start_program=(1.6, 0.004)),
            dict(layer=1, direction=-1, target_height=np.full(GRID.size, 0.0036),
                 previous_height=bumpy, start_input=(0.5, 0.5),   # outside the box
                 start_program=(0.7, 0.006))]


@pytest.mark.parametrize('feedback', [False, True], ids=['no-feedback', 'feedback'])
@pytest.mark.parametrize('horizon', [1, 4], ids=['one-step', 'step-response'])
def test_node_and_core_give_the_same_commands_and_records(ros, feedback, horizon):
    params = {'use_sim_time': False, 'strategy': 'rnn', 'prediction_timeout': 5.0,
              'first_prediction_timeout': 5.0}
    if feedback:
        params['observer_gain'] = [0.4, 0.6]
    node = ros.make(GeometryController, params)
    f = ros.fake()
    cmds, steps = [], []
    f.create_subscription(ProcessCommand, 'process_command', cmds.append, qos.CONTROL)
    f.create_subscription(ControlStep, 'control_step', steps.append, qos.CONTROL)
    plan_pub = f.create_publisher(LayerPlan, 'layer_plan', qos.LATCHED)
    wfs = f.create_publisher(WireFeedState, 'wire_feed_state', qos.CONTROL)
    torch = f.create_publisher(TorchState, 'torch_state', qos.STATE)
    pred = f.create_publisher(ModelPrediction, 'prediction', qos.CONTROL)
    geo = f.create_publisher(BeadGeometry, 'bead_geometry', qos.CONTROL)
    assert ros.spin_until(lambda: wfs.get_subscription_count() > 0
                          and pred.get_subscription_count() > 0
                          and geo.get_subscription_count() > 0
                          and torch.get_subscription_count() > 0, 10.0)

    cfg = node.config
    core = ControlPeriod(cfg, node.period)
    fb = LayerFeedback(node.fb_config, L) if feedback else None
    rng = np.random.default_rng(7)
    t = 0.0
    programmed = 0
    for p in plans():
        layer, direction = p['layer'], p['direction']
        factor, length = p['start_program'] if feedback else (1.0, 0.0)
        plan_pub.publish(LayerPlan(build_id='parity', strategy='rnn', layer=layer, n_layers=2,
                                   direction=direction, path_length=L, target_width=0.0052,
                                   s=GRID.tolist(), target_height=p['target_height'].tolist(),
                                   previous_height=p['previous_height'].tolist(),
                                   start_factor=factor, start_length=length, active=True))
        assert ros.spin_until(lambda: node.plan is not None and node.plan.layer == layer, WAIT_S)
        # the core: the same layer start
        prev = PreviousLayer(GRID, p['previous_height'], substrate=layer == 0)
        th = p['target_height']

        def target(s, prev=prev, th=th):
            return np.array([increment_target(np.interp(s, GRID, th), prev.at(s),
                                              cfg.dh_max_target), 0.0052])
        if fb is not None:
            if layer > 0:
                fb.finish_layer()
            fb.start_layer(direction, learn=False)
        core.start_layer(make_strategy('rnn', cfg), direction, L, target,
                         cfg.u_nominal, fb, plan_start_program(direction, factor, length))
        s = 0.0 if direction > 0 else L
        for k in range(PERIODS):
            stamp = to_stamp(t)
            t_ns = int(round(t * 1e9))
            # the torch state and, with feedback, a measurement behind the torch
            torch.publish(TorchState(s=s, direction=direction, path_length=L, moving=True))
            assert ros.spin_until(lambda: node.torch is not None and node.torch.s == s, WAIT_S)
            if fb is not None and k >= 3:
                s_m = s - direction * 0.004
                y_m = (0.0018 + 2e-4 * rng.standard_normal(), 0.0052 + 2e-4 *
                       rng.standard_normal())
                n = len(node.feedback._meas)
                geo.publish(BeadGeometry(header=Header(stamp=stamp), layer=layer, s=s_m,
                                         layer_height=y_m[0], width=y_m[1], valid=True))
                assert ros.spin_until(lambda: len(node.feedback._meas) > n, WAIT_S)
                fb.measure(s_m, y_m)
            ybar = [0.0018 + 3e-4 * rng.standard_normal(), 0.0052 + 4e-4 * rng.standard_normal()]
            jac = J * (1.0 + 0.1 * rng.standard_normal((2, 2)))
            u_pred = p['start_input'] if k == 0 else (0.0, 0.0)
            applied = None if k == 0 or not cmds else cmds[-1].wire_feed_rate * (
                1.0 - 0.02 * rng.random())
            # the prediction first (kept by its stamp), then the boundary that starts period k
            pred.publish(ModelPrediction(header=Header(stamp=stamp), period=k, valid=True,
                                         free_response=ybar, jacobian=jac.ravel().tolist(),
                                         model_version=1, input_applied=list(u_pred),
                                         horizon=[horizon, horizon]))
            assert ros.spin_until(lambda: t_ns in node._predictions, WAIT_S)
            n = len(cmds)
            wfs.publish(WireFeedState(header=Header(stamp=stamp), period=k, arc_on=True,
                                      layer=layer, applied=0.0 if applied is None else applied))
            assert ros.spin_until(lambda: len(cmds) > n and len(steps) > n, WAIT_S), 'no command'
            cmd, step = cmds[-1], steps[-1]
            res = core.step(k, s, (np.array(ybar), jac), horizon,
                            applied_wire_feed=0.0 if applied is None else applied,
                            prediction_input=np.array(u_pred), now=t)
            programmed += int(not np.array_equal(res.sent, res.u))
            assert (cmd.torch_speed, cmd.wire_feed_rate) == (float(res.sent[0]),
                                                             float(res.sent[1])), \
                (layer, k, list(step.input_previous), res.u_prev.tolist(),
                 step.fallback_reason, res.out.reason.value)
            assert step.s_target == res.s_target, (layer, k)
            assert list(step.input_previous) == [float(v) for v in res.u_prev], (layer, k)
            assert list(step.input) == [float(v) for v in res.sent], (layer, k)
            assert list(step.target) == [float(v) for v in res.out.y_target], (layer, k)
            assert list(step.predicted) == [float(v) for v in res.out.predicted_y], (layer, k)
            assert step.fallback_reason == ('' if not res.fell_back
                                            else res.out.reason.value), (layer, k)
            if k == 0:
                if layer == 0:   # the prediction node's start input, in the box: taken
                    assert np.allclose(res.u_prev, p['start_input'])
                else:            # outside the box: the layer's own start
                    assert np.allclose(res.u_prev, cfg.u_nominal)
            s = min(max(s + direction * cmd.torch_speed * 0.1, 0.0), L)
            t += 0.1
        if fb is not None:
            got = [(a, tuple(b), tuple(c)) for a, b, c in node.feedback._rec]
            want = [(a, tuple(b), tuple(c)) for a, b, c in fb._rec]
            assert got == want and len(want) >= PERIODS - 1, (len(got), len(want))
    assert not any(s.fallback_reason for s in steps), [s.fallback_reason for s in steps]
    # the start programs changed the first commands of both layers, and only with them
    assert (programmed >= 4) if feedback else (programmed == 0), programmed

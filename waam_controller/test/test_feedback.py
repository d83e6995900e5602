"""Measurement feedback: in-layer observer, path feed-forward, dropped outputs (no ROS)."""
import numpy as np
import pytest

from waam_controller.core.feedback import FeedbackConfig, InLayerObserver, LayerFeedback
from waam_controller.core.qp import ControllerConfig
from waam_controller.core.strategies import make_strategy, TickContext

L = 0.11


def test_config_is_validated_naming_the_field():
    FeedbackConfig(observer_gain=(0.1, 0.2), feedforward_gain=0.5).validate()
    for kw, name in (({'observer_gain': (1.5, 0.0)}, 'observer_gain'),
                     ({'observer_gain': (0.1,)}, 'observer_gain'),
                     ({'max_correction': (0.0, 1e-3)}, 'max_correction'),
                     ({'feedforward_gain': float('nan')}, 'feedforward_gain'),
                     ({'feedforward_resolution': -1.0}, 'feedforward_resolution')):
        with pytest.raises(ValueError, match=name):
            FeedbackConfig(**kw).validate()
    assert not FeedbackConfig().active


def test_observer_estimates_the_model_error_at_the_measured_position():
    obs = InLayerObserver((0.2, 0.2), (0.002, 0.003))
    obs.reset_layer(-1)
    s = np.linspace(L, 0.0, 200)              # a return pass: s runs back
    model = np.column_stack([0.0018 + 1e-4 * np.sin(40 * s), np.full(200, 0.0052)])
    true = model + [0.0003, -0.0005]          # the plant lays 0.3 mm more, 0.5 mm narrower
    for k in range(200):
        obs.record(s[k], model[k])
        lag = k - 20                          # the scanner trails 20 periods behind
        if lag >= 0:
            assert obs.measure(s[lag], true[lag])
    np.testing.assert_allclose(obs.d, [0.0003, -0.0005], atol=1e-8)
    # not yet printed, NaN and non-finite positions are ignored
    assert not obs.measure(-0.01, true[0])
    assert not obs.measure(0.05, [np.nan, 0.005])
    assert not obs.measure(float('inf'), true[0])
    np.testing.assert_allclose(obs.d, [0.0003, -0.0005], atol=1e-8)


def test_observer_correction_is_bounded_whatever_the_measurement():
    obs = InLayerObserver((1.0, 1.0), (0.001, 0.002))
    obs.reset_layer(1)
    obs.record(0.01, [0.0018, 0.0052])
    obs.record(0.02, [0.0018, 0.0052])
    obs.measure(0.015, [1e3, -1e3])
    np.testing.assert_allclose(obs.d, [0.001, -0.002])


def _loop(fb, n_layers, bias_fn, gain_J=-0.2):
    """A toy layer loop: the plant lays model + bias(s); the controller steers v_T."""
    cfg = ControllerConfig()
    strat = make_strategy('rnn', cfg)
    errors = []
    for layer in range(n_layers):
        d = 1 if layer % 2 == 0 else -1
        fb.start_layer(d, learn=True)
        u = np.array(cfg.u_nominal)
        strat.reset_layer(u)
        s = 0.0 if d > 0 else L
        laid = []
        for k in range(400):
            if (d > 0 and s >= L) or (d < 0 and s <= 0.0):
                break
            s_next = min(max(s + d * u[0] * 0.1, 0.0), L)
            ybar = np.array([0.0018 + gain_J * 1e-3 * (u[0] * 1e3 - 7.5), 0.0052])
            J = np.array([[gain_J, 0.0], [0.0, 0.01]])
            corr = fb.correction(s_next)
            out = strat.step(TickContext(u_prev=u, y_target=np.array([0.0018, 0.0052]),
                                         prediction=(ybar + corr, J)))
            y_model = out.predicted_y - corr
            fb.record(s_next, y_model, corr)
            y_true = y_model + bias_fn(s_next)
            laid.append((s_next, y_true))
            if k >= 20:
                fb.measure(*laid[k - 20])
            u, s = out.u, s_next
        for sm, ym in laid[-20:]:      # the tail, scanned after arc off
            fb.measure(sm, ym)
        errors.append(np.mean([abs(y[0] - 0.0018) for _, y in laid]))
        fb.finish_layer()
    return errors


def test_observer_makes_the_loop_offset_free():
    def bias(s):
        return np.array([0.0004, 0.0])
    with_obs = _loop(LayerFeedback(FeedbackConfig(observer_gain=(0.2, 0.2)), L), 2, bias)
    without = _loop(LayerFeedback(FeedbackConfig(observer_gain=(1e-9, 0.0)), L), 2, bias)
    assert without[-1] > 0.00035          # the model's 0.4 mm error stays
    assert with_obs[-1] < 0.5 * without[-1]


def test_feedforward_learns_a_repeated_end_error_and_the_share_improves():
    def bias(s):                          # 0.5 mm too low within 10 mm of the s = L end
        return np.array([-0.0005 if s > L - 0.01 else 0.0, 0.0])
    fb = LayerFeedback(FeedbackConfig(observer_gain=(0.0, 0.0), feedforward_gain=0.7), L)
    errors = _loop(fb, 8, bias)
    assert np.mean(errors[-2:]) < 0.5 * np.mean(errors[:2])   # each direction
    later = [h for h in fb.history if 'previous' in h]
    assert later and sum(h['used'][0] < h['previous'][0] for h in later) / len(later) >= 0.8
    end = fb.feedforward.at(1, L - 0.005)
    assert end[0] < -0.0003 and abs(fb.feedforward.at(1, 0.05)[0]) < 1e-4


def test_an_output_the_model_does_not_predict_is_dropped_from_the_qp():
    cfg = ControllerConfig()
    strat = make_strategy('rnn', cfg)
    u = np.array(cfg.u_nominal)
    strat.reset_layer(u)
    J = np.array([[-0.2, 0.0], [np.nan, np.nan]])       # height-only, v_W not identified
    ybar = np.array([0.0015, np.nan])
    out = strat.step(TickContext(u_prev=u, y_target=np.array([0.0018, 0.0052]),
                                 prediction=(ybar, J), predicted_outputs=(True, False)))
    assert out.reason.value == 'ok'
    assert out.u[0] < u[0] and out.u[1] == pytest.approx(u[1])  # slows down, holds v_W
    # without the flag the NaN width is a bad prediction: fallback, still a safe command
    strat.reset_layer(u)
    out = strat.step(TickContext(u_prev=u, y_target=np.array([0.0018, 0.0052]),
                                 prediction=(ybar, J)))
    assert out.reason.value != 'ok' and np.all(np.isfinite(out.u))
    # a NaN in the output it claims to predict is refused too
    strat.reset_layer(u)
    out = strat.step(TickContext(u_prev=u, y_target=np.array([0.0018, 0.0052]),
                                 prediction=(np.array([np.nan, 0.005]), J),
                                 predicted_outputs=(True, False)))
    assert out.reason.value != 'ok'

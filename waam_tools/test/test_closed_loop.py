"""In-process closed-loop builds (core.closed_loop) and the `waam offline` tool."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from waam_tools.core.closed_loop import model_loop_response, simulate_build
from waam_controller.core.qp import ControllerConfig, NODE_PARAMS
from waam_tools.offline import sweep_points
from waam_model.core.io import load_model
from waam_model.core.loglog import LogLogModel
from waam_model.defaults import DEFAULT_LOGLOG, DEFAULT_RNN, resolve

CFG = ControllerConfig()


@pytest.fixture(scope='module')
def models():
    model, _ = load_model(resolve('', DEFAULT_RNN))
    return model, LogLogModel.load(resolve('', DEFAULT_LOGLOG))


def _check_commands(result, cfg=CFG):
    """Every applied input within the box and the rate limit of its predecessor."""
    u_min, u_max, du_max = (np.asarray(x) for x in (cfg.u_min, cfg.u_max, cfg.du_max))
    for tr in result.layers:
        assert np.all(tr.u >= u_min - 1e-12) and np.all(tr.u <= u_max + 1e-12)
        prev = np.vstack([np.asarray(cfg.u_nominal)[None, :], tr.u[:-1]])
        assert np.all(np.abs(tr.u - prev) <= du_max + 1e-12)


def test_baseline_holds_the_nominal_input_and_the_wall_grows(models):
    res = simulate_build('baseline', n_layers=3)
    assert len(res.layers) == len(res.stats) == len(res.heights) == 3
    for tr in res.layers:
        assert np.allclose(tr.u, CFG.u_nominal)
    mids = [float(np.median(h)) for h in res.heights]
    assert mids[0] == pytest.approx(1.8e-3, rel=0.15)
    assert mids[0] < mids[1] < mids[2]
    assert all(np.isfinite(st.height_sd) and st.height_sd > 0 for st in res.stats)


def test_rnn_moves_the_input_within_the_limits_and_predicts(models):
    model, loglog = models
    res = simulate_build('rnn', model=model, loglog=loglog, n_layers=3)
    _check_commands(res)
    moved = np.concatenate([np.abs(tr.u[:, 0] - CFG.u_nominal[0]) for tr in res.layers])
    assert moved.max() > 1e-4  # the QP acts: it does not hold u*
    for tr in res.layers:
        assert np.all(np.isfinite(tr.predicted))
        # the model predicts the laid layer height to well within a millimetre
        assert np.nanmean(np.abs(tr.predicted[:, 0] - tr.y[:, 0])) < 5e-4
    assert res.reasons.get('ok', 0) == sum(len(tr.u) for tr in res.layers)


def test_model_start_input_and_horizon_stay_within_the_limits(models):
    """start_input 'model': every layer starts from the model inverted for its mean
    targets (a different input from u*, inside the box, the first command within the rate
    limit of it); horizon (0, 0) from the model; every command within bounds and rates."""
    from waam_model.core.fastpath import OnlinePredictor
    from waam_model.core.horizon import layer_input
    model, loglog = models
    # a weak pull towards u* (0.01): the start input moves visibly from it
    res = simulate_build('rnn', model=model, loglog=loglog, n_layers=2, horizon=(0, 0),
                         start_input='model', start_regularisation=0.01)
    u_min, u_max, du_max = (np.asarray(x) for x in (CFG.u_min, CFG.u_max, CFG.du_max))
    u0 = layer_input(OnlinePredictor.from_model(model), (0.0018, 0.0052), u_min, u_max,
                     0.11, 0.1, regularisation=0.01)
    assert not np.allclose(u0, CFG.u_nominal, rtol=0.05)
    first = res.layers[0].u[0]
    assert np.all(np.abs(first - u0) <= du_max + 1e-12)
    for tr in res.layers:
        assert np.all(tr.u >= u_min - 1e-12) and np.all(tr.u <= u_max + 1e-12)
        assert np.all(np.abs(np.diff(tr.u, axis=0)) <= du_max + 1e-12)
    assert res.reasons.get('ok', 0) == sum(len(tr.u) for tr in res.layers)
    with pytest.raises(ValueError, match='start_input'):
        simulate_build('rnn', model=model, n_layers=1, start_input='zero')
    with pytest.raises(ValueError, match='horizon'):
        simulate_build('rnn', model=model, n_layers=1, horizon=(1, 99))


def test_parameters_change_the_result(models):
    model, loglog = models
    a = simulate_build('rnn', ControllerConfig(alpha=0.3), model=model, n_layers=2)
    b = simulate_build('rnn', ControllerConfig(alpha=0.05), model=model, n_layers=2)
    step_a = np.abs(np.diff(a.layers[1].u[:, 0])).max()
    step_b = np.abs(np.diff(b.layers[1].u[:, 0])).max()
    assert step_b < step_a


def test_rnn_adaptive_fine_tunes_a_copy_between_layers(models):
    model, loglog = models
    before = [p.detach().clone() for p in model.parameters()]
    res = simulate_build('rnn_adaptive', model=model, loglog=loglog, n_layers=3,
                         finetune_options={'epochs': 20})
    assert [x['layer'] for x in res.finetune] == [0, 1]
    assert all(np.isfinite(x['err_old']) for x in res.finetune)
    # every accepted update but the last is judged on the layer after it
    for x in res.finetune:
        if x['accepted'] and x['layer'] < 1:
            assert np.isfinite(x['next_layer_mse_old']) and np.isfinite(x['next_layer_mse_new'])
            assert x['next_layer_improved'] == (x['next_layer_mse_new'] < x['next_layer_mse_old'])
    for p, q in zip(before, model.parameters()):
        assert np.array_equal(p.numpy(), q.detach().numpy())
    _check_commands(res)


def test_strategies_that_need_a_model_refuse_to_run_without_one():
    with pytest.raises(ValueError, match='needs a model'):
        simulate_build('rnn', n_layers=1)


def test_sweep_points_product_and_errors():
    pts = sweep_points(['weights=1,0.3'], ["step_size=0.3;0.1", "regularisation=0.01,0.1;0.1,0.1"],
                       NODE_PARAMS)
    assert len(pts) == 4
    assert all(p['weights'] == [1, 0.3] for p in pts)
    assert {p['step_size'] for p in pts} == {0.3, 0.1}
    cfg = ControllerConfig.from_node_params(pts[0])
    assert cfg.weights == (1.0, 0.3)
    with pytest.raises(ValueError, match="unknown parameter 'lambda'"):
        sweep_points(['lambda=1'], [], NODE_PARAMS)
    with pytest.raises(ValueError, match='NAME=VALUE'):
        sweep_points(['weights'], [], NODE_PARAMS)


def test_node_params_map_onto_the_config():
    cfg = ControllerConfig.from_node_params({
        'regularisation': [0.1, 0.01], 'step_size': 0.2, 'vpd_band': [0.0, 0.0],
        'strategy': 'rnn', 'max_layer_height_target': 0.003})
    assert cfg.lam == (0.1, 0.01) and cfg.alpha == 0.2 and cfg.vpd_band is None
    assert cfg.dh_max_target == 0.003
    assert ControllerConfig.from_node_params({'vpd_band': [7.0, 11.0]}).vpd_band == (7.0, 11.0)


def _waam(*args):
    return subprocess.run([sys.executable, '-m', 'waam_tools.cli', *args],
                          capture_output=True, text=True, timeout=600)


def test_offline_command_table_and_json(tmp_path):
    out = tmp_path / 'offline.json'
    r = _waam('offline', '--strategies', 'baseline,rnn', '--layers', '2',
              '--sweep', 'step_size=0.3;0.1', '--json', str(out), '--sensitivity-every', '10')
    assert r.returncode == 0, r.stderr
    assert 'height EX' in r.stdout and 'step_size=0.1' in r.stdout
    assert "as the plant's own" in r.stdout
    doc = json.loads(out.read_text())
    got = [(x['strategy'], x['parameters'].get('step_size')) for x in doc['results']]
    assert got == [('baseline', 0.3), ('rnn', 0.3), ('rnn', 0.1)]
    sds = [x['summary']['mean_height_sd'] for x in doc['results'] if x['strategy'] == 'rnn']
    assert sds[0] != sds[1]
    loops = [x['model_loop'] for x in doc['results']]
    assert loops[0] is None and all(x['settling_time_s'] > 0 for x in loops[1:])
    assert 'loop settle s' in r.stdout
    sens = [x['sensitivity'] for x in doc['results']]
    assert sens[0] is None and all(x['periods'] > 0 and 0.0 <= x['dh/v_W'] <= 1.0
                                   for x in sens[1:])


def test_offline_command_rejects_bad_input(capsys):
    """Each refused before any build, exit 2, the message naming what is wrong (run in
    this process: the job's own argument checks, as `waam offline` runs them)."""
    from waam_tools.cli import make_parser

    def offline(*argv):
        args = make_parser().parse_args(['offline', *argv, '--layers', '1'])
        code = args.func(args)
        return code, capsys.readouterr().err

    code, err = offline('--strategies', 'baseline,pid')
    assert code == 2 and 'pid' in err
    code, err = offline('--sensitivity-every', '-1')
    assert code == 2 and '--sensitivity-every' in err
    code, err = offline('--set', 'step_size=2.0')
    assert code == 2 and 'alpha' in err
    code, err = offline('--set', 'gain=2.0')
    assert code == 2 and "unknown parameter 'gain'" in err
    for bad, name in (('prediction_horizon=1,99', 'prediction_horizon'),
                      ('prediction_horizon=0.5,1', 'prediction_horizon'),
                      ('layer_start_input=zero', 'layer_start_input'),
                      ('layer_start_regularisation=-1', 'layer_start_regularisation'),
                      ('layer_reference_gain=1.5', 'layer_reference_gain'),
                      ('model_adapter.scope=weights', "model_adapter parameter 'scope'"),
                      ('model_adapter.regularisation=-1', "parameter 'regularisation'"),
                      ('model_adapter.n_layers=0.5', "parameter 'n_layers'")):
        code, err = offline('--set', bad)
        assert code == 2 and name in err, (bad, err)


def test_layer_reference_moves_the_target_by_the_walls_lag():
    """With reference_gain 1 layer 1's dh* is the plan's less the constant-input wall's
    median lag after layer 0, wherever neither is clipped; with 0 it is the plan's."""
    from waam_controller.core.targets import LayerPlanner
    plan, wall = (simulate_build('baseline', CFG, n_layers=2, reference_gain=g)
                  for g in (0.0, 1.0))
    planner = LayerPlanner(length=float(plan.s_grid[-1]), width=CFG.target[1])
    lag = float(np.median(planner.target_height(0, plan.s_grid) - plan.heights[0]))
    assert abs(lag) > 1e-5
    np.testing.assert_array_equal(plan.layers[0].target, wall.layers[0].target)
    a, b = plan.layers[1].target[:, 0], wall.layers[1].target[:, 0]
    free = (a > 0) & (a < CFG.dh_max_target) & (b > 0) & (b < CFG.dh_max_target)
    assert free.sum() > 0.9 * a.size
    np.testing.assert_allclose(a[free] - b[free], lag, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match='gain'):
        simulate_build('baseline', CFG, n_layers=1, reference_gain=-0.5)


def test_model_loop_response_tells_ringing_from_damping(models):
    """Against the shipped RNN alone (no plant in the loop) the paper's regularisation
    with the full step (alpha = 1) overshoots back and forth; a heavy regularisation
    (Lambda = I) barely moves. Both stay in the box and the rate limits, and a baseline
    has no model loop. (The shipped model: crossings 4, swing 0.90 mm/s against 0 and
    0.03 mm/s.)"""
    model, _ = models
    paper = model_loop_response('rnn', ControllerConfig(alpha=1.0), model)
    damped = model_loop_response('rnn', ControllerConfig(lam=(1.0, 1.0)), model)
    for r in (paper, damped):
        assert r.u.shape == r.predicted.shape == (150, 2)
        assert np.all(r.u >= np.asarray(CFG.u_min) - 1e-12)
        assert np.all(r.u <= np.asarray(CFG.u_max) + 1e-12)
        steps = np.abs(np.diff(np.vstack([np.asarray(CFG.u_nominal)[None], r.u]), axis=0))
        assert np.all(steps <= np.asarray(CFG.du_max) + 1e-12)
    assert paper.crossings >= 3 and damped.crossings == 0
    assert paper.swing > 4 * damped.swing
    assert damped.settling_time < paper.settling_time
    with pytest.raises(ValueError, match='uses no model'):
        model_loop_response('baseline', CFG, model)


def test_tuned_parameter_folder_keeps_the_paper_table(models):
    """config/tuned/geometry_controller.yaml (for --params-dir) is the paper's file with the
    one setting its Table does not give, W = diag(1, 2): a valid configuration that, in a
    25-layer build in process with the shipped RNN, keeps every layer's mean width within
    7 mm (W = I: 12 layers beyond it, up to 7.7 mm for w* = 5.2 mm) and lowers both SDs
    (seed 0: height 0.285 against 0.313 mm, width 0.205 against 0.374 mm)."""
    from waam_tools.graph import config_path, read_node_params
    paper = read_node_params(config_path('waam_controller:geometry_controller.yaml'))
    tuned_path = config_path('waam_controller:geometry_controller.yaml',
                             os.path.join(os.path.dirname(config_path(
                                 'waam_controller:geometry_controller.yaml')), 'tuned'))
    assert tuned_path.endswith(os.path.join('tuned', 'geometry_controller.yaml'))
    tuned = read_node_params(tuned_path)
    assert set(tuned) == set(paper)
    assert {k for k in paper if tuned[k] != paper[k]} == {'weights'}
    assert tuned['weights'] == [1.0, 2.0] and paper['weights'] == [1.0, 1.0]
    model, _ = models
    runs = {name: simulate_build('rnn', ControllerConfig.from_node_params(p).validate(),
                                 model=model, n_layers=25, seed=0)
            for name, p in (('paper', paper), ('tuned', tuned))}
    widths = {name: np.array([st.mean_width for st in r.stats]) for name, r in runs.items()}
    assert np.sum(widths['paper'] > 0.007) >= 5
    assert np.all(widths['tuned'] < 0.007)
    sd = {name: r.summary for name, r in runs.items()}
    assert sd['tuned']['mean_width_sd'] < 0.7 * sd['paper']['mean_width_sd']
    assert sd['tuned']['mean_height_sd'] < sd['paper']['mean_height_sd']


def test_height_only_model_of_lab_walls_moves_only_the_torch_within_limits():
    """A model trained on walls with a constant wire feed and no width (as a lab's data
    often are) runs the closed loop: v_W is held, v_T moves within bounds and rate limits."""
    from waam_model.core import compute_normalisation, make_model, train
    from waam_model.core.context import derive_context, PAPER_INPUTS
    from waam_model.core.dataset import make_synthetic
    seqs = make_synthetic(n_seq=8, n_steps=40, seed=2, n_builds=2)
    for q in seqs:
        q.u[:, 1] = 0.0677
        q.y[:, 1] = np.nan
    derive_context(seqs)
    inputs = PAPER_INPUTS + ('prev_dh', 'direction')
    model = make_model('rnn', 4, compute_normalisation(seqs, inputs), seed=0, inputs=inputs)
    train(model, seqs, None, epochs=30, progress=False)
    cfg = ControllerConfig()
    res = simulate_build('rnn', cfg, model=model, n_layers=2, seed=0, dwell=5.0)
    assert sum(v for k, v in res.reasons.items() if k != 'ok') == 0
    u = np.concatenate([tr.u for tr in res.layers])
    assert np.all(u[:, 1] == cfg.u_nominal[1])                      # v_W held
    assert np.ptp(u[:, 0]) > 1e-4                                   # v_T moves
    assert np.all(u >= np.array(cfg.u_min) - 1e-12) and np.all(u <= np.array(cfg.u_max) + 1e-12)
    for tr in res.layers:
        assert np.all(np.abs(np.diff(tr.u, axis=0)) <= np.array(cfg.du_max) + 1e-12)


def test_end_programs_are_applied_within_the_limits_and_learned_between_layers(models):
    """A fixed start program speeds the first millimetres within the box and the rate
    limit; a crater fill holds the arc at the path end (build time), raising the stop end;
    'learned' moves each end's parameters within their ranges and per-layer limits."""
    from waam_controller.core.ends import EndProgramConfig
    model, loglog = models
    off = simulate_build('rnn', model=model, loglog=loglog, n_layers=3)
    fixed = simulate_build('rnn', model=model, loglog=loglog, n_layers=3,
                           ends=EndProgramConfig(mode='fixed', start_factor=1.5,
                                                 crater_fill_time=1.0))
    u_min, u_max, du = (np.asarray(x) for x in (CFG.u_min, CFG.u_max, CFG.du_max))
    for a, b in zip(off.layers, fixed.layers):
        assert np.all(b.u >= u_min - 1e-12) and np.all(b.u <= u_max + 1e-12)
        assert np.all(np.abs(np.diff(b.u, axis=0)) <= du + 1e-12)
    # the first layer starts on the same substrate: its first command 1.5 times as fast,
    # within the rate limit of the layer's start input (u*)
    assert fixed.layers[0].u[0, 0] == pytest.approx(min(1.5 * off.layers[0].u[0, 0],
                                                        CFG.u_nominal[0] + du[0]))
    assert fixed.layers[0].u[0, 0] > off.layers[0].u[0, 0]
    # constant inputs: the layers take as long; three crater fills of 1 s add 3 s
    base = simulate_build('baseline', n_layers=3)
    filled = simulate_build('baseline', n_layers=3,
                            ends=EndProgramConfig(mode='fixed', crater_fill_time=1.0))
    assert filled.build_time == pytest.approx(base.build_time + 3.0, abs=1e-6)
    # layer 0 stops at s = L: the crater fill raises that end
    s = off.s_grid
    end = s >= s[-1] - 0.005
    assert fixed.heights[0][end].mean() > off.heights[0][end].mean() + 2e-4
    assert [e['crater_fill_time'] for e in fixed.ends] == [1.0, 1.0, 1.0]
    learned = simulate_build('baseline', n_layers=6,
                             ends=EndProgramConfig(mode='learned', gain=1.0))
    cfg = EndProgramConfig()
    for prev, e in zip(learned.ends, learned.ends[1:]):
        assert 0.0 <= e['crater_fill_time'] <= cfg.crater_fill_time_max
        assert cfg.start_factor_range[0] <= e['start_factor'] <= cfg.start_factor_range[1]
    moved = [e['update']['end%d' % j] for e in learned.ends for j in (0, 1)
             if 'update' in e and 'end%d' % j in e['update']]
    assert any(m.get('start_factor', 1.0) != 1.0 for m in moved)
    assert any(m.get('crater_fill_time_s', 0.0) > 0.0 for m in moved)


def test_interpass_waits_for_the_start_point_to_cool(models):
    res = simulate_build('baseline', n_layers=4, interpass=(300.0, 10.0, 200.0))
    fixed = simulate_build('baseline', n_layers=4, dwell=45.0)
    assert res.build_time != pytest.approx(fixed.build_time)
    assert res.build_time >= fixed.build_time - 3 * 45.0 + 3 * 10.0 - 1e-6


def test_the_plants_sensitivity_is_recorded_beside_the_models(models):
    """Every 10th period of an RNN build records the J the QP acted on and the plant's own
    finite-difference sensitivity, taken on copies: the build is the same as without."""
    from waam_tools.core.closed_loop import sensitivity_agreement
    model = models[0]
    plain = simulate_build('rnn', model=model, n_layers=2)
    res = simulate_build('rnn', model=model, n_layers=2, sensitivity_every=10)
    assert plain.summary == res.summary
    assert not plain.sensitivity and len(res.sensitivity) >= 8
    assert {r['layer'] for r in res.sensitivity} == {0, 1}
    assert all(r['k'] % 10 == 0 for r in res.sensitivity)
    share = sensitivity_agreement(res.sensitivity)
    assert share['periods'] == len(res.sensitivity)
    # the plant lays more with more wire and less with faster travel
    assert share['plant_prior/dh/v_W'] == 1.0 and share['plant_prior/dh/v_T'] == 1.0
    assert share['dh/v_W'] == 1.0 and share['dh/v_T'] == 1.0
    # a model with its sensitivities negated disagrees everywhere it agreed
    flipped = [dict(r, model=-r['model']) for r in res.sensitivity]
    neg = sensitivity_agreement(flipped)
    for key in ('dh/v_T', 'dh/v_W', 'w/v_T', 'w/v_W'):
        assert neg[key] == pytest.approx(1.0 - share[key]), key
    assert set(sensitivity_agreement(res.sensitivity, identified=(True, False))) \
        == {'periods', 'dh/v_T', 'w/v_T', 'plant_prior/dh/v_T', 'plant_prior/w/v_T'}
    with pytest.raises(ValueError, match='sensitivity_every'):
        simulate_build('rnn', model=model, n_layers=1, sensitivity_every=-1)

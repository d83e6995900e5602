"""Context inputs, constant and missing channels, sample basis and lab-data training."""
import argparse
import json
import math
import re

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
import torch

from waam_model.core import (compute_normalisation, load_model, make_model, OnlinePredictor,
                             read_csv, Sequence, train)
from waam_model.core.basis import detect_basis, resample_to_period
from waam_model.core.context import (check_inputs, ContextTracker, derive_context,
                                     input_matrix, PAPER_INPUTS)
from waam_model.core.dataset import make_synthetic, write_csv
from waam_tools.train import add_train_parser

torch.set_num_threads(1)


def _layers(n_layers=4, n=30, vw_const=None, seed=0):
    """A build of n_layers back-and-forth layers of the synthetic plant (10 Hz samples)."""
    seqs = make_synthetic(n_seq=n_layers, n_steps=n, seed=seed, n_builds=1)
    if vw_const is not None:
        for q in seqs:
            q.u[:, 1] = vw_const
    return seqs


def test_derive_context_previous_layers_and_path_geometry():
    seqs = _layers(3)
    derive_context(seqs, path_length=0.2)
    q0, q1, q2 = seqs
    assert np.all(np.isnan(q0.context['prev_dh'])) and np.all(np.isnan(q1.context['prev2_dh']))
    # layer 1's prev_dh is layer 0's dh at the same s
    order = np.argsort(q0.s)
    expect = np.interp(q1.s, q0.s[order], q0.y[order, 0])
    np.testing.assert_allclose(q1.context['prev_dh'], expect)
    np.testing.assert_allclose(q2.context['prev_v_T'],
                               np.interp(q2.s, np.sort(q1.s), q1.u[np.argsort(q1.s), 0]))
    assert q1.direction == -1
    np.testing.assert_allclose(q1.context['dist_start'], 0.2 - q1.s)
    np.testing.assert_allclose(q1.context['dist_start'] + q1.context['dist_end'], 0.2)
    assert set(q2.context['direction']) == {1.0} and set(q2.context['layer']) == {2.0}
    z = input_matrix(q2, PAPER_INPUTS + ('prev_dh', 'layer'))
    assert z.shape == (len(q2), 4) and np.all(z[:, 3] == 2.0)


def test_tracker_gives_the_training_context_online():
    seqs = _layers(3)
    derive_context(seqs, path_length=0.2)
    q1, q2 = seqs[1], seqs[2]
    names = PAPER_INPUTS + ('prev_dh', 'prev2_dh', 'prev_v_T', 'dist_start', 'dist_end',
                            'direction', 'layer', 'temperature')
    tr = ContextTracker(names)
    tr.start_layer(2, 1, 0.2, (q1.s, q1.y[:, 0], q1.u[:, 0]),
                   (seqs[0].s, seqs[0].y[:, 0], seqs[0].u[:, 0]))
    tr.set_temperature(350.0)
    for k in (0, 7, len(q2) - 1):
        v = tr.vector(q2.s[k])
        expect = input_matrix(q2, names)[k, 2:-1]
        np.testing.assert_allclose(v[:-1], expect)
        assert v[-1] == 350.0
    tr.set_temperature(float('nan'))
    assert math.isnan(tr.vector(0.01)[-1])
    with pytest.raises(ValueError, match='start with v_T'):
        check_inputs(['v_W', 'v_T'])
    with pytest.raises(ValueError, match='unknown'):
        check_inputs(['v_T', 'v_W', 'humidity'])


def test_constant_input_and_missing_output_are_not_identified():
    seqs = _layers(6, vw_const=0.0677)
    for q in seqs:
        q.y[:, 1] = np.nan
    norm = compute_normalisation(seqs)
    assert norm['u_active'] == [1.0, 0.0] and norm['u_std'][1] == 1.0
    assert norm['y_active'] == [1.0, 0.0]
    m = make_model('rnn', 4, norm, seed=0)
    train(m, seqs[:4], seqs[4:], epochs=20, progress=False)
    assert m.identified == [True, False] and m.outputs_active == (True, False)
    p = OnlinePredictor.from_model(m)
    p.reset()
    y0, J = p.predict([0.008, 0.0677])
    y1, _ = p.predict([0.008, 0.0677 * 1.001])
    assert np.all(J[:, 1] == 0.0)           # no sensitivity to the constant feed
    assert np.array_equal(y0, y1)           # and a changed feed changes nothing


def _torch_prediction(model, z_prev, z_seq):
    """(ybar, J wrt v_T, v_W) of the torch model after free-running z_prev, predicting z_seq."""
    m = model.double()
    state = m.initial_state(1)
    with torch.no_grad():
        for z in z_prev:
            _, state = m.step(torch.as_tensor(z[None]), state)
    z = torch.as_tensor(z_seq[None]).clone().requires_grad_(True)
    y, _ = m.step(z, state)
    J = np.stack([torch.autograd.grad(y[0, j], z, retain_graph=True)[0][0, :2].numpy()
                  for j in range(2)])
    return y[0].detach().numpy(), J


@settings(max_examples=12, deadline=None)
@given(structure=st.sampled_from(['rnn', 'gru', 'lstm', 'narx']),
       spread=st.sampled_from([0.0, 1e-12, 1e-6, 1e-2]),
       level=st.floats(0.01, 0.2))
def test_fast_path_agrees_with_torch_on_constant_and_near_constant_channels(
        structure, spread, level):
    seqs = _layers(4, n=20, seed=3)
    rng = np.random.default_rng(0)
    for q in seqs:
        q.u[:, 1] = level * (1.0 + spread * rng.standard_normal(len(q)))
    derive_context(seqs)
    inputs = PAPER_INPUTS + ('prev_dh', 'direction')
    model = make_model(structure, 3, compute_normalisation(seqs, inputs), seed=1, inputs=inputs)
    train(model, seqs, None, epochs=5, progress=False)
    q = seqs[2]
    z = input_matrix(q, inputs)
    ref = model.copy()
    y_ref, J_ref = _torch_prediction(ref, z[:10], z[10])
    p = OnlinePredictor.from_model(model)
    p.reset()
    for k in range(10):
        p.advance(z[k, :2], z[k, 2:])
    y_np, J_np = p.predict(z[10, :2], z[10, 2:])
    np.testing.assert_allclose(y_np, y_ref, atol=1e-9)
    np.testing.assert_allclose(J_np, J_ref, atol=1e-7, rtol=1e-6)


def test_segment_rows_are_detected_and_resampled():
    seqs = []
    for layer in range(2):
        d = 1 if layer % 2 == 0 else -1
        s = (np.arange(48) + 0.5) * 0.1 / 48
        s = s if d > 0 else s[::-1]
        vt = np.where(np.arange(48) % 7 < 3, 0.003, 0.017)
        u = np.column_stack([vt, np.full(48, 0.0677)])
        y = np.column_stack([np.full(48, 0.0015), np.full(48, np.nan)])
        seqs.append(Sequence('b', layer, d, s, u, y))
    kind, step = detect_basis(seqs)
    assert kind == 'distance' and step == pytest.approx(0.1 / 48)
    out = resample_to_period(seqs, step)
    q = out[0]
    assert detect_basis(out)[0] == 'time'
    # each segment keeps exactly one measurement, at about its centre
    assert int(np.isfinite(q.y[:, 0]).sum()) == 48
    slow = int(round(step / (0.003 * 0.1)))
    assert len(q) == sum(max(1, int(round(step / (v * 0.1)))) for v in seqs[0].u[:, 0])
    assert slow == 7 and np.all(np.diff(out[1].s) < 0)   # the return pass runs back
    bad = [Sequence('b', 0, 1, np.cumsum(np.random.default_rng(1).uniform(1e-4, 3e-3, 40)),
                    np.column_stack([np.full(40, 0.01), np.full(40, 0.06)]),
                    np.full((40, 2), 0.002))]
    with pytest.raises(ValueError, match='--sample-basis'):
        detect_basis(bad)


def _run_train(argv):
    p = argparse.ArgumentParser(prog='waam')
    add_train_parser(p.add_subparsers(dest='command', required=True))
    args = p.parse_args([str(a) for a in argv])
    return args.func(args)


def _lab_csv(path, n_builds=2, n_layers=8, speed_exponent=0.5):
    """Per-segment walls as a lab logs them: constant v_W, no width, dh anti-correlated
    with the previous layer's at the same place (and with v_T as its power
    ``-speed_exponent``)."""
    rng = np.random.default_rng(5)
    rows = ['build,layer,direction,s,v_T,v_W,dh,w']
    for b in range(1, n_builds + 1):
        prev = np.full(24, 0.0015)
        for layer in range(n_layers):
            d = 1 if layer % 2 == 0 else -1
            s = (np.arange(24) + 0.5) * 0.1 / 24
            vt = rng.choice([0.004, 0.008, 0.014], 24)
            dh = 0.0015 * (0.008 / vt) ** speed_exponent - 0.5 * (prev - 0.0015) \
                + 1e-4 * rng.standard_normal(24)
            order = np.arange(24) if d > 0 else np.arange(24)[::-1]
            for i in order:
                cell = '' if layer == 0 else repr(float(dh[i]))
                rows.append(f'{b},{layer},{d},{float(s[i])!r},{float(vt[i])!r},0.0677333,{cell},')
            prev = dh
    path.write_text('\ufeff' + '\n'.join(rows) + '\n')   # as Excel saves it
    return path


def test_train_on_lab_walls_warns_and_says_so_in_the_metadata(tmp_path, capsys):
    csv = _lab_csv(tmp_path / 'walls.csv')
    out, js = tmp_path / 'out', tmp_path / 'train.json'
    assert _run_train(['train', csv, '--out', out, '--epochs', 60, '--size', 4,
                       '--test-builds', '2', '--no-progress', '--json', js,
                       '--model-inputs', 'context']) == 0
    cap = capsys.readouterr()
    assert 'path segments' in cap.out and 'prev_dh' in cap.out
    assert 'v_W does not vary' in cap.err and 'no measurement of w' in cap.err
    model, meta = load_model(out / 'rnn4.pt')
    assert meta['identified']['v_W'] is False and meta['identified']['v_T'] is True
    assert meta['outputs'] == ['dh'] and meta['inputs'][:2] == ['v_T', 'v_W']
    assert meta['sample_basis']['resampled_from']['kind'] == 'distance'
    rep = json.loads(js.read_text())
    assert rep['split']['test_builds'] == ['2'] and rep['split']['n_test'] == 8
    assert rep['test']['model']['n_dh'] == 7 * 24 and rep['test']['model']['mae_w'] is None
    assert rep['validation']['model']['mae_w'] is None      # not 0.000: no width at all
    assert 'test' in meta['metrics']
    check = meta['control_check']
    assert set(check) == {'dh/v_T', 'samples', 'fit_for_control'}   # v_W, w: not identified
    assert 0.0 <= check['dh/v_T'] <= 1.0 and rep['control_check'] == check
    assert 'sensitivity signs' in cap.out


def test_the_paper_inputs_by_default_and_a_pointer_to_the_context(tmp_path, capsys):
    """By default the model sees v_T, v_W; on data that have context the job says so, with
    the model's error beside that of a constant."""
    csv = _lab_csv(tmp_path / 'walls.csv', speed_exponent=0.0)
    out = tmp_path / 'out'
    assert _run_train(['train', csv, '--out', out, '--epochs', 60, '--size', 4,
                       '--no-progress']) == 0
    cap = capsys.readouterr()
    assert 'model inputs: v_T, v_W\n' in cap.out
    assert 'also have context (prev_dh' in cap.out and '--model-inputs context' in cap.out
    model, meta = load_model(out / 'rnn4.pt')
    assert meta['inputs'] == ['v_T', 'v_W'] and 'direction' not in model.inputs


@pytest.mark.parametrize('argv, message', [
    (['--test-builds', '9'], 'no such build'),
    (['--model-inputs', 'v_T,v_W,temperature'], 'have no temperature'),
    (['--model-inputs', 'v_W,v_T'], 'start with v_T'),
    (['--closed-loop-check', '2'], 'closed-loop check needs a model of dh and w'),
    (['--closed-loop-check', '-1'], 'outside'),
])
def test_train_refuses_impossible_requests_in_one_line(tmp_path, capsys, argv, message):
    csv = _lab_csv(tmp_path / 'walls.csv', n_layers=4)
    assert _run_train(['train', csv, '--out', tmp_path / 'o', '--epochs', 2,
                       '--no-progress'] + argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith('waam train: error: ') and message in err[-1]


@pytest.mark.parametrize('row, message', [
    ('b,0,1,0.001,-0.008,0.07,0.001,0.005', 'v_T=-0.008'),
    ('b,0,1,0.001,0.008,0.07,-5.0,0.005', 'dh=-5.0'),
    ('b,0,1,0.001,0.008,0.07,0.001,0.0', 'w=0.0'),
    ('b,0,2,0.001,0.008,0.07,0.001,0.005', 'direction=2'),
    ('b,0,1,0.001,0.008,1e-300,0.001,0.005', 'v_W=1e-300'),
    ('b,99999999999999999999,1,0.001,0.008,0.07,0.001,0.005', "layer='99999999999999999999'"),
    ('b,-3,1,0.001,0.008,0.07,0.001,0.005', 'layer=-3 is outside'),
    ('b,100001,1,0.001,0.008,0.07,0.001,0.005', 'layer=100001 is outside'),
    ('b,0,1,0.001,0.008,0.07,0.001,0.005,1e300', 'temperature=1e+300 degC'),
    ('b,0,1,0.001,0.008,0.07,0.001,0.005,nan,1.5', 'prev_dh=1.5 m'),
])
def test_csv_rows_outside_physical_ranges_are_named(tmp_path, row, message):
    p = tmp_path / 'x.csv'
    extra = ',temperature' * (row.count(',') >= 8) + ',prev_dh' * (row.count(',') >= 9)
    p.write_text('build,layer,direction,s,v_T,v_W,dh,w' + extra + '\n' + row + '\n')
    with pytest.raises(ValueError, match=r'x\.csv:2: ' + re.escape(message)):
        read_csv(p)


def test_csv_s_against_direction_and_optional_columns(tmp_path):
    p = tmp_path / 'x.csv'
    p.write_text('build,layer,direction,s,v_T,v_W,dh,w\n'
                 'b,0,-1,0.010,0.008,0.07,0.001,0.005\nb,0,-1,0.020,0.008,0.07,0.001,0.005\n')
    with pytest.raises(ValueError, match='x.csv:3: s=0.02 m runs against direction -1'):
        read_csv(p)
    seqs = make_synthetic(3, 10)
    for q in seqs:
        q.context['temperature'] = np.linspace(100, 200, len(q))
    back = read_csv(write_csv(tmp_path / 'y.csv', seqs))
    assert all(a.equals(b) for a, b in zip(seqs, back))


def test_context_ablation_reports_each_input_left_out(tmp_path, capsys):
    import json as _json
    from waam_tools.train import add_ablation_parser
    p = argparse.ArgumentParser(prog='waam')
    add_ablation_parser(p.add_subparsers(dest='command', required=True))
    csv = _lab_csv(tmp_path / 'walls.csv', n_layers=6)
    args = p.parse_args([str(a) for a in [
        'ablation', csv, '--out', tmp_path / 'abl', '--context', '--structures', 'rnn',
        '--sizes', '3', '--epochs', 10, '--test-builds', '2', '--no-progress']])
    assert args.func(args) == 0
    rep = _json.loads((tmp_path / 'abl' / 'context_ablation.json').read_text())
    labels = [r['label'] for r in rep['runs']]
    assert labels[:2] == ['paper', 'all context']
    context = rep['runs'][1]['inputs'][2:]
    assert 'prev_dh' in context and labels[2:] == ['without ' + c for c in context]
    for r in rep['runs']:
        assert r['test']['n_dh'] > 0 and r['test']['mae_dh'] > 0
    assert 'test MAE dh' in (tmp_path / 'abl' / 'context_ablation.md').read_text()

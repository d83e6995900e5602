"""``waam predict``: a model applied to new data as ``waam train`` prepared its own, and the
refusal of data a model cannot read."""

import argparse
import json
from pathlib import Path
import sys

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / 'waam_model' / 'test'))

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from test_context import _lab_csv  # noqa: E402
from waam_model.core import (compute_normalisation, evaluate, load_model,  # noqa: E402
                             make_model, make_synthetic, predict_sequences, prepare_sequences,
                             read_csv, train)
from waam_tools.predict import add_predict_parser  # noqa: E402
from waam_tools.train import add_train_parser  # noqa: E402

torch.set_num_threads(1)


def run(argv):
    p = argparse.ArgumentParser(prog='waam')
    sub = p.add_subparsers(dest='command', required=True)
    add_train_parser(sub)
    add_predict_parser(sub)
    args = p.parse_args([str(a) for a in argv])
    return args.func(args)


@pytest.fixture(scope='module')
def trained(tmp_path_factory):
    """A context model trained on per-segment lab walls, build 2 held out as the test."""
    root = tmp_path_factory.mktemp('predict')
    csv = _lab_csv(root / 'walls.csv', n_builds=3, n_layers=6)
    out, js = root / 'm', root / 'train.json'
    assert run(['train', csv, '--out', out, '--epochs', 40, '--size', 4, '--test-builds', '2',
                '--model-inputs', 'context',
                '--no-progress', '--json', js]) == 0
    return csv, out / 'rnn4.pt', json.loads(js.read_text())


@pytest.mark.parametrize('split, key', [('val', 'validation'), ('test', 'test'),
                                        ('train', 'train')])
def test_predict_reproduces_the_figures_train_printed(tmp_path, trained, split, key, capsys):
    csv, model, rep = trained
    js = tmp_path / 'p.json'
    assert run(['predict', csv, '--model', model, '--split', split, '--json', js]) == 0
    out = capsys.readouterr().out
    assert 'resampled' in out and 'free run' in out and 'one step' in out
    got = json.loads(js.read_text())
    want = rep[key]['model']
    for name in ('mse_norm', 'mae_dh', 'p95_dh'):
        assert got['all']['free_run'][name] == pytest.approx(want[name], abs=1e-9), name
    assert got['all']['free_run']['n_dh'] == want['n_dh']
    assert got['all']['free_run']['mae_w'] is None          # the walls have no width
    # a recurrent model never reads its outputs: one step is free run
    assert got['all']['one_step'] == got['all']['free_run']
    assert got['sample_basis']['resampled_from']['kind'] == 'distance'
    assert sum(b['layers'] for b in got['builds'].values()) == got['layers']


def test_predict_on_every_layer_with_each_build(trained, capsys):
    csv, model, _ = trained
    assert run(['predict', csv, '--model', model]) == 0
    out = capsys.readouterr().out
    assert '18 layers of 3 build(s)' in out and '| all ' in out


def test_raw_rows_are_refused_with_what_is_missing(trained):
    csv, model_path, _ = trained
    model, _ = load_model(model_path)
    raw = read_csv(csv)
    with pytest.raises(ValueError, match='lack the model input.*prev_dh.*derive_context'):
        predict_sequences(model, raw)
    with pytest.raises(ValueError, match='lack the model input'):
        evaluate(model, raw)
    # the context alone is not enough: the rows are path segments, not control periods
    from waam_model.core.context import derive_context
    derive_context(raw)
    with pytest.raises(ValueError, match='not 0.1 s control periods.*prepare_sequences'):
        predict_sequences(model, raw)
    ready, basis = prepare_sequences(read_csv(csv))
    assert basis['resampled_from']['kind'] == 'distance'
    assert all(np.all(np.isfinite(p)[:, 0]) for p in predict_sequences(model, ready))


def test_paper_input_model_refuses_segment_rows(tmp_path):
    """No context to miss, but the basis: a 10 Hz model refuses per-segment rows."""
    seqs = make_synthetic(4, 40, seed=2)
    model = make_model('rnn', 4, compute_normalisation(seqs), seed=0)
    train(model, seqs, epochs=2, progress=False)
    raw = read_csv(_lab_csv(tmp_path / 'w.csv', n_builds=1, n_layers=3))
    with pytest.raises(ValueError, match='control periods'):
        predict_sequences(model, raw)


def test_predict_refuses_bad_requests_in_one_line(tmp_path, trained, capsys):
    csv, model, _ = trained
    plain = tmp_path / 'plain.pt'
    m, meta = load_model(model)
    from waam_model.core import save_model
    meta.pop('split')
    save_model(m, tmp_path / 'plain', meta)
    for argv, message in [
            (['--model', tmp_path / 'none.pt'], 'none.json does not exist'),
            (['--model', plain, '--split', 'val'], 'no such part of a split'),
            (['--model', model, '--sample-basis', 'time'], 'not 0.1 s control periods'),
            (['--model', model, '--json', tmp_path / 'no' / 'p.json'], 'cannot be written')]:
        assert run(['predict', csv, *argv]) == 1
        err = capsys.readouterr().err
        assert err.startswith('waam predict: error:') and message in err, err
        assert len(err.strip().splitlines()) == 1, err

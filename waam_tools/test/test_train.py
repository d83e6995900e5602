"""``waam train`` / ``waam ablation`` jobs on tiny synthetic data (a bag and a CSV file)."""

import argparse
import json
from pathlib import Path
import sys

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[2] / 'waam_model' / 'test'))

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from test_sources import build_seqs, write_bag  # noqa: E402
from waam_model.core import (evaluate, load_dataset, load_model, LogLogModel,  # noqa: E402
                             write_csv)
from waam_tools.train import add_ablation_parser, add_train_parser  # noqa: E402

torch.set_num_threads(1)

METRICS = {'mse_norm', 'mae_dh', 'mae_w', 'p95_dh', 'p95_w', 'n_dh', 'n_w'}


def parser():
    p = argparse.ArgumentParser(prog='waam')
    sub = p.add_subparsers(dest='command', required=True)
    add_train_parser(sub)
    add_ablation_parser(sub)
    return p


def run(argv):
    args = parser().parse_args([str(a) for a in argv])
    return args.func(args)


@pytest.fixture(scope='module')
def inputs(tmp_path_factory):
    """A bag folder of build ``bag_b`` (3 layers) and a CSV file of 5 further layers."""
    root = tmp_path_factory.mktemp('inputs')
    bag = write_bag(root / 'bags' / 'bag_b', build_seqs('bag_b', 3, seed=4))
    csv = write_csv(root / 'layers.csv', build_seqs('csv_a', 5, seed=5))
    return [bag.parent, csv]


def test_train_writes_model_loglog_dataset_and_json(tmp_path, inputs, capsys):
    out, js = tmp_path / 'out', tmp_path / 'train.json'
    assert run(['train', *inputs, '--out', out, '--epochs', 30, '--json', js,
                '--no-progress', '--device', 'cpu']) == 0
    text = capsys.readouterr().out
    assert 'log-log' in text and 'rnn16' in text and '[mm]' in text
    for name in ('rnn16.pt', 'rnn16.json', 'loglog.json', 'dataset.npz', 'dataset.json'):
        assert (out / name).is_file(), name
    rep = json.loads(js.read_text())
    assert {'job', 'created', 'inputs', 'files', 'structure', 'size', 'epochs', 'lr', 'seed',
            'device', 'split', 'data_fingerprint', 'training', 'validation'} <= set(rep)
    assert rep['structure'] == 'rnn' and rep['size'] == 16 and rep['epochs'] == 30
    assert set(rep['validation']['model']) == METRICS
    assert set(rep['validation']['loglog']) == METRICS
    assert rep['split']['n_train'] + rep['split']['n_val'] == 8
    assert rep['split']['n_val'] == 2 and rep['split']['by'] == 'layer'

    ds = load_dataset(out / 'dataset')
    assert len(ds) == 8 and ds.fingerprint() == rep['data_fingerprint']
    tr = {tuple(k) for k in ds.split['train']}
    va = {tuple(k) for k in ds.split['val']}
    assert tr and va and not tr & va

    model, meta = load_model(out / 'rnn16.pt')
    assert meta['version'] == 1 and meta['data_fingerprint'] == rep['data_fingerprint']
    assert set(meta['metrics']) == {'mse_norm', 'mae_dh', 'mae_w', 'p95_dh', 'p95_w', 'epochs',
                                    'seconds', 'training', 'sensitivity_prior'}
    assert meta['metrics']['epochs'] == 30 and meta['created']
    assert meta['metrics']['training'] == 'bptt'     # a recurrent model
    again = evaluate(model, ds.val_sequences())
    assert again['mse_norm'] == pytest.approx(meta['metrics']['mse_norm'], rel=1e-6)
    assert again['mae_dh'] == pytest.approx(rep['validation']['model']['mae_dh'], rel=1e-6)
    # normalisation from the training split only
    tr_u = np.concatenate([q.u for q in ds.train_sequences()])
    np.testing.assert_allclose(meta['normalisation']['u_mean'][:2], tr_u.mean(0), rtol=1e-6)
    ll = LogLogModel.load(out / 'loglog.json')
    assert ll.n_fit[0] == np.isfinite(
        np.concatenate([q.y for q in ds.train_sequences()])[:, 0]).sum()


def test_train_bad_input_exits_1_with_message(tmp_path, capsys):
    bag = write_bag(tmp_path / 'wrong', build_seqs('wrong', 2), topic='/other_record')
    assert run(['train', bag, '--out', tmp_path / 'o', '--epochs', 1, '--no-progress']) == 1
    err = capsys.readouterr().err
    assert err.startswith('waam train: error: bag ') and "no topic 'layer_record'" in err


def test_parsers_help_and_argument_checks(capsys):
    for job in ('train', 'ablation'):
        with pytest.raises(SystemExit) as exc:
            parser().parse_args([job, '--help'])
        assert exc.value.code == 0
        assert '--json' in capsys.readouterr().out
    for bad in (['ablation', 'x', '--out', 'o', '--structures', 'rnn,cnn'],
                ['ablation', 'x', '--out', 'o', '--sizes', '3,0'],
                ['train', 'x', '--out', 'o', '--val-frac', '1.5'],
                ['train', 'x', '--out', 'o', '--device', 'gpu'],
                ['train', 'x']):
        with pytest.raises(SystemExit) as exc:
            parser().parse_args(bad)
        assert exc.value.code == 2
    capsys.readouterr()


def test_ablation_writes_tables_figures_and_json(tmp_path, inputs, capsys):
    out = tmp_path / 'abl'
    assert run(['ablation', *inputs, '--out', out, '--structures', 'rnn,narx', '--sizes', '3,8',
                '--epochs', 10, '--timing-steps', 50, '--no-progress', '--device', 'cpu',
                '--json', tmp_path / 'a.json']) == 0
    text = capsys.readouterr().out
    assert 'Validation MSE' in text and 'NumPy fast path' in text
    for name in ('ablation.md', 'ablation.json', 'dataset.npz'):
        assert (out / name).is_file(), name
    for name in ('ablation_mse.png', 'ablation_errors.png'):
        assert (out / name).read_bytes()[:8] == b'\x89PNG\r\n\x1a\n', name
    rep = json.loads((out / 'ablation.json').read_text())
    assert rep == json.loads((tmp_path / 'a.json').read_text())
    assert rep['structures'] == ['rnn', 'narx'] and rep['sizes'] == [3, 8]
    assert rep['error_size'] == 8 and rep['timing']['steps'] == 50
    assert [(r['structure'], r['size']) for r in rep['runs']] == [
        ('rnn', 3), ('rnn', 8), ('narx', 3), ('narx', 8)]
    for r in rep['runs']:
        assert METRICS <= set(r)
        assert r['torch_step_s'] > 0 and r['numpy_step_s'] > 0 and r['mse_norm'] > 0
        model, meta = load_model(r['model'])
        assert (model.structure, model.size) == (r['structure'], r['size'])
        assert meta['data_fingerprint'] == rep['data_fingerprint']
    assert set(rep['loglog']) == METRICS
    md = (out / 'ablation.md').read_text()
    for title in ('Validation MSE', 'absolute prediction error at size 8', 'torch forward',
                  'NumPy fast path', 'ablation_mse.png', 'ablation_errors.png'):
        assert title in md
    assert '| NARX8 ' in md and '| log-log ' in md

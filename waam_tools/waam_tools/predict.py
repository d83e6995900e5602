"""``waam predict DATA --model M``: a trained model applied to recorded layers, with its errors.

The data (bags, folders of bags, CSV files; as ``waam train`` reads them) are prepared as
``waam train`` prepared its own: checked, brought to 10 Hz control periods when the rows are
path segments, and given the derived context (:func:`waam_model.core.apply.prepare_sequences`),
then the model predicts every layer from its start. Printed per build and over all (mm): the
mean and 95th-percentile absolute errors of dh and w and the normalised MSE, in free run and
one step ahead (the NN-NARX with the measured past outputs in its regressor; a recurrent
model never reads its outputs, so its two rows are equal).

``--split train|val|test`` keeps the layers of that part of the split ``waam train`` made
(kept in the model's metadata), so the figures can be compared with those ``waam train``
printed; ``all`` (the default) takes every layer. ``--json PATH`` writes, in SI units::

    job            'predict'
    model          the model file
    inputs         the data as given
    model_inputs   the inputs the model reads
    sample_basis   how the data were prepared (as the model's metadata ``sample_basis``)
    split          the part taken
    layers         how many layers were predicted
    all            {free_run: METRICS, one_step: METRICS}
    builds         {build id: {free_run: METRICS, one_step: METRICS, layers}}
    METRICS        as ``waam train`` (mse_norm, mae_dh, p95_dh, mae_w, p95_w, n_dh, n_w)
"""

import argparse
from pathlib import Path

from waam_common.tables import format_table

SPLITS = ('all', 'train', 'val', 'test')
HEADERS = ['builds', 'prediction', 'layers', 'dh MAE', 'dh p95', 'w MAE', 'w p95', 'MSE (norm.)']


def _row(label, mode, layers, m):
    def mm(x):
        return '-' if x != x else '%.3f' % (1e3 * x)
    return [label, mode, str(layers), mm(m['mae_dh']), mm(m['p95_dh']), mm(m['mae_w']),
            mm(m['p95_w']), '-' if m['mse_norm'] != m['mse_norm'] else '%.4g' % m['mse_norm']]


def _job(args: argparse.Namespace) -> int:
    from waam_model.core import evaluate, load_model, select
    from waam_model.core.apply import prepare_sequences
    from waam_model.core.dataset import check_physical
    from waam_model.data import load_sequences
    from waam_tools.offline import json_path_problem
    from waam_tools.train import write_json

    if args.json:
        why = json_path_problem(str(args.json))
        if why:
            raise ValueError(why)
    model, meta = load_model(args.model)
    seqs = load_sequences(args.inputs, topic=args.topic)
    for q in seqs:
        why = check_physical(q)
        if why is not None:
            raise ValueError(f'build {q.build!r} {why}')
    trained = meta.get('sample_basis') or {'kind': 'time', 'period': 0.1}
    basis = args.sample_basis
    if basis == 'as-trained':
        basis = trained.get('resampled_from', {}).get('kind', 'time')
    seqs, used = prepare_sequences(seqs, basis)
    if args.split != 'all':
        split = meta.get('split')
        if not isinstance(split, dict) or not isinstance(split.get(args.split), list):
            raise ValueError(f'--split {args.split}: the model file has no such part of a '
                             f'split (models written by `waam train` keep theirs)')
        seqs = select(seqs, split[args.split])
        if not seqs:
            raise ValueError(f'--split {args.split}: none of its layers is in the data')
    builds = sorted({q.build for q in seqs})
    report = {'job': 'predict', 'model': str(args.model), 'inputs': list(args.inputs),
              'model_inputs': list(model.inputs), 'sample_basis': used, 'split': args.split,
              'layers': len(seqs), 'builds': {}}
    rows = []
    for b in builds:
        part = [q for q in seqs if q.build == b]
        entry = {'free_run': evaluate(model, part), 'one_step': evaluate(model, part, True),
                 'layers': len(part)}
        report['builds'][b] = entry
        rows += [_row(b, 'free run', len(part), entry['free_run']),
                 _row(b, 'one step', len(part), entry['one_step'])]
    report['all'] = {'free_run': evaluate(model, seqs), 'one_step': evaluate(model, seqs, True)}
    if len(builds) > 1:
        rows += [_row('all', 'free run', len(seqs), report['all']['free_run']),
                 _row('all', 'one step', len(seqs), report['all']['one_step'])]
    print(f'{Path(args.model).name} on {len(seqs)} layers of {len(builds)} build(s) '
          f'({args.split}; inputs {", ".join(model.inputs)}; '
          + ('path segments resampled to 0.1 s periods' if 'resampled_from' in used
             else '0.1 s periods') + ') [mm]')
    print(format_table(HEADERS, rows))
    if args.json:
        write_json(args.json, report)
    return 0


def run_predict(args: argparse.Namespace) -> int:
    """Entry of ``waam predict``: the exit status (1 with the message on bad data)."""
    from waam_tools.train import _guarded
    return _guarded('predict', _job, args)


def add_predict_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``waam predict`` on an ``argparse`` subparsers object."""
    p = subparsers.add_parser(
        'predict', help='apply a trained model to recorded builds and report its errors',
        description=__doc__.split('\n\n')[1].replace('\n', ' '))
    p.add_argument('inputs', nargs='+', metavar='INPUT',
                   help='build bag folder, folder searched recursively for bags, or .csv file '
                        '(as waam train)')
    p.add_argument('--model', required=True, type=Path, metavar='M',
                   help='model file (.pt, with its .json metadata beside it)')
    p.add_argument('--split', choices=SPLITS, default='all',
                   help='the layers of that part of the model\'s training split, or all '
                        '(default: %(default)s)')
    p.add_argument('--sample-basis', choices=('as-trained', 'auto', 'time', 'distance'),
                   default='as-trained',
                   help='how the rows are read: as the model\'s training data were '
                        '(its metadata), told apart from s and v_T (auto), or given '
                        '(default: %(default)s)')
    p.add_argument('--topic', default='layer_record',
                   help='LayerRecord topic in the bags (default: %(default)s)')
    p.add_argument('--json', type=Path, metavar='PATH',
                   help='also write the figures as JSON (SI units) to PATH')
    p.set_defaults(func=run_predict)
    return p

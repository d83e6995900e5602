"""Offline model jobs of the ``waam`` command line: ``waam train`` and ``waam ablation``.

Both jobs read layer sequences from build bags, folders of bags and CSV files
(:func:`waam_model.data.load_sequences`), split them 80/20 by whole groups (layers or builds,
never samples; :func:`waam_model.core.dataset.split_keys`), save the data set with its split as
``DIR/dataset.npz`` + ``DIR/dataset.json``, normalise with the statistics of the training split
and train with :func:`waam_model.core.training.train` (Adam, MSE, BPTT; tqdm progress bars on
stderr, ``--no-progress`` turns them off). Errors are evaluated on the validation split in free
run from the layer start. The figures are printed as tables (lengths in mm, times in ms) and,
with ``--json PATH``, written as JSON in SI units (m, s; NaN written as ``null``).

Register the jobs with :func:`add_train_parser` and :func:`add_ablation_parser`; each sets
``func`` to a function taking the parsed namespace and returning the exit status (0 success,
1 bad data or failed training, with the message on stderr).

``waam train`` writes ``DIR/<structure><size>.pt/.json`` (metadata ``version`` 1,
``data_fingerprint`` of ``DIR/dataset``, ``metrics`` = validation ``mse_norm``, ``mae_dh``,
``mae_w``, ``p95_dh``, ``p95_w`` plus ``epochs`` and ``seconds`` of training, ``created``) and
``DIR/loglog.json`` (log-log baseline fitted on the training split). JSON keys::

    job               'train'
    created           ISO 8601 UTC time stamp
    inputs            the inputs as given
    files             {dataset, model, metadata, loglog}: paths (loglog null if the fit failed)
    structure, size, epochs, lr, seed, device    the training set-up (device as used)
    split             {by, val_frac, seed, n_train, n_val}: n_* in layers
    data_fingerprint  SHA-256 of the data set (core.dataset.fingerprint)
    training          {seconds, best_epoch}
    control_check     the share of validation samples whose sensitivity d y / d u has the
                      process's sign, per output/input ('dh/v_T', ...), 'samples' and
                      'fit_for_control' (every share >= 95 %; also in the model metadata)
    validation        {model: METRICS, loglog: METRICS or null}
    METRICS           {mse_norm (dimensionless, outputs normalised with the training std),
                       mae_dh, p95_dh, mae_w, p95_w (m), n_dh, n_w (valid samples)}

``waam ablation`` trains every structure x size on the same split (models kept in
``DIR/models/``) and writes ``DIR/ablation.md`` (tables: validation MSE; mean and 95th-percentile
absolute error of dh and w at the size closest to 16, with the log-log baseline; mean single-step
inference time of a torch ``ProcessModel.step`` and of the NumPy fast path
:class:`waam_model.core.fastpath.OnlinePredictor`, both on the CPU, see
:func:`waam_model.core.fastpath.time_per_step`), ``DIR/ablation_mse.png``,
``DIR/ablation_errors.png`` and ``DIR/ablation.json``. JSON keys::

    job, created, inputs, epochs, lr, seed, device, split, data_fingerprint   as for train
    structures, sizes  the grid
    error_size         the size of the error table and figure
    timing             {device: 'cpu', steps, torch_threads}
    runs               [{structure, size, model (path), train_seconds, best_epoch,
                         torch_step_s, numpy_step_s (mean s per step), **METRICS}]
    loglog             METRICS of the log-log baseline, or null if the fit failed
    files              {dataset, markdown, mse_figure, errors_figure, models (folder)}
"""

import argparse
import datetime
import json
import math
from pathlib import Path
import sys
from typing import Callable, Dict, Iterable, List, Optional

import numpy as np
import torch
from waam_common.tables import format_table

from waam_model.core import (compute_normalisation, Dataset, evaluate, fit_sequences, LogLogModel,
                   make_model, ModelFileError, save_dataset, save_model, select, split_keys,
                   STRUCTURES, time_per_step, train)
from waam_model.core.apply import CONTROL_PERIOD, prepare_sequences
from waam_model.core.basis import BASES
from waam_model.core.dataset import check_physical
from waam_model.core.context import available, check_inputs, CONTEXT_NAMES, PAPER_INPUTS
from waam_model.data import load_sequences

from .ablation_report import (_error_row, _fmt, ablation_tables, closest_size, ERROR_HEADERS,
                              plot_errors, plot_mse)

#: Default weight of the sensitivity prior in the training loss.
SENSITIVITY_PRIOR = 0.0

#: Context a model gets with ``--model-inputs context`` (what the data have of these): the
#: direction of travel is left out (on the real walls of docs/RESULTS.md it lowered no
#: validation error), and the layer index (it does not carry over to a taller build).
DEFAULT_CONTEXT = tuple(n for n in CONTEXT_NAMES if n not in ('layer', 'direction'))
#: Context `waam ablation --context` ranks (what the data have of these).
ABLATION_CONTEXT = tuple(n for n in CONTEXT_NAMES if n != 'layer')
#: Default of ``--model-inputs``: the inputs of the model that controls best (docs/RESULTS.md,
#: models for control).
DEFAULT_MODEL_INPUTS = 'paper'

METRIC_KEYS = ('mse_norm', 'mae_dh', 'p95_dh', 'mae_w', 'p95_w')


# ------------------------------------------------------------------------ helpers
def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds')


def _jsonable(x):
    """Plain JSON types; non-finite floats -> ``None``."""
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, Path):
        return str(x)
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    return x


def write_json(path, obj) -> Path:
    """Write ``obj`` as indented JSON to ``path`` (NaN -> null) and return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_jsonable(obj), indent=2, allow_nan=False) + '\n')
    return path




def _csv_list(conv: Callable, name: str) -> Callable[[str], list]:
    """argparse type: comma-separated list of ``conv`` values, order kept, duplicates removed."""
    def parse(text: str) -> list:
        out = []
        for item in text.split(','):
            val = conv(item.strip()) if item.strip() else None
            if val is not None and val not in out:
                out.append(val)
        if not out:
            raise argparse.ArgumentTypeError(f'no {name} given')
        return out
    return parse


def _structure(text: str) -> str:
    if text not in STRUCTURES:
        raise argparse.ArgumentTypeError(f'unknown structure {text!r} (choose from '
                                         f'{", ".join(STRUCTURES)})')
    return text


def _positive_int(text: str) -> int:
    try:
        val = int(text)
    except ValueError:
        val = 0
    if val < 1:
        raise argparse.ArgumentTypeError(f'expected a positive integer, got {text!r}')
    return val


def _nonnegative(text: str) -> float:
    try:
        val = float(text)
    except ValueError:
        val = math.nan
    if not (math.isfinite(val) and val >= 0.0):
        raise argparse.ArgumentTypeError(f'expected a finite number >= 0, got {text!r}')
    return val


def _fraction(text: str) -> float:
    try:
        val = float(text)
    except ValueError:
        val = math.nan
    if not 0.0 < val < 1.0:
        raise argparse.ArgumentTypeError(f'expected a fraction in (0, 1), got {text!r}')
    return val


def _device(text: str) -> str:
    if text != 'auto':
        try:
            torch.device(text)
        except RuntimeError:
            raise argparse.ArgumentTypeError(f'unknown device {text!r}') from None
    return text


def _add_common(p: argparse.ArgumentParser, epochs_help: str) -> None:
    p.add_argument('inputs', nargs='+', metavar='INPUT',
                   help='build bag folder (with metadata.yaml), folder searched recursively '
                        'for bags, or .csv file (build,layer,direction,s,v_T,v_W,dh,w in SI)')
    p.add_argument('--out', required=True, type=Path, metavar='DIR',
                   help='output folder (created; files in it are replaced)')
    p.add_argument('--epochs', type=_positive_int, default=5000,
                   help=epochs_help + ' (default: %(default)s, as in the paper)')
    p.add_argument('--lr', type=float, default=1e-2,
                   help='initial Adam learning rate, cosine-decayed to a tenth '
                        '(default: %(default)s)')
    p.add_argument('--seed', type=int, default=0,
                   help='seed of the split, the weight initialisation and the shuffling '
                        '(default: %(default)s)')
    p.add_argument('--split-by', choices=('layer', 'build'), default='layer',
                   help='validation groups: whole layers or whole builds (default: %(default)s)')
    p.add_argument('--val-frac', type=_fraction, default=0.2,
                   help='fraction of the groups held out for validation (default: %(default)s)')
    p.add_argument('--device', type=_device, default='auto',
                   help='training device: auto (CUDA if available), cpu, cuda, cuda:N '
                        '(default: %(default)s)')
    p.add_argument('--topic', default='layer_record',
                   help='LayerRecord topic in the bags (default: %(default)s)')
    p.add_argument('--json', type=Path, metavar='PATH',
                   help='also write the figures as JSON (SI units) to PATH')
    p.add_argument('--no-progress', action='store_true', help='no progress bars')
    p.add_argument('--narx-training', choices=('series-parallel', 'simulation'),
                   default='series-parallel',
                   help='how an NN-NARX is trained: series-parallel (teacher forcing: the '
                        'measured past outputs fill the regressor; the paper\'s "standard '
                        'backpropagation", and fast) or simulation (its own predictions fed '
                        'back, backpropagation through time; about 25x slower per epoch on a CPU). '
                        'Validation, model selection and the errors are in free run either '
                        'way (default: %(default)s)')
    p.add_argument('--model-inputs', default=DEFAULT_MODEL_INPUTS, metavar='SET',
                   help='what the model sees: "paper" (v_T, v_W only: the model that '
                        'controls best on the simulated cell and its plant panel), "context" '
                        '(v_T, v_W and whatever of ' + ', '.join(DEFAULT_CONTEXT) + ' the '
                        'data have: better predictions, check the closed loop before '
                        'controlling with it), or a comma-separated list starting v_T,v_W '
                        '(names: see waam_model.core.context; "direction" and "layer" only '
                        'when listed) (default: %(default)s)')
    p.add_argument('--test-builds', type=_csv_list(str, 'build'), default=[], metavar='IDS',
                   help='builds held out of training and of model selection; their errors '
                        'are reported as the test figures (comma-separated build ids)')
    p.add_argument('--sensitivity-prior', type=_nonnegative, default=SENSITIVITY_PRIOR,
                   metavar='WEIGHT',
                   help='weight of the process\'s sensitivity signs in the training loss (more '
                        'wire: higher, wider; faster travel: lower, narrower), a penalty on '
                        'the one-step d y / d u the controller acts on at every training '
                        'sample; 0: the MSE alone, as the paper trains; simple RNN and GRU '
                        '(default: %(default)s)')
    p.add_argument('--closed-loop-check', type=int, default=0, metavar='LAYERS',
                   help='after training, build a wall of LAYERS layers in process with the '
                        'model (RNN-adaptive, installed settings, default plant) beside the '
                        'baseline and, for a context model, beside a paper-input model '
                        'trained on the same split; a model that controls worse is marked '
                        'not fit for control (0: off; default: %(default)s)')
    p.add_argument('--patience', type=int, default=1000, metavar='EPOCHS',
                   help='stop once the validation error has not improved for this many '
                        'epochs (0: run every epoch; default: %(default)s)')
    p.add_argument('--sample-basis', choices=BASES, default='auto',
                   help='rows are 10 Hz control periods ("time") or equal path segments '
                        '("distance": resampled to control periods before training); auto '
                        'tells them apart from s and v_T (default: %(default)s)')
    p.add_argument('--threads', type=_positive_int, default=1,
                   help='torch CPU threads (default: %(default)s; models this small train '
                        'several times faster on one thread than on two: see BENCHMARKS.md)')


def _teacher_forcing(args: argparse.Namespace, model) -> bool:
    """True when ``model`` is an NN-NARX to train series-parallel (``--narx-training``)."""
    return model.structure == 'narx' and args.narx_training == 'series-parallel'


def _training_mode(args: argparse.Namespace, model) -> str:
    """'bptt' (recurrent, or an NN-NARX in simulation), or 'series-parallel'."""
    return 'series-parallel' if _teacher_forcing(args, model) else 'bptt'


def _guarded(name: str, job: Callable[[argparse.Namespace], int],
             args: argparse.Namespace) -> int:
    """Run ``job(args)``; data and training errors -> a one-line message on stderr, status 1."""
    threads = getattr(args, 'threads', None)
    if threads:
        torch.set_num_threads(threads)
    try:
        return job(args)
    except (ValueError, ModelFileError, FloatingPointError, OSError) as exc:
        print(f'waam {name}: error: {exc}', file=sys.stderr)
        return 1


def prepare_data(args: argparse.Namespace) -> Dataset:
    """Load ``args.inputs``, bring them to the control-period basis, derive the context, hold
    out ``--test-builds``, split the rest by group, save ``args.out/dataset.*``, return it.

    ``ds.split`` holds ``train``, ``val`` and ``test`` keys; ``args.basis`` the sample basis.
    """
    seqs = load_sequences(args.inputs, topic=args.topic)
    for q in seqs:  # bags as well as CSV files (read_csv also names the row)
        why = check_physical(q)
        if why is not None:
            raise ValueError(f'build {q.build!r} {why}')
    seqs, args.basis = prepare_sequences(seqs, args.sample_basis, CONTROL_PERIOD)
    if 'resampled_from' in args.basis:
        step = args.basis['resampled_from']['step']
        print(f'data: rows are path segments of {1e3 * step:.3g} mm, resampled to '
              f'{CONTROL_PERIOD} s control periods (each segment\'s measurement on the '
              f'period at its centre)')
    builds = {q.build for q in seqs}
    unknown = [b for b in args.test_builds if b not in builds]
    if unknown:
        raise ValueError(f'--test-builds {",".join(unknown)}: no such build in the data '
                         f'(builds: {",".join(sorted(builds))})')
    test = [q for q in seqs if q.build in args.test_builds]
    rest = [q for q in seqs if q.build not in args.test_builds]
    if not rest:
        raise ValueError('--test-builds holds out every build: nothing left to train on')
    ds = Dataset(seqs)
    ds.split = split_keys(rest, val_frac=args.val_frac, seed=args.seed, by=args.split_by)
    ds.split['test'] = [[q.build, q.layer] for q in test]
    save_dataset(args.out / 'dataset', ds)
    return ds


def model_inputs(args: argparse.Namespace, train_seqs: list) -> tuple:
    """The model's input names from ``--model-inputs`` and the context the data have."""
    text = args.model_inputs.strip()
    have = available(train_seqs)
    if text == 'paper':
        return PAPER_INPUTS
    if text == 'context':
        return PAPER_INPUTS + tuple(n for n in DEFAULT_CONTEXT if n in have)
    names = check_inputs([t.strip() for t in text.split(',') if t.strip()])
    missing = [n for n in names[2:] if n not in have]
    if missing:
        raise ValueError(f'--model-inputs: the training data have no {", ".join(missing)} '
                         f'(they have: {", ".join(have) or "no context"}); add the column '
                         f'or leave the name out')
    return names


def data_warnings(norm: dict, inputs: tuple) -> List[str]:
    """One line per input the data do not vary and per output they never measured."""
    out = []
    for name, act, mean in zip(inputs, norm['u_active'], norm['u_mean']):
        if not act:
            out.append(f'warning: {name} does not vary in the training data (constant '
                       f'{mean:.6g}): the model gets no sensitivity to it (identified: false); '
                       f'the controller holds it' if name in PAPER_INPUTS else
                       f'warning: {name} does not vary in the training data: not used')
    for name, act in zip(('dh', 'w'), norm['y_active']):
        if not act:
            out.append(f'warning: the data have no measurement of {name}: the model does not '
                       f'predict it, and the controller drops it from the QP')
    return out


def _split_info(args: argparse.Namespace, ds: Dataset) -> dict:
    return {'by': args.split_by, 'val_frac': args.val_frac, 'seed': args.seed,
            'n_train': len(ds.split['train']), 'n_val': len(ds.split['val']),
            'n_test': len(ds.split.get('test', [])), 'test_builds': list(args.test_builds)}


def _measured(seqs: list) -> str:
    n = [int(sum(np.isfinite(q.y[:, j]).sum() for q in seqs)) for j in range(2)]
    return f'{n[0]} dh / {n[1]} w measured'


def _data_line(ds: Dataset, tr: list, va: list, split_by: str) -> str:
    te = select(ds.sequences, ds.split.get('test', []))
    line = (f'data: {len(ds)} layers, {len({q.build for q in ds.sequences})} builds; '
            f'split by {split_by}: {len(tr)} train ({_measured(tr)}), {len(va)} validation '
            f'({_measured(va)})')
    if te:
        line += f', {len(te)} test layers ({_measured(te)})'
    return line


def _fit_loglog(tr: list) -> Optional[LogLogModel]:
    """Log-log baseline fitted on ``tr``, or ``None`` (with a warning) if the fit is impossible."""
    try:
        return fit_sequences(tr)
    except ValueError as exc:
        print(f'warning: no log-log baseline: {exc}', file=sys.stderr)
        return None


def loglog_metrics(ll: LogLogModel, seqs: list, y_std: Iterable[float]) -> Dict[str, float]:
    """Errors of the log-log model on ``seqs``, defined as in :func:`core.training.evaluate`.

    ``y_std`` (m) normalises ``mse_norm``; samples without a measurement (NaN) or without a
    finite prediction (non-positive input) are left out. MAE and p95 in m.
    """
    u = np.concatenate([q.u for q in seqs])
    y = np.concatenate([q.y for q in seqs])
    with np.errstate(invalid='ignore', divide='ignore'):
        err = ll.predict(u) - y
    en = err / np.asarray(y_std, dtype=float)
    valid = np.isfinite(en)
    out = {'mse_norm': float(np.mean(en[valid] ** 2)) if valid.any() else math.nan}
    for j, name in enumerate(('dh', 'w')):
        e = np.abs(err[:, j][np.isfinite(err[:, j])])
        out[f'mae_{name}'] = float(np.mean(e)) if e.size else math.nan
        out[f'p95_{name}'] = float(np.percentile(e, 95)) if e.size else math.nan
        out[f'n_{name}'] = int(e.size)
    return out


def _mean_error(seqs: list, norm: dict) -> float:
    """Mean absolute error of dh [m] on ``seqs`` of a constant prediction, the training mean
    (NaN without measured dh)."""
    dh = np.concatenate([q.y[:, 0] for q in seqs])
    dh = dh[np.isfinite(dh)]
    return float(np.mean(np.abs(dh - norm['y_mean'][0]))) if dh.size else math.nan


def _loop_line(loop: dict) -> str:
    """One line of the closed-loop check's figures and verdict (mm)."""
    def sd(r):
        return f'{1e3 * r["height_sd"]:.3f} / {1e3 * r["width_sd"]:.3f}'
    text = (f'closed loop, {loop["layers"]} layers, RNN-adaptive height / width SD [mm]: '
            f'this model {sd(loop["model"])}')
    if 'paper_inputs' in loop:
        text += f', the paper-input model {sd(loop["paper_inputs"])}'
    text += f', baseline {sd(loop["baseline"])}: '
    against = {'paper_inputs': 'the paper-input model', 'baseline': 'the baseline'}
    return text + ('passed' if loop['passed'] else
                   f'controls worse than {against[loop["against"]]}')


# -------------------------------------------------------------------------- train
def _train_job(args: argparse.Namespace) -> int:
    """``waam train``: one model plus the log-log baseline; see the module docstring."""
    ds = prepare_data(args)
    tr, va = ds.train_sequences(), ds.val_sequences()
    te = select(ds.sequences, ds.split.get('test', []))
    print(_data_line(ds, tr, va, args.split_by))
    inputs = model_inputs(args, tr)
    norm = compute_normalisation(tr, inputs)
    for line in data_warnings(norm, inputs):
        print(line, file=sys.stderr)
    print('model inputs: ' + ', '.join(inputs))
    if len(inputs) > 2:
        print('note: context inputs sharpen the prediction; the controller acts on the '
              'sensitivity to v_T, v_W, which context the inputs themselves drive (the '
              'temperature, the previous layers) can distort: check the closed loop with '
              '`waam offline --model` before using the model for control (docs/RESULTS.md)')
    ll = _fit_loglog(tr)
    model = make_model(args.structure, args.size, norm, seed=args.seed, inputs=inputs)
    prior = args.sensitivity_prior   # core.training.train refuses a structure it cannot train
    if not 0 <= args.closed_loop_check <= 1000:
        raise ValueError(f'--closed-loop-check {args.closed_loop_check} is outside [0, 1000]')
    if args.closed_loop_check:
        from .control_check import checkable
        why = checkable(model)
        if why:
            raise ValueError(why)
    res = train(model, tr, va, epochs=args.epochs, lr=args.lr, seed=args.seed,
                teacher_forcing=_teacher_forcing(args, model),
                progress=not args.no_progress, device=args.device, patience=args.patience,
                sensitivity_prior=prior)
    met = evaluate(model, va) if va else evaluate(model, tr)
    met_train = evaluate(model, tr)
    met_test = evaluate(model, te) if te else None
    from waam_model.core.analysis import FIT_FOR_CONTROL_SHARE, sensitivity_signs
    control = sensitivity_signs(model, va if va else tr)
    if args.closed_loop_check:
        from .control_check import closed_loop_check
        loop = closed_loop_check(model, tr, va, args.closed_loop_check, dict(
            epochs=args.epochs, lr=args.lr, seed=args.seed, progress=not args.no_progress,
            device=args.device, patience=args.patience, sensitivity_prior=prior), ll)
        control['closed_loop'] = loop
        control['fit_for_control'] = control['fit_for_control'] and loop['passed']
    fp = ds.fingerprint()
    name = f'{args.structure}{args.size}'
    metrics = {k: met[k] for k in METRIC_KEYS}
    metrics.update({'epochs': res.epochs_run, 'seconds': res.seconds,
                    'training': _training_mode(args, model), 'sensitivity_prior': prior})
    if met_test is not None:
        metrics['test'] = {k: met_test[k] for k in METRIC_KEYS}
    pt = save_model(model, args.out / name, metadata={
        'version': 1, 'data_fingerprint': fp, 'metrics': metrics, 'created': _now(),
        'sample_basis': args.basis, 'split': ds.split, 'control_check': control})
    ll_path = args.out / 'loglog.json'
    if ll is not None:
        ll.save(ll_path)
    else:
        ll_path.unlink(missing_ok=True)  # no stale baseline from an earlier run
        ll_path = None
    ll_met = loglog_metrics(ll, va, norm['y_std']) if ll is not None else None
    have = [n for n in DEFAULT_CONTEXT if n in available(tr)] if len(inputs) == 2 else []
    if have:
        print(f'note: the data also have context ({", ".join(have)}); with the paper\'s inputs '
              f'the mean abs error of dh is {1e3 * met["mae_dh"]:.3f} mm against '
              f'{1e3 * _mean_error(va if va else tr, norm):.3f} mm for the training mean. '
              f'`--model-inputs context` predicts with the context; check that model in '
              f'closed loop before controlling with it')
    ll_test = loglog_metrics(ll, te, norm['y_std']) if ll is not None and te else None
    print(f'{name} trained for {res.epochs_run} of {args.epochs} epochs on {res.device} in '
          f'{res.seconds:.1f} s (best epoch {res.best_epoch}), validation MSE (normalised) '
          f'{_fmt(met["mse_norm"], spec=".4g")} vs log-log '
          f'{_fmt((ll_met or {}).get("mse_norm"), spec=".4g")}')
    rows = [_error_row(f'{name} train', met_train), _error_row(f'{name} validation', met),
            _error_row('log-log validation', ll_met)]
    if te:
        rows += [_error_row(f'{name} test', met_test), _error_row('log-log test', ll_test)]
    print(format_table(ERROR_HEADERS, rows))
    shares = ', '.join(f'{k} {100 * v:.0f} %' for k, v in control.items() if '/' in k)
    signs_ok = all(v >= FIT_FOR_CONTROL_SHARE for k, v in control.items() if '/' in k)
    why = ([] if signs_ok else [f'signs below {100 * FIT_FOR_CONTROL_SHARE:.0f} %']) + (
        ['the closed loop'] if not control.get('closed_loop', {}).get('passed', True) else [])
    print(f'sensitivity signs as the process\'s (more wire: higher, wider; faster: lower, '
          f'narrower) on the {"validation" if va else "training"} samples: {shares}')
    if 'closed_loop' in control:
        print(_loop_line(control['closed_loop']))
    print('fit for control' if control['fit_for_control'] else
          f'NOT fit for control ({" and ".join(why) or "no sensitivity to judge"}), marked so '
          f'in the metadata')
    print(f'wrote {pt}, {pt.with_suffix(".json")}'
          + (f', {ll_path}' if ll_path else '') + f', {args.out / "dataset.npz"}')
    if args.json:
        write_json(args.json, {
            'job': 'train', 'created': _now(), 'inputs': list(args.inputs),
            'files': {'dataset': args.out / 'dataset.npz', 'model': pt,
                      'metadata': pt.with_suffix('.json'), 'loglog': ll_path},
            'structure': args.structure, 'size': args.size, 'epochs': args.epochs,
            'lr': args.lr, 'seed': args.seed, 'device': res.device,
            'sensitivity_prior': prior, 'split': _split_info(args, ds), 'data_fingerprint': fp,
            'model_inputs': list(inputs), 'sample_basis': args.basis,
            'identified': dict(zip(inputs, model.identified)),
            'outputs': [n for n, a in zip(('dh', 'w'), model.outputs_active) if a],
            'training': {'seconds': res.seconds, 'best_epoch': res.best_epoch,
                         'epochs_run': res.epochs_run},
            'train': {'model': met_train}, 'control_check': control,
            'validation': {'model': met, 'loglog': ll_met},
            'test': {'model': met_test, 'loglog': ll_test} if te else None})
    return 0


def run_train(args: argparse.Namespace) -> int:
    """Entry of ``waam train`` (``func`` of its parser): returns the exit status."""
    return _guarded('train', _train_job, args)


def add_train_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``waam train`` on an ``argparse`` subparsers object and return its parser."""
    p = subparsers.add_parser(
        'train', help='train a process model and the log-log baseline on recorded builds',
        description='Train one process model (RNN, LSTM, GRU or NN-NARX) on the layers of '
                    'recorded builds, 80/20 split by whole layers or builds, and fit the '
                    'log-log baseline on the same training split. Writes DIR/dataset.npz/.json, '
                    'DIR/<structure><size>.pt/.json and DIR/loglog.json and prints the '
                    'validation errors of both models (mm).')
    p.add_argument('--structure', choices=STRUCTURES, default='rnn',
                   help='model structure (default: %(default)s)')
    p.add_argument('--size', type=_positive_int, default=16,
                   help='hidden-state size, or history length for narx (default: %(default)s)')
    _add_common(p, 'training epochs')
    p.set_defaults(func=run_train)
    return p


# ----------------------------------------------------------------------- ablation
def _ablation_job(args: argparse.Namespace) -> int:
    """``waam ablation``: structure x size grid on one split; see the module docstring."""
    ds = prepare_data(args)
    if args.context:
        import sys as _sys
        from .context_ablation import run_context_ablation
        return run_context_ablation(args, ds, _sys.modules[__name__])
    tr, va = ds.train_sequences(), ds.val_sequences()
    print(_data_line(ds, tr, va, args.split_by))
    inputs = model_inputs(args, tr)
    norm = compute_normalisation(tr, inputs)
    for line in data_warnings(norm, inputs):
        print(line, file=sys.stderr)
    fp = ds.fingerprint()
    models_dir = args.out / 'models'
    grid = [(s, n) for s in args.structures for n in args.sizes]
    runs = []
    device = None
    for i, (s, n) in enumerate(grid):
        print(f'[{i + 1}/{len(grid)}] {s}{n}', file=sys.stderr, flush=True)
        model = make_model(s, n, norm, seed=args.seed, inputs=inputs)
        res = train(model, tr, va, epochs=args.epochs, lr=args.lr, seed=args.seed,
                    teacher_forcing=_teacher_forcing(args, model),
                    progress=not args.no_progress, device=args.device, patience=args.patience)
        device = res.device
        met = evaluate(model, va)
        metrics = {k: met[k] for k in METRIC_KEYS}
        metrics.update({'epochs': args.epochs, 'seconds': res.seconds,
                    'training': _training_mode(args, model)})
        pt = save_model(model, models_dir / f'{s}{n}', metadata={
            'version': 1, 'data_fingerprint': fp, 'metrics': metrics, 'created': _now()})
        t = time_per_step(model, n_steps=args.timing_steps, seed=args.seed)
        runs.append({'structure': s, 'size': n, 'model': pt, 'train_seconds': res.seconds,
                     'best_epoch': res.best_epoch, 'torch_step_s': t['torch_step_s'],
                     'numpy_step_s': t['numpy_step_s'], **met})
    ll = _fit_loglog(tr)
    files = {'dataset': args.out / 'dataset.npz', 'markdown': args.out / 'ablation.md',
             'mse_figure': args.out / 'ablation_mse.png',
             'errors_figure': args.out / 'ablation_errors.png', 'models': models_dir}
    report = _jsonable({
        'job': 'ablation', 'created': _now(), 'inputs': list(args.inputs),
        'structures': list(args.structures), 'sizes': list(args.sizes),
        'epochs': args.epochs, 'lr': args.lr, 'seed': args.seed, 'device': device,
        'narx_training': args.narx_training,
        'split': _split_info(args, ds), 'data_fingerprint': fp,
        'error_size': closest_size(args.sizes),
        'timing': {'device': 'cpu', 'steps': args.timing_steps,
                   'torch_threads': torch.get_num_threads()},
        'runs': runs,
        'loglog': loglog_metrics(ll, va, norm['y_std']) if ll is not None else None,
        'files': files})
    tables = ablation_tables(report)
    md = [f'# Model ablation ({report["created"]})', '',
          _data_line(ds, tr, va, args.split_by) + '.',
          f'Training: {args.epochs} epochs, Adam lr {args.lr}, seed {args.seed}, on {device}; '
          f'NN-NARX trained {args.narx_training}, every model validated in free run. '
          f'Data fingerprint `{fp[:16]}`.', '']
    for title, table in tables:
        md += [f'## {title}', '', table, '']
    md += ['![validation MSE vs size](ablation_mse.png)', '',
           '![validation errors](ablation_errors.png)', '']
    files['markdown'].write_text('\n'.join(md))
    plot_mse(report, files['mse_figure'])
    plot_errors(report, files['errors_figure'])
    write_json(args.out / 'ablation.json', report)
    if args.json:
        write_json(args.json, report)
    for title, table in tables:
        print(f'\n{title}\n{table}')
    print(f'\nwrote {files["markdown"]}, {files["mse_figure"]}, {files["errors_figure"]}, '
          f'{args.out / "ablation.json"}, models in {models_dir}')
    return 0


def run_ablation(args: argparse.Namespace) -> int:
    """Entry of ``waam ablation`` (``func`` of its parser): returns the exit status."""
    return _guarded('ablation', _ablation_job, args)


def add_ablation_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``waam ablation`` on an ``argparse`` subparsers object and return its parser."""
    p = subparsers.add_parser(
        'ablation', help='train every model structure x size and compare them (paper Sec. IV.B)',
        description='Train each structure x size on the same 80/20 split and compare '
                    'validation MSE, mean / 95th-percentile errors of dh and w (size closest '
                    'to 16, with the log-log baseline) and single-step inference times (torch '
                    'forward and the NumPy fast path, CPU). Writes DIR/ablation.md, '
                    'DIR/ablation_mse.png, DIR/ablation_errors.png, DIR/ablation.json, '
                    'DIR/dataset.npz/.json and the models in DIR/models/.')
    p.add_argument('--structures', type=_csv_list(_structure, 'structure'),
                   default=list(STRUCTURES),
                   help=f'comma-separated structures out of {",".join(STRUCTURES)} '
                        '(default: all)')
    p.add_argument('--sizes', type=_csv_list(_positive_int, 'size'), default=[3, 8, 16, 64],
                   help='comma-separated hidden sizes / NARX history lengths '
                        '(default: 3,8,16,64)')
    _add_common(p, 'training epochs per model')
    p.add_argument('--context', action='store_true',
                   help='instead of the structure x size grid: train the first structure '
                        'and size with the paper\'s inputs, with all the context the data '
                        'have and with all but one context input at a time, and report the '
                        'validation and test errors of each (which inputs earn their place)')
    p.add_argument('--timing-steps', type=_positive_int, default=2000,
                   help='steps averaged per inference-time measurement (default: %(default)s)')
    p.set_defaults(func=run_ablation)
    return p

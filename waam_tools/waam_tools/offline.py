"""`waam offline`: closed-loop builds in process, to tune the controller and compare strategies.

Runs `core.closed_loop.simulate_build` (plant, model, strategy, fine-tuning; no ROS) for each
strategy and each point of an optional parameter sweep, and prints the layer-averaged SD
table. Parameter names are those of geometry_controller.yaml and, for how the model
predicts, `prediction_horizon`, `layer_start_input` and `layer_start_regularisation` of
rnn_prediction.yaml, so a setting
found here goes into that file unchanged:

    waam offline --strategies baseline,rnn --set weights=1,2 \\
        --sweep regularisation='0.01,0.1;0.1,0.01'

A 25-layer build takes 3-10 s (rnn_adaptive: ~10 s with the offset adapter, ~35 s fitting
every weight; 2 cores).
For the model strategies it also prints how the controller settles against its own model
alone with a constant target (`core.closed_loop.model_loop_response`): with the paper's
Table the shipped RNN settles in 4.8 s crossing its final v_T twice; with alpha = 1 it
crosses it 4 times; with the width weighted 2 (config/tuned) it settles in 7.6 s
crossing it 6 times, and yet lays the lower height and width SDs in a build (the loop
response has no plant and a constant target: it shows damping, not tracking).
The graph (`waam experiment`) remains the reference: it adds the scanner, the feeder's
quantisation and the timing of the real node graph.
"""
import argparse
import itertools
import json
import math
import os
import sys
import tempfile
import time

from waam_common.tables import format_table

MM = 1e3


def _value(text: str):
    """'1,0.3' -> [1.0, 0.3]; '0.3' -> 0.3; 'hold' -> 'hold'; '12' -> 12."""
    parts = [t.strip() for t in text.split(',')]
    out = []
    for t in parts:
        try:
            out.append(int(t) if t.lstrip('-').isdigit() else float(t))
        except ValueError:
            out.append(t)
    return out if len(out) > 1 else out[0]


def _assignments(items, what: str, allowed) -> list:
    pairs = []
    for item in items or ():
        name, sep, value = item.partition('=')
        name = name.strip()
        if not sep or not value.strip():
            raise ValueError('%s %r: expected NAME=VALUE' % (what, item))
        if name not in allowed:
            raise ValueError('%s %r: unknown parameter %r; allowed: %s'
                             % (what, item, name, ', '.join(sorted(allowed))))
        pairs.append((name, value))
    return pairs


def sweep_points(sets, sweeps, allowed) -> list:
    """The parameter dicts to run: --set values, times the product of the --sweep lists."""
    base = {n: _value(v) for n, v in _assignments(sets, '--set', allowed)}
    axes = [(n, [_value(x) for x in v.split(';') if x.strip()])
            for n, v in _assignments(sweeps, '--sweep', allowed)]
    points = []
    for combo in itertools.product(*[vals for _, vals in axes]):
        p = dict(base)
        p.update({n: v for (n, _), v in zip(axes, combo)})
        points.append(p)
    return points


#: rnn_prediction parameters that `waam offline` honours (simulate_build's keyword).
PREDICTION_PARAMS = {'prediction_horizon': 'horizon', 'layer_start_input': 'start_input',
                     'layer_start_regularisation': 'start_regularisation'}


#: model_adapter parameters that `waam offline` honours, as `model_adapter.NAME` (the
#: fine-tuning of rnn_adaptive), with the keyword of `waam_model.core.finetune.finetune`.
ADAPTER_PARAMS = {'model_adapter.n_layers': 'n_layers', 'model_adapter.scope': 'scope',
                  'model_adapter.regularisation': 'lam', 'model_adapter.epochs': 'epochs',
                  'model_adapter.learning_rate': 'lr',
                  'model_adapter.holdout_fraction': 'holdout_frac',
                  'model_adapter.max_sensitivity_ratio': 'max_sensitivity_ratio',
                  'model_adapter.seed': 'seed'}


#: build_sequencer parameters of the layer plan that `waam offline` honours (simulate_build's
#: keyword).
PLAN_PARAMS = {'layer_reference_gain': 'reference_gain'}


#: the wait between layers by the interpass temperature (degC, 0: the fixed dwell) and its
#: [min, max] dwell in s; simulate_build's ``interpass``.
INTERPASS_PARAMS = {'interpass_temperature': 'interpass', 'interpass_dwell': 'interpass'}


def baseline_key(point: dict) -> str:
    """What of a sweep point the baseline depends on (the end programs and the interpass
    wait; not the controller's, the prediction's or the adapter's parameters)."""
    from waam_controller.core.ends import END_PARAMS
    return json.dumps({k: v for k, v in point.items()
                       if k in END_PARAMS or k in INTERPASS_PARAMS}, sort_keys=True)


def end_options(params) -> dict:
    """simulate_build's ``ends`` (end programs, `waam_controller.core.ends.END_PARAMS`) and
    ``interpass`` from parameters, checked."""
    from waam_controller.core.ends import END_PARAMS, EndProgramConfig
    out = {}
    if any(k in params for k in END_PARAMS):
        out['ends'] = EndProgramConfig.from_params(params).validate()
    t_ip = params.get('interpass_temperature', 0.0)
    if isinstance(t_ip, bool) or not isinstance(t_ip, (int, float)) or \
            not (0.0 <= float(t_ip) <= 1500.0):
        raise ValueError('interpass_temperature %r is invalid; allowed: [0, 1500] degC '
                         '(0: the fixed dwell)' % (t_ip,))
    dwell = params.get('interpass_dwell', [0.0, 600.0])
    if not (isinstance(dwell, (list, tuple)) and len(dwell) == 2
            and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in dwell)
            and 0.0 <= dwell[0] <= dwell[1] <= 3600.0):
        raise ValueError('interpass_dwell %r is invalid; allowed: [min, max] s with '
                         '0 <= min <= max <= 3600' % (dwell,))
    if t_ip > 0.0:
        out['interpass'] = (float(t_ip), float(dwell[0]), float(dwell[1]))
    return out


def plan_options(params) -> dict:
    """simulate_build's reference_gain from build_sequencer parameters, checked."""
    from waam_controller.core.targets import check_reference_gain
    if 'layer_reference_gain' not in params:
        return {}
    return {'reference_gain': check_reference_gain(params['layer_reference_gain'],
                                                   'layer_reference_gain')}


def adapter_options(params) -> dict:
    """simulate_build's finetune_options from model_adapter parameters, checked against the
    ranges the node declares."""
    from waam_common.params import checked_value, ParameterError
    from waam_model.model_adapter import PARAMS
    declared = {p.name: p for p in PARAMS}
    out = {}
    for key, kw in ADAPTER_PARAMS.items():
        if key in params:
            try:
                out[kw] = checked_value(declared[key.split('.', 1)[1]], params[key])
            except ParameterError as err:
                raise ValueError('model_adapter %s' % err) from None
    return out


def prediction_options(params) -> dict:
    """simulate_build's horizon / start_input from rnn_prediction parameters, checked."""
    out = {}
    if 'prediction_horizon' in params:
        h = params['prediction_horizon']
        h = h if isinstance(h, (list, tuple)) else [h, h]
        if len(h) != 2 or not all(isinstance(n, int) and 0 <= n <= 50 for n in h):
            raise ValueError('prediction_horizon %r is invalid; allowed: 2 integers in '
                             '[0, 50] (0: from the model)' % (params['prediction_horizon'],))
        out['horizon'] = tuple(h)
    if 'layer_start_input' in params:
        if params['layer_start_input'] not in ('model', 'nominal'):
            raise ValueError("layer_start_input %r is invalid; allowed: model, nominal"
                             % (params['layer_start_input'],))
        out['start_input'] = params['layer_start_input']
    if 'layer_start_regularisation' in params:
        rho = params['layer_start_regularisation']
        if isinstance(rho, bool) or not isinstance(rho, (int, float)) or \
                not (0.0 <= float(rho) <= 10.0):
            raise ValueError('layer_start_regularisation %r is invalid; allowed: [0, 10]'
                             % (rho,))
        out['start_regularisation'] = float(rho)
    return out


def _jsonable(options: dict) -> dict:
    """simulate_build's keyword arguments as JSON values (dataclasses as dicts)."""
    import dataclasses
    out = {}
    for k, v in options.items():
        if dataclasses.is_dataclass(v):
            v = dataclasses.asdict(v)
        out[k] = list(v) if isinstance(v, tuple) else v
    return out


def json_path_problem(path, option: str = '--json') -> str:
    """Why an output file path cannot be written (checked before the work is done, by
    creating a file beside it and opening it for appending if it exists), or ''."""
    path = str(path)
    folder = os.path.dirname(os.path.abspath(path)) or '.'
    why = '%s %s cannot be written (no such folder, not writable, or a folder)' % (option, path)
    if os.path.isdir(path) or not os.path.isdir(folder):
        return why
    try:
        with tempfile.NamedTemporaryFile(dir=folder, prefix='.waam-write-check-'):
            pass
        if os.path.exists(path):
            with open(path, 'ab'):
                pass
    except OSError:
        return why
    return ''


def out_dir_problem(path, option: str = '--out') -> str:
    """Why an output folder cannot be made or written (its nearest existing ancestor must be
    a folder one can create in, tried by creating one), or ''."""
    path = os.path.abspath(str(path))
    probe = path
    while not os.path.exists(probe):
        parent = os.path.dirname(probe)
        if parent == probe:
            break
        probe = parent
    if not os.path.isdir(probe):
        return '%s %s cannot be made: %s is a file, not a folder' % (option, path, probe)
    try:
        os.rmdir(tempfile.mkdtemp(dir=probe, prefix='.waam-write-check-'))
    except OSError as err:
        return '%s %s cannot be written (%s)' % (option, path, err.strerror or err)
    return ''


#: The entries of `sensitivity_agreement` that the tables show.
SENSITIVITY_KEYS = ('dh/v_T', 'dh/v_W', 'w/v_T', 'w/v_W')   # analysis.SENSITIVITY_ENTRIES' keys


def sensitivity_table(rows, first: str = 'parameters') -> str:
    """The table of ``--sensitivity-every``: rows [label, strategy, periods, 4 shares]
    (``first``: the label's header)."""
    return ('sensitivity signs of the model (the J the QP acted on) as the plant\'s own '
            '(finite differences), share of the control periods checked\n'
            + format_table([first, 'strategy', 'periods'] + list(SENSITIVITY_KEYS), rows))


def summary_from(result, first_layer: int) -> dict:
    """The build's layer-averaged figures over layers `first_layer` (1-based) to the last."""
    if first_layer <= 1:
        return result.summary
    from waam_controller.core.stats import build_summary
    return build_summary(result.stats[first_layer - 1:])


def check_args(args) -> str:
    """Why the arguments cannot work (checked before any build), or ''."""
    if not 1 <= args.layers <= 1000:
        return '--layers %d is outside [1, 1000]' % args.layers
    if not (math.isfinite(args.dwell) and 0.0 <= args.dwell <= 3600.0):
        return '--dwell %r s is outside [0, 3600]' % args.dwell
    if args.threads < 1:
        return '--threads must be >= 1'
    if not 1 <= args.jobs <= 64:
        return '--jobs %d is outside [1, 64]' % args.jobs
    if not 0 <= args.sensitivity_every <= 1000:
        return '--sensitivity-every %d is outside [0, 1000]' % args.sensitivity_every
    if not 1 <= args.summary_from <= args.layers:
        return '--summary-from %d is outside [1, --layers %d]' % (args.summary_from, args.layers)
    if args.plot and not args.panel:
        return '--plot draws a panel run (--panel SEEDS)'
    if args.plot:
        why = json_path_problem(args.plot, '--plot')
        if why:
            return why
    return json_path_problem(args.json) if args.json else ''


def installed_params(params: str = '', prediction_params: str = '') -> dict:
    """The node parameters `waam offline` builds with: geometry_controller's (or the file
    `params`), rnn_prediction's horizon and layer start (or `prediction_params`'s) and
    model_adapter's as ``model_adapter.NAME``, from the installed YAML files."""
    from waam_tools.graph import config_path, read_node_params
    base = read_node_params(params or config_path('waam_controller:geometry_controller.yaml'))
    pred = read_node_params(prediction_params or config_path('waam_model:rnn_prediction.yaml'))
    base.update({k: pred[k] for k in PREDICTION_PARAMS if k in pred})
    sequencer = read_node_params(config_path('waam_controller:build_sequencer.yaml'))
    base.update({k: sequencer[k] for k in PLAN_PARAMS if k in sequencer})
    adapter = read_node_params(config_path('waam_model:model_adapter.yaml'))
    base.update({k: adapter[k.split('.', 1)[1]] for k in ADAPTER_PARAMS
                 if k.split('.', 1)[1] in adapter})
    return base


def build_options(params: dict) -> tuple:
    """(ControllerConfig, FeedbackConfig, simulate_build's other keyword arguments) of a
    set of node parameters, each checked (ValueError naming what is wrong)."""
    from waam_controller.core.feedback import FeedbackConfig
    from waam_controller.core.qp import ControllerConfig
    return (ControllerConfig.from_node_params(params).validate(),
            FeedbackConfig.from_node_params(params).validate(),
            dict(prediction_options(params), **end_options(params), **plan_options(params),
                 finetune_options=adapter_options(params)))


def cmd_offline(args) -> int:
    import torch
    from waam_tools.core.closed_loop import (model_loop_response, sensitivity_agreement,
                                             simulate_build)
    from waam_controller.core.feedback import FEEDBACK_PARAMS
    from waam_controller.core.qp import NODE_PARAMS
    from waam_sim_hw.core.protocol import load_plant
    from waam_model.core.io import load_model, ModelFileError
    from waam_model.core.loglog import LogLogModel
    from waam_model.defaults import DEFAULT_LOGLOG, DEFAULT_RNN, resolve

    torch.set_num_threads(args.threads)
    bad_arg = check_args(args)
    if bad_arg:
        print('waam offline: %s' % bad_arg, file=sys.stderr)
        return 2
    strategies = [s.strip() for s in args.strategies.split(',') if s.strip()]
    from waam_controller.core.strategies import STRATEGY_NAMES
    allowed_strategies = STRATEGY_NAMES
    bad = [s for s in strategies if s not in allowed_strategies]
    if bad or not strategies:
        print('waam offline: unknown strategies %s; allowed: %s'
              % (bad, ', '.join(allowed_strategies)), file=sys.stderr)
        return 2
    try:
        from waam_controller.core.ends import END_PARAMS
        points = sweep_points(args.set, args.sweep,
                              {**NODE_PARAMS, **FEEDBACK_PARAMS, **PREDICTION_PARAMS,
                               **ADAPTER_PARAMS, **END_PARAMS, **INTERPASS_PARAMS,
                               **PLAN_PARAMS})
        base = installed_params(args.params, args.prediction_params)
        configs = [(point,) + build_options(dict(base, **point)) for point in points]
        load_plant(args.plant, args.preset)  # refuse a bad plant before any build
    except (ValueError, OSError, KeyError, TypeError) as err:
        print('waam offline: %s' % err, file=sys.stderr)
        return 2
    model = loglog = None
    try:
        if any(s.startswith('rnn') for s in strategies):
            model, _ = load_model(resolve(args.model, DEFAULT_RNN))
        loglog = LogLogModel.load(resolve(args.loglog, DEFAULT_LOGLOG))
    except (ModelFileError, OSError, ValueError) as err:
        print('waam offline: %s' % err, file=sys.stderr)
        return 2
    if args.panel:
        from waam_tools.panel import run_panel
        return run_panel(args, strategies, configs, resolve(args.model, DEFAULT_RNN),
                         resolve(args.loglog, DEFAULT_LOGLOG))
    rows, results, sens_rows = [], [], []
    for point, cfg, fb, popts in configs:
        label = ' '.join('%s=%s' % (k, v) for k, v in point.items()) or 'yaml'
        for strategy in strategies:
            if strategy == 'baseline' and any(
                    r['strategy'] == 'baseline'
                    and baseline_key(r['parameters']) == baseline_key(point) for r in results):
                continue  # the baseline does not depend on the controller parameters
            t0 = time.perf_counter()
            every = args.sensitivity_every if strategy.startswith('rnn') else 0
            res = simulate_build(strategy, cfg, model=model, loglog=loglog,
                                 n_layers=args.layers, seed=args.seed, dwell=args.dwell,
                                 plant=load_plant(args.plant, args.preset), feedback=fb,
                                 sensitivity_every=every, **popts)
            sens = (sensitivity_agreement(res.sensitivity, model.identified[:2],
                                          model.outputs_active) if every else None)
            if sens is not None:
                sens_rows.append([label, strategy, str(sens['periods'])] + [
                    '-' if k not in sens else '%.0f %%' % (100 * sens[k])
                    for k in SENSITIVITY_KEYS])
            wall = time.perf_counter() - t0
            m = summary_from(res, args.summary_from)
            loop = (model_loop_response(strategy, cfg, model)
                    if strategy.startswith('rnn') else None)
            accepted = sum(1 for x in res.finetune if x['accepted'])
            judged = [x['next_layer_improved'] for x in res.finetune
                      if 'next_layer_improved' in x]
            helped = sum(judged) / len(judged) if judged else None
            ff = [f for f in res.feedforward if 'previous' in f]
            ff_helped = (sum(f['used'][0] < f['previous'][0] for f in ff) / len(ff)
                         if ff else None)
            wall_height = float(sum(st.mean_layer_height for st in res.stats))
            fallbacks = sum(v for k, v in res.reasons.items() if k != 'ok')
            results.append({'parameters': point, 'strategy': strategy,
                            'prediction': _jsonable(popts),
                            'end_steps': list(res.end_steps()),
                            'build_time_s': res.build_time, 'end_programs': res.ends,
                            'summary': m, 'fallbacks': fallbacks,
                            'wall_height': wall_height,
                            'finetune_accepted': accepted,
                            'finetune_runs': len(res.finetune),
                            'finetune_next_layer_improved_share': helped,
                            'feedforward_next_layer_improved_share': ff_helped,
                            'finetune': res.finetune, 'wall_s': wall,
                            'sensitivity': sens,
                            'model_loop': None if loop is None else {
                                'settling_time_s': loop.settling_time,
                                'torch_speed_swing': loop.swing,
                                'crossings': loop.crossings}})
            rows.append([label if strategy != 'baseline' or point else '-', strategy,
                         '%.3f' % (MM * m['mean_height_sd']),
                         '%.3f' % (MM * m['mean_width_sd']),
                         '%.3f' % (MM * m['mean_height_sd_ex']),
                         '%.3f' % (MM * m['mean_width_sd_ex']),
                         '%.2f' % (MM * m['mean_width']), '%.1f' % (MM * wall_height),
                         '%+.2f / %+.2f' % tuple(MM * v for v in res.end_steps()),
                         '%.0f' % res.build_time,
                         str(fallbacks),
                         '%d/%d' % (accepted, len(res.finetune)) if res.finetune else '-',
                         '-' if helped is None else '%.0f %%' % (100 * helped),
                         '-' if loop is None else '%.1f' % loop.settling_time,
                         '-' if loop is None else '%.2f' % (MM * loop.swing),
                         '%.1f' % wall])
            if args.progress:
                print('  %s %s done in %.1f s' % (label, strategy, wall), file=sys.stderr)
    print('layer-averaged SD over %d layers, seed %d, in process [mm]' % (args.layers, args.seed))
    print(format_table(['parameters', 'strategy', 'height', 'width', 'height EX', 'width EX',
                        'mean w', 'wall', 'ends', 'build s', 'fallbacks', 'fine-tuned',
                        'update helped', 'loop settle s', 'loop v_T swing', 'wall s'], rows))
    print('mean w: mean bead width over the layers; wall: the layers\' mean dh summed; '
          'ends: the last layer\'s mean height over the first / last 5 mm minus the middle\'s; '
          'build s: process time of the build (layers, crater fills, waits); '
          'update helped: share of accepted fine-tunings that predicted the next layer '
          'better than the model they replaced (normalised MSE, both run free on its inputs)')
    if any(r['model_loop'] for r in results):
        print('loop: the controller against its own model alone, constant target [dh*, w*], '
              'from u*: when v_T stays within 0.1 mm/s of its final value, and its '
              'peak-to-peak after 2 s in mm/s (ringing there shows in the wall)')
    if sens_rows:
        print(sensitivity_table(sens_rows))
    if args.json:
        with open(args.json, 'w') as f:
            json.dump({'layers': args.layers, 'summary_from': args.summary_from,
                       'seed': args.seed, 'dwell': args.dwell, 'results': results}, f,
                      indent=1)
    return 0


def add_offline_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser('offline', help='closed-loop builds in process (no ROS): tune and '
                       'compare strategies in seconds',
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--strategies', default='baseline,loglog,rnn,rnn_adaptive')
    p.add_argument('--layers', type=int, default=25)
    p.add_argument('--seed', type=int, default=0, help='plant seed')
    p.add_argument('--dwell', type=float, default=45.0, help='s, inter-layer wait')
    p.add_argument('--model', default='', help='model file ("": the shipped size-16 RNN)')
    p.add_argument('--loglog', default='', help='log-log file ("": the shipped one)')
    p.add_argument('--plant', default='waam_sim_hw.core.plant:ThinWallPlant',
                   metavar='MODULE:CLASS', help='process plant (the plant protocol, as '
                   'cell_sim\'s plant parameter; default: %(default)s)')
    p.add_argument('--preset', default='', metavar='YAML',
                   help='material preset of the plant ("": its default)')
    p.add_argument('--params', default='', metavar='YAML',
                   help='geometry_controller parameter file ("": the installed one)')
    p.add_argument('--prediction-params', default='', metavar='YAML',
                   help='rnn_prediction parameter file ("": the installed one)')
    p.add_argument('--set', action='append', metavar='NAME=VALUE',
                   help='override a geometry_controller parameter, or prediction_horizon '
                   'or layer_start_input (lists comma-separated)')
    p.add_argument('--sweep', action='append', metavar="NAME='V1;V2'",
                   help='run every value (";"-separated); several --sweep: all combinations')
    p.add_argument('--threads', type=int, default=1, help='torch threads (fine-tuning)')
    p.add_argument('--json', default=None, metavar='PATH', help='write the figures as JSON')
    p.add_argument('--progress', action='store_true', help='report each build on stderr')
    p.add_argument('--panel', default='', metavar='SEEDS',
                   help="run every strategy on the plants of the plant panel "
                   "(waam_sim_hw.core.panel): 'held-out', 'training', N, A-B or a list; "
                   "per-plant rows, medians and ratios to the baseline")
    p.add_argument('--jobs', type=int, default=1, help='--panel: plants built at once')
    p.add_argument('--plot', default='', metavar='PNG',
                   help='--panel: one box per strategy of the height-SD ratio to the baseline')
    p.add_argument('--sensitivity-every', type=int, default=0, metavar='N',
                   help='every N control periods of a model strategy, compare the signs of '
                        'the J the QP acts on with the plant\'s own finite-difference '
                        'sensitivity (on copies of the plant; the build is unchanged); '
                        'prints the shares per output and input (0: off; default: '
                        '%(default)s)')
    p.add_argument('--summary-from', type=int, default=1, metavar='LAYER',
                   help='the SDs, medians and ratios over layers LAYER to the last (1-based; '
                        'default: %(default)s, every layer); the build is unchanged')
    p.set_defaults(func=cmd_offline)
    return p

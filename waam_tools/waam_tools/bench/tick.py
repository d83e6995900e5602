"""Section 2 of `waam bench`, ``tick``: the control tick in process, numpy and torch paths.

Predictor, target lookup, supervisor checks and the OSQP solve on the inputs of closed-loop
builds of the in-process plant; see :mod:`waam_tools.bench`.

Next to them, on every tick, the numpy path runs once more with the controller core
(``core/qp.py``, ``safety.py``, ``strategies.py``, ``targets.py``) of a baseline git
revision, on the same inputs and in rotating order, so the ratio baseline / current comes
from the same run: ``WAAM_BENCH_TICK_BASELINE`` names the revision (default
:data:`BASELINE_REV`, the core before its per-tick float arithmetic; '' or 'none' turns
it off). Without a git checkout holding that revision the comparison is skipped. Both
are also timed in CPU time of the thread (``time.thread_time_ns``), which leaves out the
time the process was preempted: on a shared machine the wall-clock p99 is mostly that.
"""
import atexit
import importlib
import importlib.util
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

from waam_tools.bench.common import _ms, _stat_row, _us, _word, _yaml_params, Bench, \
    controller_config, PERIOD, stats

TICK_P99_TARGET = 1e-4
BASELINE_ENV = 'WAAM_BENCH_TICK_BASELINE'
#: Last revision of the controller core with numpy arithmetic on every tick.
BASELINE_REV = '93d9ac983f1320a915568046c860a0e5db42c1ed'
CORE_DIR = 'waam_controller/waam_controller/core'
CORE_MODULES = ('qp', 'safety', 'strategies', 'targets')


def load_core(rev: str):
    """The controller core of git revision ``rev`` as a throw-away package.

    Returns (namespace with the modules qp, safety, strategies, targets, None), or
    (None, why) when this is not a git checkout or the revision is not in it. The files
    come from ``git show`` into a temporary folder; nothing in the tree changes.
    """
    here = os.path.dirname(os.path.abspath(__file__))
    try:
        top = subprocess.run(['git', '-C', here, 'rev-parse', '--show-toplevel'],
                             capture_output=True, text=True, timeout=30)
        if top.returncode != 0:
            return None, 'not a git checkout'
        texts = {}
        for name in CORE_MODULES:
            r = subprocess.run(['git', '-C', top.stdout.strip(), 'show',
                                '%s:%s/%s.py' % (rev, CORE_DIR, name)],
                               capture_output=True, text=True, timeout=30)
            if r.returncode != 0:
                return None, 'git show %s: %s' % (rev, r.stderr.strip()[:200])
            texts[name] = r.stdout
    except (OSError, subprocess.SubprocessError) as err:
        return None, 'git: %s' % err
    pkg = 'waam_core_' + re.sub(r'\W', '_', rev)[:40]
    if pkg not in sys.modules:
        tmp = tempfile.mkdtemp(prefix='waam-core-')
        atexit.register(shutil.rmtree, tmp, ignore_errors=True)
        folder = os.path.join(tmp, pkg)
        os.makedirs(folder)
        for name, text in texts.items():
            with open(os.path.join(folder, name + '.py'), 'w') as f:
                f.write(text)
        init = os.path.join(folder, '__init__.py')
        open(init, 'w').close()
        spec = importlib.util.spec_from_file_location(pkg, init,
                                                      submodule_search_locations=[folder])
        module = importlib.util.module_from_spec(spec)
        sys.modules[pkg] = module
        spec.loader.exec_module(module)
    ns = type('Core', (), {})()
    for name in CORE_MODULES:
        setattr(ns, name, importlib.import_module('%s.%s' % (pkg, name)))
    ns.rev = rev
    return ns, None


def fixed_work(n: int = 400) -> float:
    """A fixed pure-Python workload (float arithmetic in a loop, a few tens of us): timed
    between the ticks, its spread is the machine's own (caches, frequency, neighbours)."""
    acc = 0.0
    for i in range(n):
        acc += i * 0.5
    return acc


def _percentiles(samples_ns) -> dict:
    a = np.asarray(samples_ns, dtype=float) * 1e-9
    if a.size == 0:
        return {'n': 0, 'p50': float('nan'), 'p90': float('nan'), 'p99': float('nan')}
    p50, p90, p99 = np.percentile(a, [50, 90, 99])
    return {'n': int(a.size), 'p50': float(p50), 'p90': float(p90), 'p99': float(p99)}


class TorchTick:
    """The torch per-tick path: single step for the state, autograd Jacobian about u_prev."""

    def __init__(self, model):
        import torch
        self.torch = torch
        self.m = model
        self.state = None

    def reset(self):
        self.state = self.m.initial_state(1)

    def advance(self, u):
        torch = self.torch
        with torch.no_grad():
            _, self.state = self.m.step(torch.as_tensor(np.asarray(u), dtype=torch.float32)
                                        .reshape(1, 2), self.state)

    def predict(self, u):
        torch = self.torch
        ur = torch.as_tensor(np.asarray(u), dtype=torch.float32).reshape(1, 2)
        ur.requires_grad_(True)
        with torch.enable_grad():
            y, _ = self.m.step(ur, self.state)
            g0, = torch.autograd.grad(y[0, 0], ur, retain_graph=True)
            g1, = torch.autograd.grad(y[0, 1], ur)
        jac = torch.cat([g0, g1]).numpy().astype(float)
        return y.detach()[0].numpy().astype(float), jac

    def step(self, u):
        self.advance(u)
        return self.predict(u)


class AheadPath:
    """The installed prediction: each output `horizon` periods ahead (core.horizon)."""

    def __init__(self, model):
        from waam_model.core.fastpath import OnlinePredictor
        from waam_model.core.horizon import rise_horizon
        self.p = OnlinePredictor.from_model(model)
        self.horizon = rise_horizon(self.p, np.array([0.0075, 0.0635]))

    def reset(self):
        self.p.reset()

    def predict(self, u):
        from waam_model.core.horizon import predict_ahead
        return predict_ahead(self.p, u, None, self.horizon)

    def step(self, u):
        self.p.advance(u)
        return self.predict(u)


def bench_tick(b: Bench) -> dict:
    import torch
    from waam_controller.core.strategies import make_strategy, TickContext
    from waam_controller.core.targets import (increment_target, LayerPlanner, PreviousLayer,
                                              target_position)
    from waam_model.core.fastpath import OnlinePredictor
    from waam_sim_hw.core.build import run_open_loop_build
    from waam_sim_hw.core.plant import ThinWallPlant
    from waam_sim_hw.core.robot import SimRobot
    model, _ = b.model()
    cfg = controller_config()
    seq = _yaml_params('waam_controller:build_sequencer.yaml')
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    min_ticks = 300 if b.quick else 5000
    layers_per_build = 2 if b.quick else 25
    pred = OnlinePredictor.from_model(model)
    tpath = TorchTick(model)
    strat_np = make_strategy('rnn', cfg)
    strat_th = make_strategy('rnn', cfg)
    ahead = AheadPath(model)
    strat_ah = make_strategy('rnn', cfg)
    u_nom = np.array(cfg.u_nominal, dtype=float)
    w_star = float(seq.get('target_width', cfg.target[1]))
    rev = os.environ.get(BASELINE_ENV, BASELINE_REV).strip()
    base, base_note = (None, 'off (%s is empty)' % BASELINE_ENV) \
        if rev.lower() in ('', 'none') else load_core(rev)
    if base is not None:
        try:
            strat_b = base.strategies.make_strategy(
                'rnn', base.qp.ControllerConfig(**cfg.to_dict()))
        except Exception as err:  # noqa: B902 -- an older core may not take this config
            base, base_note = None, 'its core does not run here: %r' % err
        pred_b = OnlinePredictor.from_model(model)
    rec = {'np': [], 'np_pred': [], 'np_ctl': [], 'np_qp': [], 'th': [], 'th_pred': [],
           'base': [], 'base_ctl': [], 'np_cpu': [], 'base_cpu': [], 'ah': [], 'ah_pred': [],
           'calib': []}
    qp_status, reasons = {}, {}
    jdiff = [0.0]
    udiff = [0.0, 0]  # largest |u_current - u_baseline| (m/s), ticks with another reason
    pc = time.perf_counter_ns
    cpu = time.thread_time_ns  # CPU time of this thread: the tick without preemption
    builds, layers = 0, 0
    state = {}
    # Current core, torch path and baseline core, per tick in a rotating order: numpy and
    # baseline come first, or right after the torch path, equally often.
    orders = (('np', 'base', 'th', 'ah'), ('th', 'ah', 'np', 'base'),
              ('base', 'np', 'ah', 'th'), ('ah', 'th', 'base', 'np'))

    def tick(path, strat, k, s_now, layer_ctx, kind, core=None):
        u_prev = state['u_prev']
        c0 = cpu()
        t0 = pc()
        ybar, jac = path.predict(u_prev) if k == 0 else path.step(u_prev)
        t1 = pc()
        grid, h_tgt, direction, length, prev = layer_ctx
        if core is None:
            tp, inc, ctx_cls = target_position, increment_target, TickContext
        else:
            tp, inc = core.targets.target_position, core.targets.increment_target
            ctx_cls = core.strategies.TickContext
        s_t = tp(s_now, float(u_prev[0]), PERIOD, direction, length)
        dh = float(inc(np.interp(s_t, grid, h_tgt), prev.at(s_t), cfg.dh_max_target))
        start = 0.0 if direction > 0 else length
        ctx = ctx_cls(u_prev=u_prev, y_target=np.array([dh, w_star]),
                      prediction=(ybar, jac), prediction_age_s=0.0, now=k * PERIOD,
                      path_fraction=abs(s_t - start) / length)
        out = strat.step(ctx)
        t2 = pc()
        c2 = cpu()
        if kind == 'np':
            rec['np'].append(t2 - t0)
            rec['np_cpu'].append(c2 - c0)
            rec['np_pred'].append(t1 - t0)
            rec['np_ctl'].append(t2 - t1)
            last = getattr(strat.qp, 'last_result', None)
            rec['np_qp'].append(1e9 * last.solve_time if last is not None else float('nan'))
            qp_status[out.qp_status] = qp_status.get(out.qp_status, 0) + 1
            reasons[out.reason.value] = reasons.get(out.reason.value, 0) + 1
        elif kind == 'ah':
            rec['ah'].append(t2 - t0)
            rec['ah_pred'].append(t1 - t0)
        elif kind == 'base':
            rec['base'].append(t2 - t0)
            rec['base_ctl'].append(t2 - t1)
            rec['base_cpu'].append(c2 - c0)
        else:
            rec['th'].append(t2 - t0)
            rec['th_pred'].append(t1 - t0)
        return out, jac

    try:
        while len(rec['np']) < min_ticks:
            plant = ThinWallPlant.from_preset(None)
            planner = LayerPlanner(length=plant.length, width=w_star,
                                   total_height=float(seq.get('target_height', 0.05)),
                                   layer_height=float(seq.get('layer_height', 0.0018)))
            grid = np.arange(0.0, plant.length + 1e-12, float(seq.get('grid_step', 0.0005)))

            def input_fn(layer, k, s):
                if k == 0:
                    pred.reset()
                    tpath.reset()
                    ahead.reset()
                    strat_np.reset_layer(u_nom)
                    strat_th.reset_layer(u_nom)
                    strat_ah.reset_layer(u_nom)
                    state['u_prev'] = u_nom.copy()
                    s_map, h_map = plant.height_map()
                    prev = PreviousLayer(s_map, h_map, substrate=layer == 0)
                    direction = 1 if layer % 2 == 0 else -1
                    h_tgt = planner.target_height(layer, grid)
                    state['layer'] = (grid, h_tgt, direction, plant.length, prev)
                    if base is not None:
                        pred_b.reset()
                        strat_b.reset_layer(u_nom)
                        state['layer_b'] = (grid, h_tgt, direction, plant.length,
                                            base.targets.PreviousLayer(
                                                s_map, h_map, substrate=layer == 0))
                lc = state['layer']
                outs = {}
                t0 = pc()
                fixed_work()
                rec['calib'].append(pc() - t0)
                for kind in orders[k % 4]:
                    if kind == 'np':
                        outs['np'] = tick(pred, strat_np, k, s, lc, 'np')
                    elif kind == 'th':
                        outs['th'] = tick(tpath, strat_th, k, s, lc, 'th')
                    elif kind == 'ah':
                        tick(ahead, strat_ah, k, s, lc, 'ah')
                    elif base is not None:
                        outs['base'] = tick(pred_b, strat_b, k, s, state['layer_b'], 'base',
                                            base)
                (out, j_np), j_th = outs['np'], outs['th'][1]
                if 'base' in outs:
                    out_b = outs['base'][0]
                    udiff[0] = max(udiff[0], float(np.max(np.abs(out.u - out_b.u))))
                    udiff[1] += out.reason.value != out_b.reason.value
                scale = max(float(np.max(np.abs(j_np))), 1e-12)
                jdiff[0] = max(jdiff[0], float(np.max(np.abs(j_np - j_th))) / scale)
                state['u_prev'] = np.array(out.u, dtype=float)
                return float(out.u[0]), float(out.u[1])

            run_open_loop_build(plant, SimRobot(), n_layers=layers_per_build,
                                dwell=float(seq.get('dwell', 45.0)), seed=builds,
                                input_fn=input_fn)
            builds += 1
            layers += layers_per_build
    finally:
        torch.set_num_threads(threads)
    s = {k: stats(np.array(v, dtype=float) * 1e-9) for k, v in rec.items()}
    ok = s['np']['p99'] < TICK_P99_TARGET
    out = {'ticks': s['np']['n'], 'builds': builds, 'layers': layers, 'torch_threads': 1,
           'numpy': s['np'], 'numpy_predict': s['np_pred'], 'numpy_control': s['np_ctl'],
           'numpy_qp_solve': s['np_qp'], 'numpy_cpu': s['np_cpu'],
           'torch': s['th'], 'torch_predict': s['th_pred'],
           'ratio_p50': s['th']['p50'] / s['np']['p50'],
           'ratio_p99': s['th']['p99'] / s['np']['p99'],
           'ahead': {'horizon': list(ahead.horizon), 'tick': s['ah'],
                     'predict': s['ah_pred'],
                     'ratio_p50': s['ah']['p50'] / s['np']['p50'],
                     'ratio_p99': s['ah']['p99'] / s['np']['p99']},
           'jacobian_max_diff': jdiff[0], 'qp_status': qp_status, 'reasons': reasons,
           'target_p99_s': TICK_P99_TARGET, 'pass': ok,
           'fixed_work': s['calib'],
           'tail': {'tick_p99_p50': s['np']['p99'] / s['np']['p50'],
                    'fixed_work_p99_p50': s['calib']['p99'] / s['calib']['p50']}}
    if base is None:
        out['baseline'] = {'rev': rev, 'skipped': base_note}
    else:
        cur, old = _percentiles(rec['np']), _percentiles(rec['base'])
        cur_c, old_c = _percentiles(rec['np_ctl']), _percentiles(rec['base_ctl'])
        cur_t, old_t = _percentiles(rec['np_cpu']), _percentiles(rec['base_cpu'])
        out['baseline'] = {
            'rev': rev, 'ticks': old['n'], 'current': cur, 'baseline': old,
            'current_control': cur_c, 'baseline_control': old_c,
            'current_cpu': cur_t, 'baseline_cpu': old_t,
            'ratio': {q: old[q] / cur[q] for q in ('p50', 'p90', 'p99')},
            'ratio_control': {q: old_c[q] / cur_c[q] for q in ('p50', 'p90', 'p99')},
            'ratio_cpu': {q: old_t[q] / cur_t[q] for q in ('p50', 'p90', 'p99')},
            'max_command_diff': udiff[0], 'reason_mismatches': udiff[1],
            'loadavg': list(os.getloadavg())}
    print('  %d ticks on %d closed-loop layers; numpy path p50 %s us (predictor %s, target + '
          'QP + supervisor %s, of which OneStepQP.solve %s), torch path p50 %s us, p99 %s us; '
          'torch/numpy p50 %.1fx, p99 %.1fx'
          % (out['ticks'], layers, _us(s['np']['p50']), _us(s['np_pred']['p50']),
             _us(s['np_ctl']['p50']), _us(s['np_qp']['p50']), _us(s['th']['p50']),
             _us(s['th']['p99']),
             out['ratio_p50'], out['ratio_p99']))
    print('  the machine: a fixed pure-Python workload timed before every tick, p50 %s us, '
          'p99 %s us (p99/p50 %.2f; the numpy tick\'s %.2f)'
          % (_us(s['calib']['p50']), _us(s['calib']['p99']),
             out['tail']['fixed_work_p99_p50'], out['tail']['tick_p99_p50']))
    ah = out['ahead']
    print('  installed prediction (horizon %s, core.horizon.predict_ahead), same ticks: p50 %s '
          'us, p99 %s us (predictor p50 %s us); against the one-step tick %.2fx at p50, %.2fx '
          'at p99' % (ah['horizon'], _us(ah['tick']['p50']), _us(ah['tick']['p99']),
                      _us(ah['predict']['p50']), ah['ratio_p50'], ah['ratio_p99']))
    bl = out['baseline']
    if 'skipped' in bl:
        print('  baseline core %s: skipped (%s)' % (bl['rev'][:12], bl['skipped']))
    else:
        print('  baseline core %s, same ticks: p50/p90/p99 %s/%s/%s us (current %s/%s/%s us), '
              'baseline/current %.1fx/%.1fx/%.1fx; without the predictor %.1fx/%.1fx/%.1fx; '
              'CPU time of the tick p50/p90/p99 %s/%s/%s us (baseline %s/%s/%s us); '
              'largest command difference %.1e m/s, %d ticks with another reason'
              % ((bl['rev'][:12],) + tuple(_us(bl['baseline'][q]) for q in ('p50', 'p90', 'p99'))
                 + tuple(_us(bl['current'][q]) for q in ('p50', 'p90', 'p99'))
                 + tuple(bl['ratio'][q] for q in ('p50', 'p90', 'p99'))
                 + tuple(bl['ratio_control'][q] for q in ('p50', 'p90', 'p99'))
                 + tuple(_us(bl['current_cpu'][q]) for q in ('p50', 'p90', 'p99'))
                 + tuple(_us(bl['baseline_cpu'][q]) for q in ('p50', 'p90', 'p99'))
                 + (bl['max_command_diff'], bl['reason_mismatches'])))
    b.check('tick', 'control tick p99 (numpy path + OSQP, in process)', s['np']['p99'], 's',
            '< 0.1 ms', ok, shown='%s ms' % _ms(s['np']['p99']))
    b.check('tick', 'tick p99 with the installed prediction / one-step tick',
            ah['ratio_p99'], 'x', '<= 2x', ah['ratio_p99'] <= 2.0,
            shown='%.2fx (horizon %s)' % (ah['ratio_p99'], ah['horizon']))
    return out


def _md_tick(w, r):
    w('%d ticks on %d layers of %d closed-loop build(s) of the in-process plant (the plant '
      'stepping not timed). A tick: `OnlinePredictor.step` (state update, ybar, J), the '
      'target lookup, a `TickContext` and `PredictiveStrategy.step` (checks, OSQP solve, '
      'alpha update, safety filter). The torch path (single step + autograd Jacobian, then '
      'the same QP) runs next to it on every tick, in alternating order; largest relative '
      'Jacobian difference between the two paths %.1e.'
      % (r['ticks'], r['layers'], r['builds'], r['jacobian_max_diff']))
    w('')
    w('| path | mean [ms] | p50 [ms] | p99 [ms] | max [ms] |')
    w('|---|---|---|---|---|')
    for key, label in (('numpy', 'numpy tick (total)'), ('numpy_predict', '  of which predictor'),
                       ('numpy_control', '  of which target + QP + supervisor'),
                       ('numpy_qp_solve', '    of which OneStepQP.solve (update + OSQP)'),
                       ('torch', 'torch tick (total)'),
                       ('torch_predict', '  of which torch predictor + Jacobian')):
        s = r[key]
        w('| %s | %s | %s |' % (label, _stat_row(s), _ms(s['max'], 4)))
    w('')
    w('Ratio torch / numpy tick: p50 %.1fx, p99 %.1fx. QP statuses: %s; supervisor reasons: '
      '%s. Target p99 < 0.1 ms: **%s**.' % (r['ratio_p50'], r['ratio_p99'],
                                            r['qp_status'], r['reasons'], _word(r['pass'])))
    if r.get('tail'):
        w('')
        w('How much of the p99 is the machine: a fixed pure-Python workload '
          '(`bench.tick.fixed_work`, float arithmetic only) timed before every tick has p50 %s '
          'ms and p99 %s ms, a p99/p50 of %.2f; the numpy tick\'s is %.2f.'
          % (_ms(r['fixed_work']['p50'], 4), _ms(r['fixed_work']['p99'], 4),
             r['tail']['fixed_work_p99_p50'], r['tail']['tick_p99_p50']))
    ah = r.get('ahead')
    if ah:
        w('')
        w('The installed prediction (`prediction_horizon` [0, 0]: horizon %s from the model, '
          '`core.horizon.predict_ahead`) on the same ticks, in the same rotation: tick p50 %s '
          'ms, p99 %s ms (predictor p50 %s ms), %.2fx and %.2fx the one-step tick above '
          '(target p99 <= 2x: **%s**).' % (
              ah['horizon'], _ms(ah['tick']['p50'], 4), _ms(ah['tick']['p99'], 4),
              _ms(ah['predict']['p50'], 4), ah['ratio_p50'], ah['ratio_p99'],
              _word(ah['ratio_p99'] <= 2.0)))
    bl = r.get('baseline')
    if not bl:
        return
    w('')
    if 'skipped' in bl:
        w('Baseline core %s: skipped (%s).' % (bl['rev'][:12], bl['skipped']))
        return
    w('The same ticks with the controller core of revision %s (`%s`), run next to the '
      'current one in rotating order on the same inputs (load average at the end %s):'
      % (bl['rev'][:12], BASELINE_ENV, ', '.join('%.2f' % x for x in bl['loadavg'])))
    w('')
    w('| tick | p50 [ms] | p90 [ms] | p99 [ms] |')
    w('|---|---|---|---|')
    for key, label in (('current', 'current core (total)'), ('baseline', 'baseline core (total)'),
                       ('current_control', 'current core, without the predictor'),
                       ('baseline_control', 'baseline core, without the predictor'),
                       ('current_cpu', 'current core, CPU time of the tick'),
                       ('baseline_cpu', 'baseline core, CPU time of the tick')):
        w('| %s | %s |' % (label, ' | '.join(_ms(bl[key][q], 4) for q in ('p50', 'p90', 'p99'))))
    w('')
    w('Baseline / current: p50 %.1fx, p90 %.1fx, p99 %.1fx (without the predictor %.1fx, '
      '%.1fx, %.1fx; CPU time %.1fx, %.1fx, %.1fx); largest command difference %.1e m/s; '
      'ticks with another reason: %d. The CPU time (time.thread_time) leaves out the time '
      'the process was not running; on a loaded machine the wall-clock p99 is that time.'
      % (tuple(bl['ratio'][q] for q in ('p50', 'p90', 'p99'))
         + tuple(bl['ratio_control'][q] for q in ('p50', 'p90', 'p99'))
         + tuple(bl['ratio_cpu'][q] for q in ('p50', 'p90', 'p99'))
         + (bl['max_command_diff'], bl['reason_mismatches'])))

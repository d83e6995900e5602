"""`waam offline --panel SEEDS`: the strategies on every plant of the plant panel.

Each plant of `waam_sim_hw.core.panel` (seed -> plant) builds the same wall with every
strategy and every point of the sweep, in process; the job prints one row per plant and
strategy, then per strategy the median SDs, the median and the worst ratio of its height
SD to the baseline's on the same plant, and on how many plants it beats the baseline (and
the plain RNN), and draws the ratios (one box per strategy) with ``--plot PNG``.
``--jobs N`` runs N plants at once (processes).
"""
from concurrent.futures import ProcessPoolExecutor
import json
import statistics
import sys
import time
from typing import Dict, List

from waam_common.tables import format_table
from waam_tools.offline import baseline_key, SENSITIVITY_KEYS, sensitivity_table

MM = 1e3


def _build(task):
    """One build of one plant (in a worker process): the figures as a dict."""
    import torch
    torch.set_num_threads(1)
    from waam_model.core.io import load_model
    from waam_model.core.loglog import LogLogModel
    from waam_sim_hw.core.panel import draw_plant
    from waam_tools.core.closed_loop import sensitivity_agreement, simulate_build
    from waam_tools.offline import summary_from
    (seed, strategy, point, cfg, fb, popts, model_path, loglog_path, layers, noise, dwell,
     every, first_layer) = task
    every = every if strategy.startswith('rnn') else 0
    model = load_model(model_path)[0] if strategy.startswith('rnn') else None
    loglog = LogLogModel.load(loglog_path)
    drawn = draw_plant(seed)
    t0 = time.perf_counter()
    res = simulate_build(strategy, cfg, model=model, loglog=loglog, n_layers=layers,
                         seed=noise, dwell=dwell, plant=drawn.plant, feedback=fb,
                         sensitivity_every=every, **popts)
    sens = (sensitivity_agreement(res.sensitivity, model.identified[:2], model.outputs_active)
            if every else None)
    judged = [x['next_layer_improved'] for x in res.finetune if 'next_layer_improved' in x]
    return {'seed': seed, 'family': drawn.family, 'strategy': strategy, 'parameters': point,
            'summary': summary_from(res, first_layer), 'wall_s': time.perf_counter() - t0,
            'finetune_accepted': sum(1 for x in res.finetune if x['accepted']),
            'finetune_runs': len(res.finetune),
            'next_layer_improved': [bool(j) for j in judged],
            'end_steps': list(res.end_steps()), 'build_time_s': res.build_time,
            'fallbacks': sum(v for k, v in res.reasons.items() if k != 'ok'),
            'sensitivity': sens}


def _ratio(a, b):
    return a / b if b > 0 else float('inf')


def summarise(results: List[dict], strategies: List[str]) -> Dict[str, dict]:
    """Per strategy and sweep point: medians, ratios to the baseline, shares of plants."""
    base, base_label = {}, {}
    for r in results:      # the first baseline of each plant is the reference
        if r['strategy'] == 'baseline' and r['seed'] not in base:
            base[r['seed']] = r['summary']
            base_label[r['seed']] = json.dumps(r['parameters'], sort_keys=True)
    rnn = {(r['seed'], json.dumps(r['parameters'], sort_keys=True)): r['summary']
           for r in results if r['strategy'] == 'rnn'}
    out = {}
    keys = dict.fromkeys((r['strategy'], json.dumps(r['parameters'], sort_keys=True))
                         for r in results)
    for strategy, label in keys:
        rows = [r for r in results if r['strategy'] == strategy
                and json.dumps(r['parameters'], sort_keys=True) == label]
        h = [r['summary']['mean_height_sd'] for r in rows]
        w = [r['summary']['mean_width_sd'] for r in rows]
        ends = [max(abs(v) for v in r['end_steps']) for r in rows if 'end_steps' in r]
        entry = {'strategy': strategy, 'parameters': json.loads(label), 'plants': len(rows),
                 'median_height_sd': statistics.median(h), 'median_width_sd': statistics.median(w)}
        if ends:
            entry.update({'median_end_step': statistics.median(ends), 'worst_end_step': max(ends),
                          'median_build_time_s': statistics.median(
                              r['build_time_s'] for r in rows)})
        with_base = [r for r in rows if r['seed'] in base and not (
            strategy == 'baseline' and base_label[r['seed']] == label)]
        if with_base:
            hr = [_ratio(r['summary']['mean_height_sd'], base[r['seed']]['mean_height_sd'])
                  for r in with_base]
            sr = [_ratio(r['summary']['mean_height_sd'] + r['summary']['mean_width_sd'],
                         base[r['seed']]['mean_height_sd'] + base[r['seed']]['mean_width_sd'])
                  for r in with_base]
            entry.update({'height_ratio': hr, 'sum_ratio': sr,
                          'median_height_ratio': statistics.median(hr),
                          'worst_height_ratio': max(hr),
                          'worst_sum_ratio': max(sr),
                          'height_below_baseline': sum(x < 1.0 for x in hr) / len(hr),
                          'sum_below_baseline': sum(x < 1.0 for x in sr) / len(sr)})
        if strategy == 'rnn_adaptive':
            pairs = [(r['summary'], rnn.get((r['seed'], label))) for r in rows]
            pairs = [(a, b) for a, b in pairs if b is not None]
            if pairs:
                entry['sum_at_or_below_rnn'] = sum(
                    a['mean_height_sd'] + a['mean_width_sd']
                    <= b['mean_height_sd'] + b['mean_width_sd'] for a, b in pairs) / len(pairs)
            judged = [j for r in rows for j in r['next_layer_improved']]
            entry['updates_helped'] = sum(judged) / len(judged) if judged else None
            entry['updates_accepted'] = sum(r['finetune_accepted'] for r in rows)
            entry['updates_run'] = sum(r['finetune_runs'] for r in rows)
        out['%s %s' % (strategy, label)] = entry
    return out


def plot(summary: Dict[str, dict], path: str, title: str) -> None:
    """One box per strategy (and sweep point) of the height-SD ratio to the baseline."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    entries = [e for e in summary.values() if 'height_ratio' in e]
    fig = Figure(figsize=(max(4.0, 1.6 * len(entries) + 1.5), 4.0))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    labels = [e['strategy'] + (''.join(' %s=%s' % kv for kv in e['parameters'].items()))
              for e in entries]
    if entries:
        ax.boxplot([e['height_ratio'] for e in entries])
        ax.set_xticks(range(1, len(entries) + 1))
        ax.set_xticklabels(labels, rotation=15, fontsize=8)
    ax.axhline(1.0, color='grey', lw=0.8, ls='--')
    ax.set_ylabel('height SD / baseline height SD (same plant)')
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def run_panel(args, strategies, configs, model_path, loglog_path) -> int:
    from waam_sim_hw.core.panel import draw_plant, parse_seeds
    try:
        seeds = parse_seeds(args.panel)
    except ValueError as err:
        print('waam offline: --panel: %s' % err, file=sys.stderr)
        return 2
    tasks = []
    for seed in seeds:
        for point, cfg, fb, popts in configs:
            for strategy in strategies:
                if strategy == 'baseline' and any(
                        t[0] == seed and t[1] == 'baseline'
                        and baseline_key(t[2]) == baseline_key(point) for t in tasks):
                    continue
                tasks.append((seed, strategy, point, cfg, fb, popts, model_path, loglog_path,
                              args.layers, args.seed, args.dwell,
                              args.sensitivity_every, args.summary_from))
    t0 = time.perf_counter()
    results = []
    pool = ProcessPoolExecutor(max_workers=args.jobs) if args.jobs > 1 else None
    try:
        for res in (pool.map if pool else map)(_build, tasks):
            results.append(res)
            if args.progress:
                print('  plant %d %s done in %.1f s' % (res['seed'], res['strategy'],
                                                        res['wall_s']), file=sys.stderr)
    except ValueError as err:    # a seed with no viable plant
        print('waam offline: --panel: %s' % err, file=sys.stderr)
        return 1
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    wall = time.perf_counter() - t0
    base = {}
    for r in results:
        if r['strategy'] == 'baseline':
            base.setdefault(r['seed'], r)
    rows = []
    for r in results:
        ref = base.get(r['seed'])
        m, b = r['summary'], None if ref is None or ref is r else ref['summary']
        label = ' '.join('%s=%s' % kv for kv in r['parameters'].items()) or 'yaml'
        rows.append([str(r['seed']), r['family'], r['strategy'],
                     label if r['parameters'] else '-',
                     '%.3f' % (MM * m['mean_height_sd']), '%.3f' % (MM * m['mean_width_sd']),
                     '%.3f' % (MM * m['mean_height_sd_ex']),
                     '-' if b is None else
                     '%.2f' % _ratio(m['mean_height_sd'], b['mean_height_sd']),
                     '-' if b is None else
                     '%.2f' % _ratio(m['mean_height_sd'] + m['mean_width_sd'],
                                     b['mean_height_sd'] + b['mean_width_sd']),
                     '%d/%d' % (r['finetune_accepted'], r['finetune_runs'])
                     if r['finetune_runs'] else '-',
                     '%+.2f / %+.2f' % tuple(MM * v for v in r['end_steps']),
                     '%.0f' % r['build_time_s']])
    print('panel of %d plants (%s), %d layers, noise seed %d, in process [mm]'
          % (len(seeds), args.panel, args.layers, args.seed))
    print(format_table(['plant', 'family', 'strategy', 'parameters', 'height', 'width',
                        'height EX', 'height / base', '(h+w) / base', 'fine-tuned',
                        'ends', 'build s'], rows))
    summary = summarise(results, strategies)
    srows = []
    for e in summary.values():
        def pct(key):
            return '-' if e.get(key) is None else '%.0f %%' % (100 * e[key])
        srows.append([e['strategy'],
                      ' '.join('%s=%s' % kv for kv in e['parameters'].items()) or 'yaml',
                      '%.3f' % (MM * e['median_height_sd']), '%.3f' % (MM * e['median_width_sd']),
                      '-' if 'median_height_ratio' not in e else '%.2f' % e['median_height_ratio'],
                      '-' if 'worst_height_ratio' not in e else '%.2f' % e['worst_height_ratio'],
                      pct('height_below_baseline'), pct('sum_below_baseline'),
                      pct('sum_at_or_below_rnn'), pct('updates_helped'),
                      '-' if 'median_end_step' not in e else '%.2f / %.2f' % (
                          MM * e['median_end_step'], MM * e['worst_end_step']),
                      '-' if 'median_build_time_s' not in e else
                      '%.0f' % e['median_build_time_s']])
    print(format_table(['strategy', 'parameters', 'median height', 'median width',
                        'median h / base', 'worst h / base', 'h < base', 'h+w < base',
                        'h+w <= rnn', 'updates helped', 'end step median / worst',
                        'build s'], srows))
    print('ratios: to the baseline on the same plant; h+w: height SD + width SD; '
          'updates helped: accepted fine-tunings that predicted the next layer better; '
          'end step: the larger |mean height over the first or last 5 mm - the middle\'s| '
          'of the finished wall')
    sens_rows = [[str(r['seed']), r['strategy'], str(r['sensitivity']['periods'])] + [
        '-' if k not in r['sensitivity'] else '%.0f %%' % (100 * r['sensitivity'][k])
        for k in SENSITIVITY_KEYS] for r in results if r.get('sensitivity')]
    if sens_rows:
        print(sensitivity_table(sens_rows, 'plant'))
    print('%d builds in %.0f s (%d jobs)' % (len(results), wall, args.jobs))
    if args.plot:
        plot(summary, args.plot, 'panel %s, %d plants, %d layers' % (args.panel, len(seeds),
                                                                      args.layers))
    if args.json:
        from waam_sim_hw.core.panel import describe
        with open(args.json, 'w') as f:
            json.dump({'panel': args.panel, 'seeds': seeds, 'layers': args.layers,
                       'summary_from': args.summary_from, 'noise_seed': args.seed, 'dwell': args.dwell, 'wall_s': wall,
                       'plants': describe(draw_plant(s) for s in seeds),
                       'results': results, 'summary': summary}, f, indent=1)
    return 0

"""Section 1 of `waam bench`, ``inference``: single-step inference of every structure and size.

The torch single step (``ProcessModel.step``) against the NumPy fast path
(``OnlinePredictor.step``), timed side by side; see :mod:`waam_tools.bench`.
"""
import time

import numpy as np

from waam_tools.bench.common import _ms, Bench, stats

STRUCTURES = ('rnn', 'lstm', 'gru', 'narx')
SIZES = (3, 8, 16, 64)
PAPER_GPU_MS = (0.12, 0.20)


def bench_inference(b: Bench) -> dict:
    import torch
    from waam_model.core.fastpath import OnlinePredictor, random_inputs
    from waam_model.core.models import make_model
    base, _ = b.model()
    norm = base.normalisation()
    steps = 100 if b.quick else 2000
    block = 50
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    results = []
    try:
        for size in SIZES:
            for st in STRUCTURES:
                model = make_model(st, size, norm, seed=0).eval()
                pred = OnlinePredictor.from_model(model)
                u = random_inputs(model, steps + block, seed=size)
                ut = torch.as_tensor(u, dtype=model.u_mean.dtype)
                t_np, t_th = [], []
                pc = time.perf_counter_ns
                with torch.no_grad():
                    pred.reset()
                    state = model.initial_state(1)
                    for k in range(block):  # warm-up
                        pred.step(u[k])
                        _, state = model.step(ut[k:k + 1], state)
                    for start in range(0, steps, block):
                        pred.reset()
                        for k in range(start, start + block):
                            t = pc()
                            pred.step(u[k])
                            t_np.append(pc() - t)
                        state = model.initial_state(1)
                        for k in range(start, start + block):
                            t = pc()
                            _, state = model.step(ut[k:k + 1], state)
                            t_th.append(pc() - t)
                s_np = stats(np.array(t_np) * 1e-9)
                s_th = stats(np.array(t_th) * 1e-9)
                results.append({'structure': st, 'size': size, 'torch': s_th, 'numpy': s_np,
                                'ratio_mean': s_th['mean'] / s_np['mean'],
                                'ratio_p50': s_th['p50'] / s_np['p50']})
    finally:
        torch.set_num_threads(threads)
    out = {'structures': list(STRUCTURES), 'sizes': list(SIZES), 'steps': steps,
           'torch_threads': 1, 'paper_gpu_ms': list(PAPER_GPU_MS), 'results': results}
    print('  mean per step [ms], torch single step / numpy fast path (ratio torch/numpy):')
    print('  %5s ' % 'size' + ''.join('%26s' % s for s in STRUCTURES))
    for size in SIZES:
        row = [r for r in results if r['size'] == size]
        print('  %5d ' % size + ''.join(
            '%26s' % ('%s / %s (%.1fx)' % (_ms(r['torch']['mean']), _ms(r['numpy']['mean']),
                                            r['ratio_mean'])) for r in row))
    r16 = next(r for r in results if r['structure'] == 'rnn' and r['size'] == 16)
    ok = r16['numpy']['mean'] <= PAPER_GPU_MS[0] * 1e-3
    b.check('inference', 'rnn16 numpy fast path mean per step (CPU)', r16['numpy']['mean'],
            's', '<= 0.12 ms (paper, GPU)', ok)
    return out


def _md_inference(w, r):
    w('Per control step on the CPU, %d steps per path, torch with %d thread, timed step by '
      'step in interleaved blocks of 50; freshly initialised models of each structure and '
      'size (the cost per step does not depend on the weight values). torch: `ProcessModel.step` (float32, no grad, no '
      'Jacobian: the paper\'s single-step forward; paper: 0.12-0.20 ms on a GPU). numpy: '
      '`OnlinePredictor.step` (state update, free response and Jacobian).'
      % (r['steps'], r['torch_threads']))
    w('')
    for title, key, fn in (
            ('torch single step, mean / p99 [ms]', 'torch', lambda s: '%s / %s' % (
                _ms(s['mean']), _ms(s['p99']))),
            ('numpy fast path, mean / p99 [ms]', 'numpy', lambda s: '%s / %s' % (
                _ms(s['mean']), _ms(s['p99']))),
            ('ratio torch / numpy (mean)', None, None)):
        w('**%s**' % title)
        w('')
        w('| size | ' + ' | '.join(r['structures']) + ' |')
        w('|---|' + '---|' * len(r['structures']))
        for size in r['sizes']:
            cells = []
            for st in r['structures']:
                x = next(q for q in r['results'] if q['structure'] == st and q['size'] == size)
                cells.append(fn(x[key]) if key else '%.1fx' % x['ratio_mean'])
            w('| %d | %s |' % (size, ' | '.join(cells)))
        w('')

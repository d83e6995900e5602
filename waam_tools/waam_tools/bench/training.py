"""Section 5 of `waam bench`, ``training``: time per training epoch and fine-tuning per layer.

The size-16 RNN on the default campaign data (or synthetic data of its size), with 1 and
the default number of torch threads, and fine-tuning between layers with the settings of
model_adapter.yaml; see :mod:`waam_tools.bench`.
"""
import math
import os

import numpy as np

from waam_tools.bench.common import _word, _yaml_params, Bench

FINETUNE_TARGET = 2.0
FINETUNE_BUDGET = 45.0


def _campaign_sequences(folder: str):
    """Layers of the default campaign: via load_sequences, or bag by bag if that fails."""
    from waam_model.data.sources import find_bags, load_sequences, read_bag_sequences
    try:
        return load_sequences([folder]), 'waam_model.data.sources.load_sequences'
    except ValueError as err:
        seqs = {}
        for bag in find_bags(folder):
            try:
                got = read_bag_sequences(bag)
            except Exception:  # noqa: B902 -- a bag being written may not be readable
                continue
            for q in got:
                seqs[q.key] = q  # a key seen twice: keep the last (the bag's own layer)
        if not seqs:
            raise
        return list(seqs.values()), ('load_sequences refused the data (%s); read bag by bag '
                                     'with read_bag_sequences, duplicate (build, layer) keys '
                                     'dropped (last kept)' % err)


def bench_training(b: Bench) -> dict:
    import torch
    from waam_model.core.dataset import compute_normalisation, make_synthetic, split_by_group
    from waam_model.core.finetune import finetune
    from waam_model.core.models import make_model
    folder = os.path.join('runs', 'campaign-default', 'bags')
    note = ''
    seqs = None
    if os.path.isdir(folder):
        try:
            seqs, note = _campaign_sequences(folder)
            source = 'campaign'
        except Exception as err:  # noqa: B902
            note = 'campaign data unreadable (%s); ' % err
    if seqs is None:
        seqs = make_synthetic(n_seq=63, n_steps=300, seed=0, n_builds=21)
        source = 'synthetic'
        note += ('synthetic data of the size of a default campaign (21 walls x 3 layers = 63 '
                 'layers x 300 samples, core.dataset.make_synthetic)')
    tr, va = split_by_group(seqs, 0.2, seed=0, by='layer')
    data = {'source': source, 'inputs': os.path.abspath(folder) if source == 'campaign'
            else None, 'n_layers': len(seqs), 'n_samples': int(sum(len(q) for q in seqs)),
            'n_train': len(tr), 'n_val': len(va), 'note': note}
    print('  data: %s, %d layers, %d samples (%d train / %d validation layers); %s'
          % (source, data['n_layers'], data['n_samples'], len(tr), len(va), note))
    threads = torch.get_num_threads()
    norm = compute_normalisation(tr)
    runs = []
    settings = [1] + ([threads] if threads > 1 else [])
    for th in settings:
        if b.train_epochs:
            cap_e, cap_s = b.train_epochs, math.inf
        elif th == 1:
            cap_e, cap_s = (10, 2.0) if b.quick else (200, 40.0)
        else:
            cap_e, cap_s = (4, 2.0) if b.quick else (100, 40.0)
        runs.append(_timed_training(make_model('rnn', 16, norm, seed=0), tr, va, th, cap_e,
                                    cap_s, chunk=2 if b.quick else 20))
    torch.set_num_threads(threads)
    best = min(runs, key=lambda r: r['per_epoch_s'])
    out = {'data': data, 'runs': runs, 'torch_threads': best['torch_threads'],
           'torch_threads_default': threads, 'epochs_run': best['epochs_run'],
           'seconds': best['seconds'], 'per_epoch_s': best['per_epoch_s'],
           'epochs_5000_s': best['epochs_5000_s'],
           'epochs_5000_source': best['epochs_5000_source']}
    for r in runs:
        print('  training, %d torch thread(s): %d epochs in %.1f s = %.1f ms per epoch; 5000 '
              'epochs: %.0f s (%s)' % (r['torch_threads'], r['epochs_run'], r['seconds'],
                                       1e3 * r['per_epoch_s'], r['epochs_5000_s'],
                                       r['epochs_5000_source']))
    # fine-tuning between layers: the node's settings, and every weight (the paper's wording,
    # the slow case) when the node fits the offset only
    p = _yaml_params('waam_model:model_adapter.yaml')
    base, _ = b.model()
    layer = min(seqs, key=lambda q: abs(len(q) - 150))
    repeats = 1 if b.quick else 5
    scopes = [p.get('scope', 'all')] + (['all'] if p.get('scope', 'all') != 'all' else [])
    torch.set_num_threads(int(p.get('threads', 1)))
    try:
        for scope in scopes:
            secs, done, acc = [], [], []
            for _ in range(repeats):
                r = finetune(base, [layer], lam=p['regularisation'], epochs=p['epochs'],
                             lr=p['learning_rate'], holdout_frac=p['holdout_fraction'],
                             seed=p['seed'], max_seconds=p['max_seconds'], scope=scope,
                             max_sensitivity_ratio=p.get('max_sensitivity_ratio', 0.0))
                secs.append(r.seconds)
                done.append(len(r.loss))
                acc.append(bool(r.accepted))
            # the offset of a recurrent model is solved in one step (2 loss values)
            complete = scope != 'all' or min(done) == int(p['epochs'])
            ok = max(secs) < FINETUNE_TARGET and complete
            params = {k: p[k] for k in ('regularisation', 'epochs', 'learning_rate',
                                        'holdout_fraction', 'max_seconds',
                                        'max_sensitivity_ratio', 'seed', 'threads') if k in p}
            params['scope'] = scope
            key = 'finetune' if scope == scopes[0] else 'finetune_all_weights'
            out[key] = {
                'params': params, 'samples': len(layer), 'layer': list(layer.key),
                'repeats': repeats, 'seconds': secs, 'median_s': float(np.median(secs)),
                'max_s': max(secs), 'epochs_done': done, 'accepted': acc,
                'budget_s': FINETUNE_BUDGET, 'target_s': FINETUNE_TARGET, 'pass': ok}
            print('  fine-tuning (scope %s): one layer of %d samples, %d thread(s): median '
                  '%.3f s, max %.3f s over %d run(s) (inter-layer budget %.0f s)'
                  % (scope, len(layer), p.get('threads', 1), out[key]['median_s'],
                     max(secs), repeats, FINETUNE_BUDGET))
            b.check('training', 'fine-tuning on one layer (scope %s), slowest of %d'
                    % (scope, repeats), max(secs), 's', '< 2 s', ok,
                    shown='%.2f s' % max(secs))
    finally:
        torch.set_num_threads(threads)
    return out


def _timed_training(model, tr, va, threads, max_epochs, max_seconds, chunk) -> dict:
    """Train for max_epochs, or in chunks until max_seconds is spent; time per epoch."""
    import torch
    from waam_model.core.training import train
    torch.set_num_threads(threads)
    done, secs = 0, 0.0
    if max_epochs >= 5000 or not math.isfinite(max_seconds):
        secs = train(model, tr, va, epochs=max_epochs, progress=False, log_every=10).seconds
        done = max_epochs
    n = min(2, max_epochs)  # a first short chunk tells the speed; then fill the cap
    while done < max_epochs and secs < max_seconds:
        secs += train(model, tr, va, epochs=n, progress=False, log_every=10,
                      restore_best=False).seconds
        done += n
        per = secs / done
        n = int(min(chunk, max_epochs - done, max(1, (max_seconds - secs) // per)))
    per = secs / done
    return {'torch_threads': threads, 'epochs_run': done, 'seconds': secs, 'per_epoch_s': per,
            'epochs_5000_s': secs if done == 5000 else per * 5000,
            'epochs_5000_source': 'actual' if done == 5000 else 'extrapolated'}


def _md_training(w, r):
    d = r['data']
    w('Data: %s, %d layers, %d samples, split 80/20 by layer (%d / %d). %s' % (
        d['source'], d['n_layers'], d['n_samples'], d['n_train'], d['n_val'], d['note']))
    w('')
    w('Size-16 RNN, `core.training.train` (Adam, full batch, validation every 10 epochs), '
      'with 1 torch thread and with the default thread count (%d), one after the other:'
      % r['torch_threads_default'])
    w('')
    w('| torch threads | epochs run | seconds | per epoch [ms] | 5000 epochs [s] |')
    w('|---|---|---|---|---|')
    for q in r['runs']:
        w('| %d | %d | %.1f | %.1f | %.0f (%s) |' % (
            q['torch_threads'], q['epochs_run'], q['seconds'], 1e3 * q['per_epoch_s'],
            q['epochs_5000_s'], q['epochs_5000_source']))
    if len(r['runs']) > 1:
        w('')
        w('Default threads / 1 thread, per epoch: %.1fx (on a loaded machine the intra-op '
          'threads of torch compete with the other work).'
          % (r['runs'][1]['per_epoch_s'] / r['runs'][0]['per_epoch_s']))
    w('')
    for key in ('finetune', 'finetune_all_weights'):
        if key not in r:
            continue
        f = r[key]
        w('Fine-tuning between layers (`core.finetune.finetune`, %s: %s) on one layer of %d '
          'samples (%s layer %s): %s s per run (median %.3f s, slowest %.3f s), loss values '
          '%s, accepted %s. Budget between layers %.0f s; target < 2 s: **%s**.'
          % ('settings of model_adapter.yaml' if key == 'finetune'
             else 'the same with every weight', f['params'], f['samples'], f['layer'][0],
             f['layer'][1], ', '.join('%.3f' % s for s in f['seconds']), f['median_s'],
             f['max_s'], f['epochs_done'], f['accepted'], f['budget_s'], _word(f['pass'])))
        w('')

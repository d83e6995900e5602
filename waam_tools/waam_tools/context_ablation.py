"""``waam ablation --context``: which context inputs earn their place.

On one split (and the ``--test-builds``, if given) the first structure and size of the
ablation are trained with the paper's inputs (v_T, v_W), with all the context the data
have, and with all of it but one input at a time. Each run reports the validation and
test errors; an input earns its place when leaving it out raises the error. Written as
``DIR/context_ablation.md`` and ``DIR/context_ablation.json`` (keys: ``job``, ``created``,
``structure``, ``size``, ``epochs``, ``split``, ``runs`` [{``label``, ``inputs``,
``validation``, ``test``, ``best_epoch``, ``seconds``}], ``files``; errors in m).
"""
import argparse
from typing import List

from waam_common.tables import format_table

from waam_model.core import compute_normalisation, evaluate, make_model, select, train
from waam_model.core.context import available, PAPER_INPUTS


def input_sets(context: List[str]) -> List[tuple]:
    """(label, inputs) of the runs: paper, all context, all but each one."""
    full = PAPER_INPUTS + tuple(context)
    sets = [('paper', PAPER_INPUTS), ('all context', full)]
    if len(context) > 1:
        sets += [('without ' + name, PAPER_INPUTS + tuple(c for c in context if c != name))
                 for name in context]
    return sets


def run_context_ablation(args: argparse.Namespace, ds, tools) -> int:
    """The runs on the prepared data set ``ds`` (``tools``: the ``waam_tools.train`` module)."""
    tr, va = ds.train_sequences(), ds.val_sequences()
    te = select(ds.sequences, ds.split.get('test', []))
    structure, size = args.structures[0], args.sizes[0]
    if args.model_inputs.strip() in ('paper', 'context'):
        have = available(tr)
        context = [n for n in tools.ABLATION_CONTEXT if n in have]
    else:
        context = list(tools.model_inputs(args, tr)[2:])
    runs = []
    for label, inputs in input_sets(context):
        norm = compute_normalisation(tr, inputs)
        model = make_model(structure, size, norm, seed=args.seed, inputs=inputs)
        res = train(model, tr, va, epochs=args.epochs, lr=args.lr, seed=args.seed,
                    progress=not args.no_progress, device=args.device,
                    patience=args.patience)
        runs.append({'label': label, 'inputs': list(inputs),
                     'validation': evaluate(model, va) if va else None,
                     'test': evaluate(model, te) if te else None,
                     'best_epoch': res.best_epoch, 'seconds': res.seconds})
        print(f'[{len(runs)}] {label}: done in {res.seconds:.1f} s', flush=True)
    rows = []
    for r in runs:
        v, t = r['validation'] or {}, r['test'] or {}
        rows.append([r['label'], tools._fmt(v.get('mae_dh'), 1e3), tools._fmt(v.get('mae_w'), 1e3),
                     tools._fmt(t.get('mae_dh'), 1e3), tools._fmt(t.get('mae_w'), 1e3)])
    table = format_table(['inputs', 'validation MAE dh [mm]', 'validation MAE w [mm]',
                          'test MAE dh [mm]', 'test MAE w [mm]'], rows)
    files = {'markdown': args.out / 'context_ablation.md',
             'json': args.out / 'context_ablation.json'}
    report = {'job': 'context_ablation', 'created': tools._now(), 'structure': structure,
              'size': size, 'epochs': args.epochs, 'split': tools._split_info(args, ds),
              'runs': runs, 'files': files}
    files['markdown'].write_text(
        f'# Context ablation ({report["created"]})\n\n'
        f'{tools._data_line(ds, tr, va, args.split_by)}.\n'
        f'{structure.upper()}{size}, {args.epochs} epochs at most, seed {args.seed}. '
        f'Context the data have: {", ".join(context) or "none"}.\n\n{table}\n')
    tools.write_json(files['json'], report)
    if args.json:
        tools.write_json(args.json, report)
    print(table)
    print(f'wrote {files["markdown"]}, {files["json"]}')
    return 0

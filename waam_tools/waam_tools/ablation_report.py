"""Tables and figures of ``waam ablation`` (the structure x size grid; see
:mod:`waam_tools.train`)."""
import math
from pathlib import Path
from typing import Iterable, List, Optional

import numpy as np

from waam_common.tables import format_table

#: Size whose errors the tables and the error figure show (the closest one run).
ERROR_SIZE = 16


def _fmt(x: Optional[float], scale: float = 1.0, spec: str = '.3f') -> str:
    """``x * scale`` formatted with ``spec``; ``n/a`` for None/NaN."""
    if x is None or not math.isfinite(x):
        return 'n/a'
    return format(x * scale, spec)


def _error_row(label: str, m: Optional[dict]) -> List[str]:
    m = m or {}
    return [label] + [_fmt(m.get(k), 1e3) for k in ('mae_dh', 'p95_dh', 'mae_w', 'p95_w')]


ERROR_HEADERS = ('model', 'mean abs err dh [mm]', 'p95 abs err dh [mm]', 'mean abs err w [mm]',
                 'p95 abs err w [mm]')


def closest_size(sizes: Iterable[int], target: int = ERROR_SIZE) -> int:
    """The size in ``sizes`` closest to ``target`` (the smaller one on a tie)."""
    return min(sizes, key=lambda n: (abs(n - target), n))


def _grid_table(structures, sizes, runs, key: str, scale: float, spec: str) -> str:
    by = {(r['structure'], r['size']): r for r in runs}
    rows = [[str(n)] + [_fmt(by[(s, n)][key], scale, spec) for s in structures] for n in sizes]
    return format_table(['size'] + [s.upper() for s in structures], rows)


def ablation_tables(report: dict) -> List[tuple]:
    """``[(title, markdown table)]`` of an ablation report (the ``ablation.json`` content)."""
    st, sz, runs = report['structures'], report['sizes'], report['runs']
    es = report['error_size']
    err_rows = [_error_row(f'{r["structure"].upper()}{es}', r) for r in runs if r['size'] == es]
    if report['loglog'] is not None:
        err_rows.append(_error_row('log-log', report['loglog']))
    t = report['timing']
    timing = f'{t["device"]}, {t["torch_threads"]} torch thread(s), mean of {t["steps"]} steps'
    return [
        ('Validation MSE (outputs normalised with the training std, dimensionless)',
         _grid_table(st, sz, runs, 'mse_norm', 1.0, '.4g')),
        (f'Validation absolute prediction error at size {es} (mm)',
         format_table(ERROR_HEADERS, err_rows)),
        (f'Single-step inference time, torch forward ProcessModel.step (ms; {timing})',
         _grid_table(st, sz, runs, 'torch_step_s', 1e3, '.4f')),
        (f'Single-step inference time, NumPy fast path OnlinePredictor.step with the Jacobian '
         f'(ms; {timing})',
         _grid_table(st, sz, runs, 'numpy_step_s', 1e3, '.4f')),
    ]


def plot_mse(report: dict, path) -> Path:
    """Validation MSE vs size, one line per structure (PNG, Agg backend)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4.5, 3.4), layout='constrained')
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    sizes = report['sizes']
    for s in report['structures']:
        pts = sorted((r['size'], r['mse_norm']) for r in report['runs'] if r['structure'] == s)
        ax.plot([p[0] for p in pts], [np.nan if p[1] is None else p[1] for p in pts],
                marker='o', label=s.upper())
    ax.set_xscale('log')
    ax.set_yscale('log')
    ax.set_xticks(sizes)
    ax.set_xticks([], minor=True)
    ax.set_xticklabels([str(n) for n in sizes])
    ax.set_xlabel('hidden size / NARX history length [-]')
    ax.set_ylabel('validation MSE, normalised [-]')
    ax.grid(True, which='both', alpha=0.3)
    ax.legend()
    fig.savefig(path, dpi=150)
    return Path(path)


def plot_errors(report: dict, path) -> Path:
    """Mean (bars) and 95th-percentile (dots) absolute errors of dh and w in mm (PNG, Agg)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    es = report['error_size']
    rows = [(r['structure'].upper(), r) for r in report['runs'] if r['size'] == es]
    if report['loglog'] is not None:
        rows.append(('log-log', report['loglog']))
    fig = Figure(figsize=(6.5, 3.2), layout='constrained')
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2)
    x = np.arange(len(rows))
    for ax, ch, label in zip(axes, ('dh', 'w'), ('$\\Delta h$', '$w$')):
        mean = [np.nan if m[f'mae_{ch}'] is None else m[f'mae_{ch}'] * 1e3 for _, m in rows]
        p95 = [np.nan if m[f'p95_{ch}'] is None else m[f'p95_{ch}'] * 1e3 for _, m in rows]
        ax.bar(x, mean, width=0.6, label='mean',
               color=['tab:gray' if name == 'log-log' else 'tab:blue' for name, _ in rows])
        ax.plot(x, p95, 'o', color='tab:red', label='95th percentile')
        ax.set_xticks(x)
        ax.set_xticklabels([name for name, _ in rows])
        ax.set_ylabel(f'absolute error of {label} [mm]')
        ax.set_title(f'{label} prediction error (size {es})')
        ax.grid(True, axis='y', alpha=0.3)
    axes[0].legend()
    fig.savefig(path, dpi=150)
    return Path(path)

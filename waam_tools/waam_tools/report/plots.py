"""The PNG figures of the report (matplotlib on an Agg canvas, no pyplot state).

SDs per layer, the outputs and inputs of the early and late layer, the model
characteristics, the prediction error of the original and the fine-tuned model and the
finished walls, each drawn from the series of
:func:`waam_tools.report.analysis._evaluate`, axes in mm, mm/s, degC and s. The PNGs
carry no Software entry, so the same data give byte-identical files.
"""
import math
import os
from typing import Dict, List

import numpy as np

from waam_tools.report.analysis import _vpd, CONTROL_PERIOD, LABELS, MM, U_STAR

COLORS = {'baseline': 'tab:gray', 'loglog': 'tab:orange', 'rnn': 'tab:blue',
          'rnn_adaptive': 'tab:green'}
FIGURES = {'sd_per_layer': 'sd_per_layer.png', 'layer_outputs': 'layer_outputs.png',
           'layer_inputs': 'layer_inputs.png', 'state_norm': 'state_norm.png',
           'constant_input': 'constant_input.png', 'spectral_radius': 'spectral_radius.png',
           'thermal_sd': 'thermal_sd.png', 'prediction_error': 'prediction_error.png',
           'walls': 'walls.png', 'wall_ends': 'wall_ends.png'}
END_VIEW = 0.010        # m, the length at each wall end the wall-ends figure shows
PNG_METADATA = {'Software': None}


def _label(build_id: str, strategy: str, strategies: List[str]) -> str:
    name = LABELS.get(strategy, strategy)
    return name if strategies.count(strategy) == 1 else '%s (%s)' % (name, build_id)


def _figure(figsize):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=figsize, layout='constrained')
    FigureCanvasAgg(fig)
    return fig


def _save(fig, out_dir: str, name: str) -> str:
    fig.savefig(os.path.join(out_dir, FIGURES[name]), dpi=100, metadata=PNG_METADATA)
    return FIGURES[name]


def _plot_per_layer(out_dir, series, name, panels) -> str:
    """One panel per (key, title, scale, unit), one line per build against the layer."""
    from matplotlib.ticker import MaxNLocator
    strategies = [e['strategy'] for e, _ in series['stats']]
    fig = _figure((9.0, 3.2 * math.ceil(len(panels) / 2)))
    axes = np.atleast_1d(fig.subplots(math.ceil(len(panels) / 2), min(2, len(panels))))
    for ax, (key, title, scale, unit) in zip(axes.flat, panels):
        for e, stats in series['stats']:
            ax.plot([st.layer + 1 for st in stats], [getattr(st, key) * scale for st in stats],
                    marker='o', ms=3, color=COLORS.get(e['strategy']),
                    label=_label(e['build_id'], e['strategy'], strategies))
        ax.set_title(title)
        ax.set_xlabel('layer')
        ax.set_ylabel(unit)
        ax.set_ylim(bottom=0.0)
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(True, alpha=0.3)
    axes.flat[0].legend(fontsize='small')
    return _save(fig, out_dir, name)


def _plot_outputs(out_dir, series) -> str:
    fig = _figure((9.0, 6.4))
    axes = fig.subplots(2, 2)
    for row, ld in zip(axes, series['picked']):
        rec, s = ld.record, ld.record['s'] * MM
        for ax, key, sym in ((row[0], 'layer_height', '\\Delta h'), (row[1], 'width', 'w')):
            pred = 'predicted_layer_height' if key == 'layer_height' else 'predicted_width'
            tgt = 'target_layer_height' if key == 'layer_height' else 'target_width'
            ax.plot(s, rec[key] * MM, label='$%s$ measured' % sym)
            ax.plot(s, rec[pred] * MM, '--', label='$\\hat %s$ predicted' % sym)
            ax.plot(s, rec[tgt] * MM, ':', color='k', label='$%s^*$ target' % sym)
            ax.set_title('Layer %d: $%s$' % (ld.layer + 1, sym))
            ax.set_xlabel('s [mm]')
            ax.set_ylabel('$%s$ [mm]' % sym)
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize='small')
    return _save(fig, out_dir, 'layer_outputs')


def _plot_inputs(out_dir, series) -> str:
    fig = _figure((9.0, 6.4))
    axes = fig.subplots(3, 2, sharex='col')
    for col, ld in enumerate(series['picked']):
        rec, s = ld.record, ld.record['s'] * MM
        for ax, y, unit, title in ((axes[0, col], rec['torch_speed'] * MM, '$v_T$ [mm/s]',
                                    '$v_T$'),
                                   (axes[1, col], rec['wire_feed_rate'] * MM, '$v_W$ [mm/s]',
                                    '$v_W$'),
                                   (axes[2, col], _vpd(ld), 'VPD $v_W/v_T$ [-]', 'VPD')):
            ax.plot(s, y)
            ax.set_title('Layer %d: %s' % (ld.layer + 1, title))
            ax.set_ylabel(unit)
            ax.grid(True, alpha=0.3)
        axes[2, col].set_xlabel('s [mm]')
    return _save(fig, out_dir, 'layer_inputs')


def _plot_models(out_dir, series) -> Dict[str, str]:
    from matplotlib import colormaps
    files = {}
    fig = _figure((5.0, 3.4))
    ax = fig.subplots()
    cmap = colormaps['viridis']
    n = max(len(series['state_norm']) - 1, 1)
    for j, (layer, norms) in enumerate(series['state_norm']):
        ax.plot(np.arange(len(norms) + 1) * CONTROL_PERIOD, np.r_[0.0, norms], color=cmap(j / n),
                lw=0.8, label='layer %d' % (layer + 1) if j in (0, n) else None)
    ax.set_xlabel('t since arc on [s]')
    ax.set_ylabel('$\\|x_k\\|$ [-]')
    ax.set_title('State norm evolution, every layer ($x_0 = 0$)')
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize='small')
    files['state_norm'] = _save(fig, out_dir, 'state_norm')
    y, target = series['constant_input']
    fig = _figure((5.0, 3.4))
    axes = fig.subplots(2, 1, sharex=True)
    t = np.arange(len(y)) * CONTROL_PERIOD
    for ax, j, sym in ((axes[0], 0, '\\Delta \\hat h'), (axes[1], 1, '\\hat w')):
        ax.plot(t, y[:, j] * MM, label='model output')
        ax.axhline(target[j] * MM, color='k', ls=':', lw=0.8, label='target (median recorded)')
        ax.set_ylabel('$%s$ [mm]' % sym)
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize='small')
    axes[0].set_title('Output under constant $u^* = (%.1f, %.1f)$ mm/s'
                      % (U_STAR[0] * MM, U_STAR[1] * MM))
    axes[1].set_xlabel('t [s]')
    files['constant_input'] = _save(fig, out_dir, 'constant_input')
    layer, radius = series['spectral_radius']
    fig = _figure((5.0, 3.2))
    ax = fig.subplots()
    ax.plot(np.arange(len(radius)) * CONTROL_PERIOD, radius)
    ax.axhline(1.0, color='r', ls='--', lw=0.8)
    ax.set_xlabel('t since arc on [s]')
    ax.set_ylabel('spectral radius of $A_k$ [-]')
    ax.set_title('Linearised state map along layer %d' % (layer + 1))
    ax.grid(True, alpha=0.3)
    files['spectral_radius'] = _save(fig, out_dir, 'spectral_radius')
    return files


def _plot_prediction_error(out_dir, rows) -> str:
    from matplotlib.ticker import MaxNLocator
    fig = _figure((9.0, 3.4))
    axes = fig.subplots(1, 2)
    x = [r['layer'] + 1 for r in rows]
    for ax, ch, sym in ((axes[0], 'dh', '\\Delta h'), (axes[1], 'w', 'w')):
        for kind, marker in (('original', 'o'), ('adapted', 's')):
            ax.plot(x, [r['%s_%s_mae' % (kind, ch)] * MM for r in rows], marker=marker, ms=3,
                    label='original model' if kind == 'original' else 'adaptive fine-tuning')
        ax.set_title('$%s$ prediction error' % sym)
        ax.set_xlabel('layer')
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_ylabel('mean $|%s - \\hat %s|$ [mm]' % (sym, sym))
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize='small')
    return _save(fig, out_dir, 'prediction_error')


def _plot_walls(out_dir, builds) -> str:
    strategies = [b.strategy for b in builds]
    fig = _figure((max(3.0 * len(builds), 4.0), 5.0))
    axes = np.atleast_2d(fig.subplots(2, len(builds), sharey='row', squeeze=False))
    for j, b in enumerate(builds):
        rec = b.layers[-1].record
        s, h = rec['s'] * MM, rec['total_height'] * MM
        order = np.argsort(s)
        s, h = s[order], h[order]
        color = COLORS.get(b.strategy, 'tab:purple')
        top, dev = axes[0, j], axes[1, j]
        top.fill_between(s, 0.0, h, color=color, alpha=0.7, lw=0)
        top.set_title('%s\nafter layer %d' % (_label(b.build_id, b.strategy, strategies),
                                              b.layers[-1].layer + 1))
        top.set_ylabel('h(s) [mm]')
        mean = np.nanmean(h) if np.isfinite(h).any() else 0.0
        dev.fill_between(s, 0.0, h - mean, color=color, alpha=0.7, lw=0)
        dev.axhline(0.0, color='k', lw=0.5)
        dev.set_ylabel('h(s) - mean [mm]')
        dev.set_xlabel('s [mm]')
        for ax in (top, dev):
            ax.grid(True, alpha=0.3)
    return _save(fig, out_dir, 'walls')


def _plot_wall_ends(out_dir, builds) -> str:
    """The first and the last END_VIEW of the wall, layer by layer: each layer's total
    height minus its mean over the middle (colour: the layer), one row per build."""
    import matplotlib
    import matplotlib.cm as cm
    strategies = [b.strategy for b in builds]
    fig = _figure((8.0, 2.6 * len(builds) + 0.6))
    axes = np.atleast_2d(fig.subplots(len(builds), 2, sharey=True, squeeze=False))
    n_max = max(len(b.layers) for b in builds)
    cmap = matplotlib.colormaps['viridis']
    for i, b in enumerate(builds):
        for ld in b.layers:
            s, h = ld.record['s'], ld.record['total_height']
            ok = np.isfinite(s) & np.isfinite(h)
            s, h = s[ok], h[ok]
            if s.size < 2:
                continue
            order = np.argsort(s)
            s, h = s[order], h[order]
            lo, hi = s[0], s[-1]
            mid = (s > lo + END_VIEW) & (s < hi - END_VIEW)
            if not mid.any():
                continue
            rel = (h - np.mean(h[mid])) * MM
            color = cmap(ld.layer / max(n_max - 1, 1))
            near, far = s <= lo + END_VIEW, s >= hi - END_VIEW
            axes[i, 0].plot((s[near] - lo) * MM, rel[near], color=color, lw=0.8)
            axes[i, 1].plot((s[far] - lo) * MM, rel[far], color=color, lw=0.8)
        label = _label(b.build_id, b.strategy, strategies)
        axes[i, 0].set_title('%s: the s = 0 end' % label, fontsize='small')
        axes[i, 1].set_title('%s: the s = L end' % label, fontsize='small')
        axes[i, 0].set_ylabel('h(s) - middle [mm]')
        for ax in axes[i]:
            ax.axhline(0.0, color='k', lw=0.5)
            ax.grid(True, alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel('s [mm]')
    sm = cm.ScalarMappable(cmap=cmap)
    sm.set_clim(1, n_max)
    fig.colorbar(sm, ax=axes.ravel().tolist(), label='layer')
    return _save(fig, out_dir, 'wall_ends')

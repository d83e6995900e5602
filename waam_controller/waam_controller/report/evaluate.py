"""The paper's Section IV from build bags: tables, figures, model characteristics (ROS-free).

:func:`evaluate` computes everything from :class:`~waam_controller.report.bags.BuildData`
(see :func:`~waam_controller.report.bags.load_build`) plus, for the model analyses, the model
files; :func:`write_report` writes ``report.md``, ``report.json`` and the PNG figures into a
folder. The same bags give byte-identical files (sorted keys, fixed formatting, no time
stamps, PNGs without a Software entry). ``waam evaluate`` (:func:`add_evaluate_parser`) is the
command-line job.

Per-layer statistics are recomputed with :func:`waam_controller.core.stats.layer_statistics`
from the valid ``/bead_geometry`` samples of each layer (``s``, ``total_height``, ``width``;
from the layer record's arrays when the bag has no bead geometry), the record's ``dh`` and
predictions, its temperature proxy (the ``/temperature_proxy`` samples of the layer when the
record has none) and the control steps' fallbacks, and compared with the recorded LayerStats.
Layer-averaged values use :func:`waam_controller.core.stats.build_summary`.

JSON keys (SI units: m, m/s, degC, s; NaN written as null; ``layer`` is the 0-based index of
the messages, the Markdown and the figures count layers from 1 as the paper does)::

    format            'waam-evaluation/1'
    units             {length, speed, temperature, time, state_norm}
    edge_exclusion    m excluded at each arc on/off end for the *_ex values (0.005)
    control_period    s per control period (0.1), the time base of the model figures
    builds            [{build_id, bag, strategy, n_layers, layer_indices, model_versions,
                        n_fallbacks, diagnostics {warnings, errors, by_source {name: n}},
                        notes [str], stats_source ('bead_geometry' | 'layer_record'),
                        stats_check {checked, layers, mismatches [{layer, field, recorded,
                        recomputed}]}, summary (build_summary), height_sd_by_edge [{edge,
                        height_sd}] (layer-averaged height SD with `edge` m excluded at each
                        end, for each of EDGE_STEPS), layers [LayerStatistics]}]
    sd_table          [{strategy, builds [build_id], layers, height_sd, width_sd,
                        height_sd_ex, width_sd_ex,       (the paper's height/width SD Table)
                        mean_width, last_width}]         (the width level the SDs miss)
    thermal_table     [{strategy, builds, layers, temperature_sd}]  (the thermal SD Table)
    layer_profiles    {build_id, strategy, why, layers [{requested, layer, note,
                        dh_target_mae, w_target_mae, dh_prediction_mae, w_prediction_mae,
                        vpd_min, vpd_max}]}  (layers 2 and 21 or the nearest ones)
    model_analysis    {available, reason, model, structure, size, build_id,
                        state_norm [{layer, peak, peak_time, final}],
                        constant_input {u, n_steps, final_output [dh, w], target [dh*, w*]
                        (median of the build's recorded targets), settling_time},
                        spectral_radius {layer, max, periods_above_one,
                        last_above_one_time}}            (model keys only when available)
    prediction_error  {available, reason, build_id, base_model, layers [{layer,
                        model_version, original_dh_mae, original_w_mae, adapted_dh_mae,
                        adapted_w_mae}], mean {same four keys},
                        adapted_better_share {dh, w}: of the layers printed with a
                        fine-tuned version, the share where it predicted better,
                        adapted_layers: how many layers that is}
    walls             [{build_id, strategy, layer, mean_height, min_height, max_height,
                        peak_to_valley}]                 (h(s) after the last layer)
    warnings          [str]
    files             {markdown, json, figures {name: file}}   (write_report only)
"""
import argparse
import dataclasses
import json
import math
import os
import sys
from typing import Dict, List, Optional, Sequence

import numpy as np
from waam_common.tables import format_table

from waam_controller.core.stats import build_summary, layer_statistics
from waam_controller.report.bags import BagError, BuildData, find_bags, LayerData, \
    load_build, STATS_FIELDS

MM = 1e3                          # mm per m (and mm/s per m/s)
EDGE_EXCLUSION = 0.005            # m, excluded at each arc on/off end (the paper's 5 mm)
EDGE_STEPS = (0.0, 0.001, 0.002, 0.003, 0.005)  # m, exclusions of the height-SD-by-edge table
CONTROL_PERIOD = 0.1              # s, 10 Hz control
U_STAR = (0.0075, 0.0635)         # m/s, the paper's nominal input u* = (v_T, v_W)
CONSTANT_INPUT_STEPS = 200        # control periods of the constant-input run (20 s)
EARLY_LATE = (1, 20)              # layer indices of the paper's layers 2 and 21
STRATEGY_ORDER = ('baseline', 'loglog', 'rnn', 'rnn_adaptive')
CLOSED_LOOP = ('loglog', 'rnn', 'rnn_adaptive')
LABELS = {'baseline': 'Baseline', 'loglog': 'Log-log', 'rnn': 'RNN',
          'rnn_adaptive': 'RNN-Adaptive'}
COLORS = {'baseline': 'tab:gray', 'loglog': 'tab:orange', 'rnn': 'tab:blue',
          'rnn_adaptive': 'tab:green'}
SD_KEYS = ('height_sd', 'width_sd', 'height_sd_ex', 'width_sd_ex')
FIGURES = {'sd_per_layer': 'sd_per_layer.png', 'layer_outputs': 'layer_outputs.png',
           'layer_inputs': 'layer_inputs.png', 'state_norm': 'state_norm.png',
           'constant_input': 'constant_input.png', 'spectral_radius': 'spectral_radius.png',
           'thermal_sd': 'thermal_sd.png', 'prediction_error': 'prediction_error.png',
           'walls': 'walls.png'}
PNG_METADATA = {'Software': None}
# recorded and recomputed LayerStats agree within this (float64 round trip of the same sums)
REL_TOL, ABS_TOL = 1e-9, 1e-12


# ------------------------------------------------------------------------ statistics
def _same(a: float, b: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return math.isclose(a, b, rel_tol=REL_TOL, abs_tol=ABS_TOL)


def _temperature(ld: LayerData) -> np.ndarray:
    """degC: the record's temperature proxy, else the proxy samples received in the layer."""
    return ld.record['temperature'] if ld.record['temperature'].size else ld.temperature


def recompute_layer(ld: LayerData, from_geometry: bool = True):
    """LayerStatistics of one layer recomputed from the bag (m, degC).

    SDs and the mean width come from the valid bead-geometry samples (``from_geometry``) or
    the record's arrays; the prediction errors compare the record's predictions with its
    measured ``dh`` and ``w`` sample by sample.
    """
    rec = ld.record
    src = ld.geometry if from_geometry else rec
    geo = layer_statistics(ld.layer, ld.direction, ld.path_length, src['s'],
                           src['total_height'], src['width'], rec['layer_height'],
                           temperature=_temperature(ld), fallback_count=ld.fallback_count,
                           edge_exclusion=EDGE_EXCLUSION)
    pred = layer_statistics(ld.layer, ld.direction, ld.path_length, rec['s'],
                            rec['total_height'], rec['width'], rec['layer_height'],
                            rec['predicted_layer_height'], rec['predicted_width'],
                            edge_exclusion=EDGE_EXCLUSION)
    return dataclasses.replace(geo, dh_prediction_mae=pred.dh_prediction_mae,
                               w_prediction_mae=pred.w_prediction_mae)


def _check(ld: LayerData, st) -> List[dict]:
    got = st.as_dict()
    return [{'layer': ld.layer, 'field': f, 'recorded': ld.stats[f], 'recomputed': got[f]}
            for f in STATS_FIELDS if not _same(float(ld.stats[f]), float(got[f]))]


def _mismatch_groups(mismatches) -> List[tuple]:
    """``[(field, [mismatch, ...])]`` in the order of the LayerStats fields."""
    groups = [(f, [m for m in mismatches if m['field'] == f]) for f in STATS_FIELDS]
    return [g for g in groups if g[1]]


def _diagnostics(build: BuildData) -> dict:
    by_source: Dict[str, int] = {}
    for d in build.diagnostics:
        by_source[d['name']] = by_source.get(d['name'], 0) + 1
    return {'warnings': sum(1 for d in build.diagnostics if d['level'] == 1),
            'errors': sum(1 for d in build.diagnostics if d['level'] >= 2),
            'by_source': by_source}


def _height_sd_by_edge(build: BuildData) -> List[dict]:
    """Layer-averaged height SD with each of `EDGE_STEPS` excluded at both ends (m).

    Shows how much of the full SD the last millimetres of the wall ends carry (the arc-off
    crater and the arc-on of the next layer at the same end), which no one-step controller
    reaches: the torch has passed them before an input change is laid down.
    """
    rows = []
    for edge in EDGE_STEPS:
        stats = []
        for ld in build.layers:
            src = ld.geometry if build.has_geometry else ld.record
            stats.append(layer_statistics(ld.layer, ld.direction, ld.path_length, src['s'],
                                          src['total_height'], src['width'],
                                          edge_exclusion=edge))
        summary = build_summary(stats)
        key = 'mean_height_sd' if edge == 0.0 else 'mean_height_sd_ex'
        rows.append({'edge': edge, 'height_sd': summary[key]})
    return rows


def _build_entry(build: BuildData):
    stats = [recompute_layer(ld, build.has_geometry) for ld in build.layers]
    mismatches = [m for ld, st in zip(build.layers, stats) for m in _check(ld, st)] \
        if build.has_geometry else []
    entry = {
        'build_id': build.build_id, 'bag': build.path, 'strategy': build.strategy,
        'n_layers': len(build.layers), 'layer_indices': [ld.layer for ld in build.layers],
        'model_versions': list(build.model_versions), 'n_fallbacks': build.n_fallbacks,
        'diagnostics': _diagnostics(build), 'notes': list(build.notes),
        'stats_source': 'bead_geometry' if build.has_geometry else 'layer_record',
        'stats_check': {'checked': build.has_geometry, 'layers': len(stats),
                        'mismatches': mismatches},
        'summary': build_summary(stats), 'height_sd_by_edge': _height_sd_by_edge(build),
        'layers': [st.as_dict() for st in stats]}
    return entry, stats


def _strategy_key(strategy: str):
    rank = STRATEGY_ORDER.index(strategy) if strategy in STRATEGY_ORDER else len(STRATEGY_ORDER)
    return rank, strategy


def _tables(pairs) -> tuple:
    """(SD table, thermal table) rows per strategy from ``[(build entry, stats)]``."""
    strategies = sorted({e['strategy'] for e, _ in pairs}, key=_strategy_key)
    sd, thermal = [], []
    for strategy in strategies:
        ids = [e['build_id'] for e, _ in pairs if e['strategy'] == strategy]
        layers = [st for e, stats in pairs if e['strategy'] == strategy for st in stats]
        summary = build_summary(layers)
        row = {'strategy': strategy, 'builds': ids, 'layers': summary['layers']}
        sd.append(dict(row, mean_width=summary['mean_width'],
                       last_width=summary['last_width'],
                       **{k: summary['mean_' + k] for k in SD_KEYS}))
        thermal.append(dict(row, temperature_sd=summary['mean_temperature_sd']))
    return sd, thermal


# ------------------------------------------------------------------------ layer choice
def _pick_build(builds: Sequence[BuildData]):
    """(build, why) for the layer figures and the model analyses."""
    for b in builds:
        if b.strategy == 'rnn':
            return b, "the RNN strategy's build"
    for b in builds:
        if b.strategy in CLOSED_LOOP:
            return b, 'no RNN build: the first closed-loop build'
    return builds[0], 'no closed-loop build: the first build'


def _pick_layer(build: BuildData, wanted: int):
    """(LayerData, note): layer index ``wanted`` or the nearest one the build has."""
    have = [ld.layer for ld in build.layers]
    best = min(have, key=lambda i: (abs(i - wanted), i))
    note = '' if best == wanted else (
        'layer %d (index %d) is not in build %s; the nearest, layer %d (index %d), is shown'
        % (wanted + 1, wanted, build.build_id, best + 1, best))
    return build.layer(best), note


def _mae(a, b) -> float:
    d = np.abs(np.asarray(a, dtype=float) - np.asarray(b, dtype=float))
    d = d[np.isfinite(d)]
    return float(np.mean(d)) if d.size else math.nan


def _vpd(ld: LayerData) -> np.ndarray:
    """1: volume per distance v_W / v_T per control period (NaN where v_T is not > 0)."""
    vt = ld.record['torch_speed']
    with np.errstate(divide='ignore', invalid='ignore'):
        return np.where(vt > 0.0, ld.record['wire_feed_rate'] / vt, np.nan)


def _profiles(build: BuildData, why: str):
    out = {'build_id': build.build_id, 'strategy': build.strategy, 'why': why, 'layers': []}
    picked = []
    for wanted in EARLY_LATE:
        ld, note = _pick_layer(build, wanted)
        rec = ld.record
        vpd = _vpd(ld)
        vpd = vpd[np.isfinite(vpd)]
        out['layers'].append({
            'requested': wanted, 'layer': ld.layer, 'note': note,
            'dh_target_mae': _mae(rec['layer_height'], rec['target_layer_height']),
            'w_target_mae': _mae(rec['width'], rec['target_width']),
            'dh_prediction_mae': _mae(rec['layer_height'], rec['predicted_layer_height']),
            'w_prediction_mae': _mae(rec['width'], rec['predicted_width']),
            'vpd_min': float(vpd.min()) if vpd.size else math.nan,
            'vpd_max': float(vpd.max()) if vpd.size else math.nan})
        picked.append(ld)
    return out, picked


# ------------------------------------------------------------------------ models
def _inputs(ld: LayerData):
    """(u [T, 2] m/s, mask): the recorded inputs of the finite control periods."""
    u = np.column_stack([ld.record['torch_speed'], ld.record['wire_feed_rate']])
    mask = np.all(np.isfinite(u), axis=1)
    return u[mask], mask


def _load_predictor(path: str):
    """(OnlinePredictor, metadata) of a model file, or raises ModelFileError."""
    from waam_model.core.fastpath import OnlinePredictor
    from waam_model.core.io import load_model
    model, meta = load_model(path)
    return OnlinePredictor.from_model(model), meta


def _median(arrays) -> float:
    """Median of the finite values of several arrays (NaN if none)."""
    v = np.concatenate([np.asarray(a, dtype=float) for a in arrays] or [np.empty(0)])
    v = v[np.isfinite(v)]
    return float(np.median(v)) if v.size else math.nan


def _model_analysis(build: BuildData, early: LayerData, model_path: Optional[str], series):
    if not model_path:
        return {'available': False, 'reason': 'no model given (--model PATH)'}
    from waam_model.core.analysis import constant_input_response, settling_step, \
        spectral_radius_along, state_norms
    from waam_model.core.io import ModelFileError
    try:
        predictor, meta = _load_predictor(model_path)
    except ModelFileError as exc:
        return {'available': False, 'reason': 'cannot load the model: %s' % exc}
    norms = []
    series['state_norm'] = []
    for ld in build.layers:
        u, _ = _inputs(ld)
        if not len(u):
            continue
        n = state_norms(predictor, u)
        k = int(np.argmax(n))
        norms.append({'layer': ld.layer, 'peak': float(n[k]),
                      'peak_time': (k + 1) * CONTROL_PERIOD, 'final': float(n[-1])})
        series['state_norm'].append((ld.layer, n))
    y = constant_input_response(predictor, U_STAR, CONSTANT_INPUT_STEPS)
    target = [_median(ld.record[k] for ld in build.layers)
              for k in ('target_layer_height', 'target_width')]
    series['constant_input'] = (y, target)
    u, _ = _inputs(early)
    radius = spectral_radius_along(predictor, u) if len(u) else np.empty(0)
    series['spectral_radius'] = (early.layer, radius)
    above = np.nonzero(radius > 1.0)[0]
    return {
        'available': True, 'reason': '', 'model': str(model_path),
        'structure': meta['structure'], 'size': int(meta['size']), 'build_id': build.build_id,
        'state_norm': norms,
        'constant_input': {'u': list(U_STAR), 'n_steps': CONSTANT_INPUT_STEPS,
                           'final_output': [float(v) for v in y[-1]], 'target': target,
                           'settling_time': settling_step(y) * CONTROL_PERIOD},
        'spectral_radius': {'layer': early.layer,
                            'max': float(radius.max()) if radius.size else math.nan,
                            'periods_above_one': int(above.size),
                            'last_above_one_time': float(above[-1] * CONTROL_PERIOD)
                            if above.size else None}}


def _share(x: float) -> str:
    return 'n/a' if not math.isfinite(x) else '%.0f %%' % (100 * x)


def _prediction_error(builds: Sequence[BuildData], base_model_path: Optional[str], series):
    build = next((b for b in builds if b.strategy == 'rnn_adaptive'), None)
    if build is None:
        return {'available': False, 'reason': 'no rnn_adaptive build'}
    if not base_model_path:
        return {'available': False, 'reason': 'no original model given (--base-model PATH)',
                'build_id': build.build_id}
    from waam_model.core.io import ModelFileError
    try:
        predictor, _ = _load_predictor(base_model_path)
    except ModelFileError as exc:
        return {'available': False, 'reason': 'cannot load the original model: %s' % exc,
                'build_id': build.build_id}
    rows = []
    for ld in build.layers:
        rec = ld.record
        u, mask = _inputs(ld)
        yhat = predictor.simulate(u) if len(u) else np.empty((0, 2))
        orig = layer_statistics(ld.layer, ld.direction, ld.path_length, rec['s'][mask],
                                rec['total_height'][mask], rec['width'][mask],
                                rec['layer_height'][mask], yhat[:, 0], yhat[:, 1])
        adapted = recompute_layer(ld, from_geometry=False)
        rows.append({'layer': ld.layer, 'model_version': ld.model_version,
                     'original_dh_mae': orig.dh_prediction_mae,
                     'original_w_mae': orig.w_prediction_mae,
                     'adapted_dh_mae': adapted.dh_prediction_mae,
                     'adapted_w_mae': adapted.w_prediction_mae})
    keys = ('original_dh_mae', 'original_w_mae', 'adapted_dh_mae', 'adapted_w_mae')
    mean = {}
    for k in keys:
        v = np.array([r[k] for r in rows], dtype=float)
        v = v[np.isfinite(v)]
        mean[k] = float(np.mean(v)) if v.size else math.nan
    series['prediction_error'] = rows
    # the layers printed with a fine-tuned version: in how many did it predict better?
    first = min((r['model_version'] for r in rows), default=0)
    tuned = [r for r in rows if r['model_version'] > first]
    share = {}
    for name in ('dh', 'w'):
        pairs = [(r['adapted_%s_mae' % name], r['original_%s_mae' % name]) for r in tuned]
        pairs = [(a, o) for a, o in pairs if math.isfinite(a) and math.isfinite(o)]
        share[name] = (sum(a < o for a, o in pairs) / len(pairs)) if pairs else math.nan
    return {'available': True, 'reason': '', 'build_id': build.build_id,
            'base_model': str(base_model_path), 'layers': rows, 'mean': mean,
            'adapted_better_share': share, 'adapted_layers': len(tuned)}


def _walls(builds: Sequence[BuildData]) -> List[dict]:
    out = []
    for b in builds:
        last = b.layers[-1]
        h = last.record['total_height']
        h = h[np.isfinite(h)]
        lo, hi = (float(h.min()), float(h.max())) if h.size else (math.nan, math.nan)
        out.append({'build_id': b.build_id, 'strategy': b.strategy, 'layer': last.layer,
                    'mean_height': float(np.mean(h)) if h.size else math.nan,
                    'min_height': lo, 'max_height': hi, 'peak_to_valley': hi - lo})
    return out


def _evaluate(builds: Sequence[BuildData], model_path=None, base_model_path=None):
    """(report dict, plot series)."""
    builds = list(builds)
    if not builds:
        raise ValueError('evaluate: no builds given')
    pairs = [_build_entry(b) for b in builds]
    entries = [e for e, _ in pairs]
    sd, thermal = _tables(pairs)
    chosen, why = _pick_build(builds)
    profiles, picked = _profiles(chosen, why)
    series = {'stats': pairs, 'picked': picked, 'builds': builds}
    warnings = []
    for e in entries:
        for name, group in _mismatch_groups(e['stats_check']['mismatches']):
            warnings.append('build %s: the recorded LayerStats.%s differs from the value '
                            'recomputed from the bag in %d layer(s): %s'
                            % (e['build_id'], name, len(group),
                               ', '.join(str(m['layer'] + 1) for m in group)))
        if not e['stats_check']['checked']:
            warnings.append('build %s: no /bead_geometry in the bag; SDs from the layer '
                            'record arrays, not checked against LayerStats' % e['build_id'])
        if e['n_fallbacks']:
            warnings.append('build %s: the controller fell back in %d control periods'
                            % (e['build_id'], e['n_fallbacks']))
    warnings += [p['note'] for p in profiles['layers'] if p['note']]
    models = _model_analysis(chosen, picked[0], model_path, series)
    errors = _prediction_error(builds, base_model_path, series)
    if model_path and not models['available']:
        warnings.append('model analysis not evaluated: %s' % models['reason'])
    if base_model_path and not errors['available']:
        warnings.append('prediction error not evaluated: %s' % errors['reason'])
    report = {
        'format': 'waam-evaluation/1',
        'units': {'length': 'm', 'speed': 'm/s', 'temperature': 'degC', 'time': 's',
                  'state_norm': '1'},
        'edge_exclusion': EDGE_EXCLUSION, 'control_period': CONTROL_PERIOD,
        'builds': entries, 'sd_table': sd, 'thermal_table': thermal,
        'layer_profiles': profiles, 'model_analysis': models, 'prediction_error': errors,
        'walls': _walls(builds), 'warnings': warnings}
    return report, series


def evaluate(builds: Sequence[BuildData], model_path: Optional[str] = None,
             base_model_path: Optional[str] = None) -> dict:
    """Everything of the report as a dict (SI units; see the module docstring for the keys).

    ``model_path``: model file (stem, .pt or .json) for the state-norm, constant-input and
    spectral-radius analyses; ``base_model_path``: the original (not fine-tuned) model whose
    prediction error is compared with the adapted one in the rnn_adaptive build. Without
    them, or when a file cannot be loaded, those sections say why they are missing.
    """
    return _evaluate(builds, model_path, base_model_path)[0]


# ------------------------------------------------------------------------ output
def _jsonable(x):
    """Plain JSON types; non-finite floats -> None."""
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x) if math.isfinite(x) else None
    return x


def dumps(report: dict) -> str:
    """The report as deterministic JSON text (sorted keys, NaN -> null)."""
    return json.dumps(_jsonable(report), indent=2, sort_keys=True, allow_nan=False) + '\n'


def _fmt(x, scale: float = MM, spec: str = '.3f') -> str:
    """``x * scale`` formatted with ``spec``; ``n/a`` for None/NaN."""
    if x is None or not math.isfinite(x):
        return 'n/a'
    return format(x * scale, spec)




def sd_table_text(report: dict) -> str:
    """The paper's Table of layer-averaged height and width SD (mm), one row per strategy."""
    return format_table(
        ['strategy', 'height [mm]', 'width [mm]', 'height (EX) [mm]', 'width (EX) [mm]',
         'mean width [mm]', 'last layer width [mm]', 'layers', 'builds'],
        [[LABELS.get(r['strategy'], r['strategy'])]
         + [_fmt(r[k]) for k in SD_KEYS + ('mean_width', 'last_width')]
         + [str(r['layers']), ', '.join(r['builds'])] for r in report['sd_table']])


def height_by_edge_text(report: dict) -> str:
    """Layer-averaged height SD (mm) per build for each edge exclusion of `EDGE_STEPS`."""
    builds = report['builds']
    edges = [r['edge'] for r in builds[0]['height_sd_by_edge']] if builds else []
    return format_table(
        ['build', 'strategy'] + ['%g mm' % (e * MM) for e in edges],
        [[e['build_id'], LABELS.get(e['strategy'], e['strategy'])]
         + [_fmt(r['height_sd']) for r in e['height_sd_by_edge']] for e in builds])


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


def _markdown(report: dict, files: Dict[str, str]) -> str:
    lines = ['# WAAM build evaluation', '',
             'Layers are numbered from 1 as in the paper (JSON `layer` is the 0-based index). '
             'Lengths in mm, speeds in mm/s, temperatures in degC. EX: %.0f mm at each arc '
             'on/off end excluded.' % (report['edge_exclusion'] * MM), '', '## Builds', '',
             format_table(['build', 'strategy', 'bag', 'layers', 'model versions', 'fallbacks',
                           'diag. warnings', 'diag. errors', 'SD from'],
                          [[e['build_id'], e['strategy'], e['bag'], str(e['n_layers']),
                            ', '.join(str(v) for v in e['model_versions']) or '-',
                            str(e['n_fallbacks']), str(e['diagnostics']['warnings']),
                            str(e['diagnostics']['errors']), e['stats_source']]
                           for e in report['builds']]), '']
    notes = ['- %s: %s' % (e['build_id'], n) for e in report['builds'] for n in e['notes']]
    lines += notes + ([''] if notes else []) + ['## Height and width standard deviation', '',
              'Layer-averaged SD of the wall height h(s) and the bead width w(s).', '',
              sd_table_text(report), '', '![SD per layer](%s)' % files['sd_per_layer'], '',
              '### Height SD by edge exclusion', '',
              'Layer-averaged height SD with the given length excluded at each end: the '
              'difference between the columns is what the last millimetres of the wall '
              'carry.', '', height_by_edge_text(report), '',
              '### Check against the recorded LayerStats', '']
    for e in report['builds']:
        chk = e['stats_check']
        if not chk['checked']:
            lines.append('- %s: not checked (no /bead_geometry in the bag)' % e['build_id'])
        elif not chk['mismatches']:
            lines.append('- %s: all %d layers agree' % (e['build_id'], chk['layers']))
        else:
            lines.append('- %s: %d mismatches (SI units; first layer of each field shown):'
                         % (e['build_id'], len(chk['mismatches'])))
            lines += ['  - %s in %d layer(s), e.g. layer %d: recorded %.6g, recomputed %.6g'
                      % (name, len(group), group[0]['layer'] + 1, group[0]['recorded'],
                         group[0]['recomputed'])
                      for name, group in _mismatch_groups(chk['mismatches'])]
    lp = report['layer_profiles']
    lines += ['', '## Early and late layer (build %s, %s; %s)' % (lp['build_id'], lp['strategy'],
                                                                 lp['why']), '']
    lines += ['- %s' % p['note'] for p in lp['layers'] if p['note']]
    lines += ['', format_table(
        ['layer', 'dh vs dh* MAE [mm]', 'w vs w* MAE [mm]', 'dh vs dh^ MAE [mm]',
         'w vs w^ MAE [mm]', 'VPD min [-]', 'VPD max [-]'],
        [[str(p['layer'] + 1), _fmt(p['dh_target_mae']), _fmt(p['w_target_mae']),
          _fmt(p['dh_prediction_mae']), _fmt(p['w_prediction_mae']),
          _fmt(p['vpd_min'], 1.0, '.2f'), _fmt(p['vpd_max'], 1.0, '.2f')]
         for p in lp['layers']]), '',
        '![outputs](%s)' % files['layer_outputs'], '', '![inputs](%s)' % files['layer_inputs'],
        '', '## Model characteristics', '']
    ma = report['model_analysis']
    if not ma['available']:
        lines.append('Not evaluated: %s.' % ma['reason'])
    else:
        ci, sr = ma['constant_input'], ma['spectral_radius']
        peaks = [r['peak'] for r in ma['state_norm']]
        lines += [
            'Model %s (%s, size %d) re-run on the recorded inputs of build %s from x0 = 0 in '
            'each layer.' % (ma['model'], ma['structure'], ma['size'], ma['build_id']), '',
            '- state norm: peak %s .. %s over the layers' % (
                _fmt(min(peaks) if peaks else None, 1.0), _fmt(max(peaks) if peaks else None,
                                                               1.0)),
            '- constant u* = (%.1f, %.1f) mm/s for %d periods: dh -> %s mm, w -> %s mm '
            '(within 2 %% after %.1f s; median recorded targets dh* %s mm, w* %s mm)' % (
                ci['u'][0] * MM, ci['u'][1] * MM, ci['n_steps'], _fmt(ci['final_output'][0]),
                _fmt(ci['final_output'][1]), ci['settling_time'], _fmt(ci['target'][0]),
                _fmt(ci['target'][1])),
            '- spectral radius along layer %d: max %s, above 1 in %d periods%s' % (
                sr['layer'] + 1, _fmt(sr['max'], 1.0), sr['periods_above_one'],
                '' if sr['last_above_one_time'] is None
                else ', the last at t = %.1f s' % sr['last_above_one_time']), '',
            '![state norm](%s)' % files['state_norm'], '',
            '![constant input](%s)' % files['constant_input'], '',
            '![spectral radius](%s)' % files['spectral_radius']]
    lines += ['', '## Temperature proxy standard deviation', '', format_table(
        [LABELS.get(r['strategy'], r['strategy']) for r in report['thermal_table']],
        [[_fmt(r['temperature_sd'], 1.0, '.1f') for r in report['thermal_table']]]),
        '', 'Layer-averaged SD of the temperature proxy, degC.', '',
        '![thermal SD](%s)' % files['thermal_sd'], '',
        '## Prediction error of the original and the adaptively fine-tuned model', '']
    pe = report['prediction_error']
    if not pe['available']:
        lines.append('Not evaluated: %s.' % pe['reason'])
    else:
        keys = ('original_dh_mae', 'adapted_dh_mae', 'original_w_mae', 'adapted_w_mae')
        lines += ['Build %s; original: %s re-run on the recorded inputs (x0 = 0 each layer); '
                  'adapted: the predictions recorded by the version active in the layer.'
                  % (pe['build_id'], pe['base_model']), '', format_table(
                      ['layer', 'model version', 'dh original [mm]', 'dh adapted [mm]',
                       'w original [mm]', 'w adapted [mm]'],
                      [[str(r['layer'] + 1), str(r['model_version'])]
                       + [_fmt(r[k]) for k in keys] for r in pe['layers']]
                      + [['mean', ''] + [_fmt(pe['mean'][k]) for k in keys]]), '',
                  'Of the %d layers printed with a fine-tuned version, the adapted model '
                  'predicted dh better than the original in %s and w in %s.'
                  % (pe['adapted_layers'], _share(pe['adapted_better_share']['dh']),
                     _share(pe['adapted_better_share']['w'])), '',
                  '![prediction error](%s)' % files['prediction_error']]
    lines += ['', '## Finished walls', '', format_table(
        ['build', 'strategy', 'after layer', 'mean h [mm]', 'min h [mm]', 'max h [mm]',
         'peak to valley [mm]'],
        [[w['build_id'], w['strategy'], str(w['layer'] + 1), _fmt(w['mean_height']),
          _fmt(w['min_height']), _fmt(w['max_height']), _fmt(w['peak_to_valley'])]
         for w in report['walls']]), '', '![walls](%s)' % files['walls'], '',
        '## Warnings', '']
    lines += ['- %s' % w for w in report['warnings']] or ['none']
    return '\n'.join(lines) + '\n'


def write_report(builds: Sequence[BuildData], out_dir: str, model_path: Optional[str] = None,
                 base_model_path: Optional[str] = None) -> dict:
    """Write ``out_dir/report.md``, ``out_dir/report.json`` and the PNGs; return the report.

    The report is :func:`evaluate`'s dict plus ``files`` (names relative to ``out_dir``).
    Figures of sections that could not be evaluated are not written.
    """
    report, series = _evaluate(builds, model_path, base_model_path)
    os.makedirs(out_dir, exist_ok=True)
    panels_sd = [('height_sd', 'Height SD', MM, 'SD [mm]'),
                 ('width_sd', 'Width SD', MM, 'SD [mm]'),
                 ('height_sd_ex', 'Height SD, edges excluded', MM, 'SD [mm]'),
                 ('width_sd_ex', 'Width SD, edges excluded', MM, 'SD [mm]')]
    files = {'sd_per_layer': _plot_per_layer(out_dir, series, 'sd_per_layer', panels_sd),
             'layer_outputs': _plot_outputs(out_dir, series),
             'layer_inputs': _plot_inputs(out_dir, series),
             'thermal_sd': _plot_per_layer(out_dir, series, 'thermal_sd', [
                 ('temperature_sd', 'Temperature proxy SD', 1.0, 'SD [degC]')]),
             'walls': _plot_walls(out_dir, series['builds'])}
    if report['model_analysis']['available']:
        files.update(_plot_models(out_dir, series))
    if report['prediction_error']['available']:
        files['prediction_error'] = _plot_prediction_error(out_dir, series['prediction_error'])
    report['files'] = {'markdown': 'report.md', 'json': 'report.json',
                       'figures': dict(sorted(files.items()))}
    with open(os.path.join(out_dir, 'report.md'), 'w') as f:
        f.write(_markdown(report, files))
    with open(os.path.join(out_dir, 'report.json'), 'w') as f:
        f.write(dumps(report))
    return report


# ------------------------------------------------------------------------ command line
def _bag_paths(items: Sequence[str]) -> List[str]:
    paths = []
    for item in items:
        if not os.path.exists(item):
            raise BagError('%s does not exist' % item)
        found = find_bags(item)
        if not found:
            raise BagError('%s: no rosbag2 bag (folder with metadata.yaml) in it' % item)
        paths += found
    return paths


def run_evaluate(args: argparse.Namespace) -> int:
    """``waam evaluate``: load the bags, write the report, print the SD table (0 / 1)."""
    try:
        builds = [load_build(p) for p in _bag_paths(args.bags)]
    except BagError as exc:
        print('waam evaluate: %s' % exc, file=sys.stderr)
        return 1
    base = args.base_model or args.model
    from waam_model.core.io import ModelFileError
    for path in dict.fromkeys(p for p in (args.model, base) if p):
        try:
            _load_predictor(path)
        except ModelFileError as exc:
            print('waam evaluate: %s' % exc, file=sys.stderr)
            return 1
    report = write_report(builds, args.out, model_path=args.model, base_model_path=base)
    print(sd_table_text(report))
    for w in report['warnings']:
        print('warning: %s' % w, file=sys.stderr)
    if args.json:
        with open(args.json, 'w') as f:
            f.write(dumps(report))
    print('report: %s' % os.path.join(args.out, 'report.md'))
    return 0


def add_evaluate_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``waam evaluate`` on an argparse ``subparsers`` object and return its parser.

    ``waam evaluate BAG [BAG...] --out DIR [--model PATH] [--base-model PATH] [--json PATH]``;
    ``func`` takes the parsed namespace and returns the exit status (0 done, 1 on a bad bag,
    folder or model file, with the message on stderr).
    """
    p = subparsers.add_parser(
        'evaluate', help="the paper's tables and figures from build bags",
        description='Evaluate build bags: height/width and temperature SD tables, figures of '
                    'the SD per layer, layers 2 and 21, model characteristics, adaptive '
                    'prediction error and the finished walls (report.md, report.json, PNGs).')
    p.add_argument('bags', nargs='+', metavar='BAG',
                   help='build bag folder (with metadata.yaml) or a folder searched for bags')
    p.add_argument('--out', required=True, metavar='DIR', help='report folder')
    p.add_argument('--model', default=None, metavar='PATH',
                   help='model file for the state norm, constant-input and spectral-radius '
                        'analyses (default: not evaluated)')
    p.add_argument('--base-model', default=None, metavar='PATH',
                   help='original model for the adaptive prediction error (default: --model)')
    p.add_argument('--json', default=None, metavar='PATH', help='also write the JSON here')
    p.set_defaults(func=run_evaluate)
    return p

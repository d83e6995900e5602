"""The figures of the report computed from build bags (ROS-free).

Per-layer statistics recomputed from the bag and checked against the recorded LayerStats,
the SD and thermal tables per strategy, the early and late layer, the model characteristics
(state norm, constant-input response, spectral radius) and the prediction error of the
original against the adaptively fine-tuned model. :func:`evaluate` returns the report dict,
whose keys the docstring of :mod:`waam_tools.report.evaluate` lists; :func:`_evaluate`
also returns the series the figures are drawn from. SI units (m, m/s, degC, s).
"""
import dataclasses
import math
from typing import Dict, List, Optional, Sequence

import numpy as np

from waam_controller.core.stats import build_summary, layer_statistics, wall_end_steps
from waam_controller.core.strategies import STRATEGY_NAMES
from waam_tools.report.bags import BuildData, LayerData, STATS_FIELDS

MM = 1e3                          # mm per m (and mm/s per m/s)
EDGE_EXCLUSION = 0.005            # m, excluded at each arc on/off end (the paper's 5 mm)
EDGE_STEPS = (0.0, 0.001, 0.002, 0.003, 0.005)  # m, exclusions of the height-SD-by-edge table
CONTROL_PERIOD = 0.1              # s, 10 Hz control
U_STAR = (0.0075, 0.0635)         # m/s, the paper's nominal input u* = (v_T, v_W)
CONSTANT_INPUT_STEPS = 200        # control periods of the constant-input run (20 s)
EARLY_LATE = (1, 20)              # layer indices of the paper's layers 2 and 21
STRATEGY_ORDER = STRATEGY_NAMES
CLOSED_LOOP = ('loglog', 'rnn', 'rnn_adaptive')
LABELS = {'baseline': 'Baseline', 'loglog': 'Log-log', 'rnn': 'RNN',
          'rnn_adaptive': 'RNN-Adaptive'}
SD_KEYS = ('height_sd', 'width_sd', 'height_sd_ex', 'width_sd_ex')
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
                    'min_height': lo, 'max_height': hi, 'peak_to_valley': hi - lo,
                    'end_steps': list(wall_end_steps(last.record['s'],
                                                     last.record['total_height']))})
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

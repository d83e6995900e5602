"""The report as text: deterministic JSON, the SD tables and ``report.md``.

:func:`dumps` writes the report dict with sorted keys and NaN as null; the tables and the
Markdown show lengths in mm, speeds in mm/s and temperatures in degC, and count layers from
1 as the paper does.
"""
import json
import math
from typing import Dict

import numpy as np
from waam_common.tables import format_table

from waam_tools.report.analysis import _mismatch_groups, LABELS, MM, SD_KEYS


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


def _share(x: float) -> str:
    return 'n/a' if not math.isfinite(x) else '%.0f %%' % (100 * x)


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
        '## Wall ends', '',
        'The finished wall\'s mean height over the first and the last 5 mm minus its mean '
        '10 mm and more from either end, and the first and the last 10 mm of every layer\'s '
        'height profile (each layer less its mean over the middle).', '', format_table(
            ['build', 'strategy', 's = 0 end [mm]', 's = L end [mm]'],
            [[w['build_id'], w['strategy'], _fmt(w['end_steps'][0]), _fmt(w['end_steps'][1])]
             for w in report['walls']]), '', '![wall ends](%s)' % files['wall_ends'], '',
        '## Warnings', '']
    lines += ['- %s' % w for w in report['warnings']] or ['none']
    return '\n'.join(lines) + '\n'

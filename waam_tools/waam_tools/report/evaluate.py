"""The paper's Section IV from build bags: tables, figures, model characteristics (ROS-free).

:func:`evaluate` computes everything from :class:`~waam_tools.report.bags.BuildData`
(see :func:`~waam_tools.report.bags.load_build`) plus, for the model analyses, the model
files; :func:`write_report` writes ``report.md``, ``report.json`` and the PNG figures into a
folder. The same bags give byte-identical files (sorted keys, fixed formatting, no time
stamps, PNGs without a Software entry). ``waam evaluate`` (:func:`add_evaluate_parser`) is the
command-line job. The computation is in :mod:`waam_tools.report.analysis`, the JSON and
Markdown text in :mod:`waam_tools.report.text` and the figures in
:mod:`waam_tools.report.plots`; their names are importable from here.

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
import os
import sys
from typing import List, Optional, Sequence

from waam_tools.report.analysis import _build_entry  # noqa: F401 -- imported from here
from waam_tools.report.analysis import _evaluate, _load_predictor, ABS_TOL, \
    CLOSED_LOOP, CONSTANT_INPUT_STEPS, CONTROL_PERIOD, EARLY_LATE, EDGE_EXCLUSION, \
    EDGE_STEPS, evaluate, LABELS, MM, recompute_layer, REL_TOL, SD_KEYS, STRATEGY_ORDER, \
    U_STAR
from waam_tools.report.bags import BagError, BuildData, find_bags, load_build
from waam_tools.report.plots import _plot_inputs, _plot_models, _plot_outputs, \
    _plot_per_layer, _plot_prediction_error, _plot_wall_ends, _plot_walls, COLORS, FIGURES, \
    PNG_METADATA
from waam_tools.report.text import _markdown, dumps, height_by_edge_text, sd_table_text

__all__ = [
    'ABS_TOL', 'add_evaluate_parser', 'CLOSED_LOOP', 'COLORS', 'CONSTANT_INPUT_STEPS',
    'CONTROL_PERIOD', 'dumps', 'EARLY_LATE', 'EDGE_EXCLUSION', 'EDGE_STEPS', 'evaluate',
    'FIGURES', 'height_by_edge_text', 'LABELS', 'MM', 'PNG_METADATA', 'recompute_layer',
    'REL_TOL', 'run_evaluate', 'SD_KEYS', 'sd_table_text', 'STRATEGY_ORDER', 'U_STAR',
    'write_report',
]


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
             'walls': _plot_walls(out_dir, series['builds']),
             'wall_ends': _plot_wall_ends(out_dir, series['builds'])}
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

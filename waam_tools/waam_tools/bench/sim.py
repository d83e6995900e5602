"""Section 4 of `waam bench`, ``sim``: simulation throughput in process and through the graph.

The in-process build and `waam build` subprocesses on sim time, with and without recording,
as real-time factors; see :mod:`waam_tools.bench`.
"""
import json
import math
import os
import re
import subprocess
import sys
import time

import numpy as np

from waam_tools.bench.common import _num, _word, _yaml_params, Bench, controller_config

INPROCESS_RTF_TARGET = 1000.0
GRAPH_RTF_TARGET = 20.0


def _layer_times(stdout: str) -> list:
    return [float(m.group(3)) for m in
            re.finditer(r'layer\s+(\d+)/(\d+) done.*\(([\d.]+) s\)', stdout)]


def graph_build_start(b: Bench, layers: int, record: bool, name: str) -> dict:
    """Start `waam build --strategy baseline` in a subprocess; finish with graph_build_finish."""
    dwell = 45.0
    run_dir = os.path.join(b.out, name)
    js = run_dir + '.json'
    cmd = [sys.executable, '-m', 'waam_tools.cli', 'build', '--strategy', 'baseline',
           '--layers', str(layers), '--dwell', str(dwell), '--out', run_dir, '--json', js,
           '--domain-id', str(b.build_domain_id)] + ([] if record else ['--no-bag'])
    log_path = os.path.join(b.out, name + '.log')
    log = open(log_path, 'w')
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, text=True,
                            env=b.ros_env(b.build_domain_id))
    log.close()
    return {'proc': proc, 'cmd': cmd, 't0': t0, 'json': js, 'log': log_path,
            'layers': layers, 'dwell': dwell, 'record': record}


def graph_build_finish(h: dict, timeout: float = 1500.0) -> dict:
    proc = h['proc']
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.send_signal(2)
        try:
            proc.wait(20.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    wall_total = time.monotonic() - h['t0']
    with open(h['log']) as f:
        text = f.read()
    res = {}
    if os.path.exists(h['json']):
        with open(h['json']) as f:
            res = json.load(f)
    out = _graph_figures(res, h['layers'], h['dwell'], h['record'], _layer_times(text),
                         wall_total, proc.returncode)
    out.update({'command': ' '.join(h['cmd']), 'log': h['log']})
    if proc.returncode != 0:
        out['error'] = text[-2000:]
    if h['record']:
        out['bag'] = res.get('bag')
        out['bag_duration_s'] = _bag_duration(res.get('bag'))
        clock = _bag_clock(res.get('bag'))
        out['bag_clock'] = clock
        bs, wall = clock.get('span_s'), out['wall_build_s']
        out['bag_sim_time_s'] = bs
        out['rtf_bag'] = bs / wall if bs and math.isfinite(wall) else float('nan')
    return out


def _graph_figures(res, layers, dwell, record, layer_times, wall_total, returncode) -> dict:
    """Figures of a graph build from its result dict (that of `waam build --json`)."""
    seq = _yaml_params('waam_controller:build_sequencer.yaml')
    cfg = controller_config()
    sim = layers * float(seq.get('length', 0.11)) / cfg.u_nominal[0] + (layers - 1) * dwell
    wall = float(res.get('wall_time', float('nan')))
    return {'layers': layers, 'dwell': dwell, 'record': record, 'returncode': returncode,
            'success': bool(res.get('success', False)),
            'layers_done': res.get('layers_done', 0),
            'wall_build_s': wall, 'wall_total_s': wall_total,
            'startup_s': wall_total - wall if math.isfinite(wall) else float('nan'),
            'sim_time_s': sim,
            'sim_time_source': 'formula: layers * L_path / v_T + (layers - 1) * dwell '
                               '(L_path from build_sequencer.yaml, v_T = nominal_input of '
                               'geometry_controller.yaml, held by the baseline)',
            'rtf': sim / wall if wall and math.isfinite(wall) else float('nan'),
            'layer_done_s': layer_times}


def _bag_clock(path) -> dict:
    """The build on the sim clock from the bag's wire_feed_state stamps: first arc on to last
    arc off, and each layer's arc-on time and the dwell (arc off to the next arc on), s."""
    if not path:
        return {}
    try:
        from pathlib import Path
        from rosbags.highlevel import AnyReader
        from waam_common.bag_types import waam_typestore
        on, off, prev = [], [], False
        with AnyReader([Path(path)], default_typestore=waam_typestore()) as reader:
            conns = [c for c in reader.connections if c.topic.endswith('/wire_feed_state')]
            for conn, _, raw in reader.messages(connections=conns):
                m = reader.deserialize(raw, conn.msgtype)
                if bool(m.arc_on) != prev:
                    t = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
                    (on if m.arc_on else off).append(t)
                    prev = bool(m.arc_on)
    except Exception as err:  # noqa: B902 -- a figure for the report, not essential
        return {'error': str(err)}
    if not on or not off:
        return {}
    layers = [b_ - a for a, b_ in zip(on, off)]
    dwell = [on[i + 1] - off[i] for i in range(min(len(on) - 1, len(off)))]
    return {'first_arc_on_s': on[0], 'last_arc_off_s': off[-1], 'span_s': off[-1] - on[0],
            'layer_s': layers, 'dwell_s': dwell,
            'dwell_min_s': min(dwell) if dwell else None,
            'dwell_mean_s': float(np.mean(dwell)) if dwell else None,
            'dwell_max_s': max(dwell) if dwell else None}


def _bag_duration(path):
    """Duration of a rosbag2 bag on its recording clock (the sim clock here), s."""
    import yaml
    if not path:
        return None
    try:
        with open(os.path.join(path, 'metadata.yaml')) as f:
            info = yaml.safe_load(f)['rosbag2_bagfile_information']
        return float(info['duration']['nanoseconds']) * 1e-9
    except (OSError, KeyError, TypeError, ValueError):
        return None


def bench_sim(b: Bench) -> dict:
    from waam_sim_hw.core.build import run_open_loop_build
    from waam_sim_hw.core.plant import ThinWallPlant
    from waam_sim_hw.core.robot import SimRobot
    cfg = controller_config()
    out = {}
    n = 25
    dwell = 45.0
    r = run_open_loop_build(ThinWallPlant.from_preset(None), SimRobot(), n_layers=n,
                            torch_speed=cfg.u_nominal[0], wire_feed_rate=cfg.u_nominal[1],
                            dwell=dwell)
    plant_len = 0.11
    formula = n * plant_len / cfg.u_nominal[0] + (n - 1) * dwell
    ok = r.real_time_factor >= INPROCESS_RTF_TARGET
    out['inprocess'] = {
        'layers': n, 'sim_time_s': r.sim_time,
        'sim_time_source': 'BuildResult.sim_time: control periods run + a dwell after every '
                           'layer', 'sim_time_formula_s': formula, 'wall_s': r.wall_time,
        'rtf': r.real_time_factor, 'rtf_formula': formula / r.wall_time,
        'target': INPROCESS_RTF_TARGET, 'pass': ok}
    print('  in process: %d layers, %.0f s simulated (%.0f s by the formula) in %.2f s wall'
          % (n, r.sim_time, formula, r.wall_time))
    b.check('sim', 'in-process 25-layer build real-time factor', r.real_time_factor, 'x',
            '>= 1000x', ok, shown='%.0fx' % r.real_time_factor)
    # graph, no recording
    lg = 1 if b.quick else 25
    if b.quick and b.quick_graph is not None:
        g = b.quick_graph
    else:
        g = graph_build_finish(graph_build_start(b, lg, False, 'graph-nobag'))
    g['target'] = GRAPH_RTF_TARGET
    g['pass'] = bool(g['success'] and g['rtf'] >= GRAPH_RTF_TARGET)
    out['graph'] = g
    print('  node graph, no bag: %d layer(s), %.0f s simulated in %.1f s of build (+ %s s '
          'start-up), exit %d%s' % (lg, g['sim_time_s'], g['wall_build_s'],
                                    _num(g['startup_s']), g['returncode'],
                                    ('; ' + g['note']) if g.get('note') else ''))
    b.check('sim', 'node-graph build real-time factor (%d layer%s, no bag%s)'
            % (lg, 's' if lg > 1 else '', ', quick' if b.quick else ''), g['rtf'], 'x',
            '>= 20x', g['pass'],
            shown='%.1fx' % g['rtf'])
    # graph, recording on: as many layers as the budget allows
    remaining = b.budget - b.elapsed()
    per_layer = (g['wall_build_s'] / lg) if g['success'] else float('nan')
    startup = g['startup_s'] if math.isfinite(g.get('startup_s', float('nan'))) else 15.0
    if math.isfinite(per_layer):
        lr = int(min(lg, max(0, math.floor((remaining - startup - 5.0) / (1.3 * per_layer)))))
    else:
        lr = lg
    if lr < 1 and not b.quick:
        lr = 1
    if b.quick or lr < 1:
        out['graph_recording'] = {'skipped': 'quick mode (the comparison runs in the full job)'
                                  if b.quick else 'no time left (%.0f s)' % remaining}
        print('  node graph with recording: skipped (%s)'
              % out['graph_recording']['skipped'])
        return out
    gr = graph_build_finish(graph_build_start(b, lr, True, 'graph-bag'))
    note = ''
    t_nobag = g['layer_done_s'][lr - 1] if len(g['layer_done_s']) >= lr else float('nan')
    t_bag = gr['layer_done_s'][lr - 1] if len(gr['layer_done_s']) >= lr else float('nan')
    if lr < lg:
        note = ('recording run reduced to %d layers to fit the 10-minute budget; compared '
                'with the first %d layers of the no-bag build (wall time at the end of that '
                'layer, from the progress lines)' % (lr, lr))
    gr.update({'compared_layers': lr, 'wall_ratio_vs_nobag': t_bag / t_nobag,
               'note': note or 'same number of layers as the no-bag build'})
    out['graph_recording'] = gr
    bc = gr.get('bag_clock') or {}
    if bc.get('dwell_s'):
        print('  bag (sim clock): first arc on %.0f s, last arc off %.0f s, span %.0f s; '
              'dwell between layers %.0f-%.0f s (mean %.0f s; asked %.0f s)'
              % (bc['first_arc_on_s'], bc['last_arc_off_s'], bc['span_s'], bc['dwell_min_s'],
                 bc['dwell_max_s'], bc['dwell_mean_s'], gr['dwell']))
    print('  node graph, recording on: %d layers, %.0f s simulated (bag clock span: %s s) in '
          '%.1f s of build: %.1fx real time; wall %.2fx that of the no-bag build over the same '
          '%d layers%s' % (lr, gr['sim_time_s'], '%.0f' % gr['bag_sim_time_s']
                           if gr['bag_sim_time_s'] else 'n/a', gr['wall_build_s'], gr['rtf'],
                           gr['wall_ratio_vs_nobag'], lr, ('; ' + note) if note else ''))
    return out


def _md_sim(w, r):
    ip = r['inprocess']
    w('In process (`run_open_loop_build`, %d layers): %.0f s simulated (%s; %.0f s by the '
      'formula below) in %.2f s wall: **%.0fx** real time (%.0fx with the formula); target '
      '>= 1000x: **%s**.' % (ip['layers'], ip['sim_time_s'], ip['sim_time_source'],
                              ip['sim_time_formula_s'], ip['wall_s'], ip['rtf'],
                              ip['rtf_formula'], _word(ip['pass'])))
    w('')
    w('Through the node graph on sim time (`waam build --strategy baseline --dwell 45` in a '
      'subprocess). Simulated time: %s. Wall time of the build: goal sent to result (node '
      'start-up shown apart).' % r['graph']['sim_time_source'])
    w('')
    w('| build | layers | simulated [s] | build wall [s] | start-up [s] | real-time factor | '
      'target | result |')
    w('|---|---|---|---|---|---|---|---|')
    g = r['graph']
    w('| no bag (`--no-bag`) | %d | %.0f | %.1f | %s | %.1fx | >= 20x | %s |' % (
        g['layers'], g['sim_time_s'], g['wall_build_s'], _num(g['startup_s']), g['rtf'],
        _word(g['pass'])))
    gr = r.get('graph_recording') or {}
    if 'skipped' in gr:
        w('')
        w('Recording on: skipped (%s).' % gr['skipped'])
    elif gr:
        w('| recording on (default) | %d | %.0f (bag clock span: %s) | %.1f | %s | %.1fx | - '
          '| - |' % (
            gr['layers'], gr['sim_time_s'], '%.0f' % gr['bag_sim_time_s']
            if gr.get('bag_sim_time_s') else 'n/a', gr['wall_build_s'],
            _num(gr['startup_s']), gr['rtf']))
        w('')
        w('Recording costs %.2fx the wall time of the no-bag build over the same %d layer(s) '
          '(%s).' % (gr['wall_ratio_vs_nobag'], gr['compared_layers'], gr['note']))
        bc = gr.get('bag_clock') or {}
        if bc.get('dwell_s'):
            w('')
            w('On the sim clock of the bag (wire_feed_state stamps): first arc on at %.0f s '
              '(the clock free-runs before the goal), last arc off at %.0f s, a span of %.0f s '
              '(%.1fx real time over the build wall time), against %.0f s by the formula; '
              'the layers take %.1f-%.1f s, the dwells between them %.0f-%.0f s (mean %.0f s) '
              'where %.0f s were asked. The headline figure uses the formula (the process time '
              'asked for), not the longer clock span.'
              % (bc['first_arc_on_s'], bc['last_arc_off_s'], bc['span_s'], gr['rtf_bag'],
                 gr['sim_time_s'], min(bc['layer_s']), max(bc['layer_s']), bc['dwell_min_s'],
                 bc['dwell_max_s'], bc['dwell_mean_s'], gr['dwell']))
    if g.get('note'):
        w('')
        w('No-bag build: %s (%s).' % (g['note'], g['command']))
    if g.get('error'):
        w('')
        w('The no-bag build failed: ```%s```' % g['error'][-500:])

"""Section 6 of `waam bench`, ``memory``: resident memory and torch imports of the node graph.

RSS of every node process after start-up, after a short build and at its peak, whether
torch is mapped or imported; see :mod:`waam_tools.bench`.
"""
import argparse
import contextlib
import io
import json
import os
import subprocess
import sys
import threading
import time

from waam_tools.bench.common import _mb, _word, Bench
from waam_tools.bench.sim import _graph_figures, _layer_times
from waam_tools.build_client import run_build_goal

RSS_TARGET = 120e6
IDLE_TARGET = 0.05          # cores: the whole idle graph below 5 % of one core
LIGHT_NODES = ('cell_sim', 'profile_processor', 'build_sequencer', 'geometry_controller')
NODE_MODULES = {
    'cell_sim': 'waam_sim_hw.cell_sim',
    'profile_processor': 'waam_scanner.profile_processor',
    'build_sequencer': 'waam_controller.build_sequencer',
    'geometry_controller': 'waam_controller.geometry_controller',
    'rnn_prediction': 'waam_model.rnn_prediction',
    'model_adapter': 'waam_model.model_adapter',
    'bag_recorder': 'waam_controller.bag_recorder',
}


def _tree_rss(pid: int):
    """(rss of the process and its children in bytes, number of children, torch mapped)."""
    import psutil
    try:
        proc = psutil.Process(pid)
        procs = [proc] + proc.children(recursive=True)
    except psutil.NoSuchProcess:
        return None, 0, None
    rss, torch_mapped = 0, False
    for p in procs:
        try:
            rss += p.memory_info().rss
            with open('/proc/%d/maps' % p.pid) as f:
                if 'libtorch' in f.read():
                    torch_mapped = True
        except (psutil.NoSuchProcess, OSError):
            pass
    return rss, len(procs) - 1, torch_mapped


def _idle_cpu(graph, seconds: float) -> dict:
    """CPU of every graph process and its children over `seconds` with no build, in cores
    (CPU seconds per wall second)."""
    import psutil

    def tree_cpu():
        out = {}
        for name, p in graph.procs.items():
            total = 0.0
            try:
                proc = psutil.Process(p.pid)
                for q in [proc] + proc.children(recursive=True):
                    t = q.cpu_times()
                    total += t.user + t.system
            except psutil.NoSuchProcess:
                pass
            out[name] = total
        return out
    c0, t0 = tree_cpu(), time.monotonic()
    time.sleep(seconds)
    c1, wall = tree_cpu(), time.monotonic() - t0
    per = {name: (c1[name] - c0.get(name, 0.0)) / wall for name in c1}
    return {'seconds': wall, 'cores': sum(per.values()), 'per_process': per}


def _import_check(modules) -> dict:
    code = ('import importlib, json, sys; importlib.import_module(sys.argv[1]); '
            'print(json.dumps("torch" in sys.modules))')
    procs = {m: subprocess.Popen([sys.executable, '-c', code, m], stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True) for m in modules}
    out = {}
    for m, p in procs.items():
        so, se = p.communicate(timeout=120)
        out[m] = json.loads(so.strip().splitlines()[-1]) if p.returncode == 0 and so.strip() \
            else None
    return out


def bench_memory(b: Bench) -> dict:
    from waam_tools.graph import default_graph, Graph, NODE_NAMES
    _, info = b.model()
    run = os.path.abspath(os.path.join(b.out, 'memory'))
    overrides = {'cell_sim': {'seed': 0, 'real_time_factor': 0.0},
                 'profile_processor': {'reliable_input': True},
                 'model_adapter': {'version_dir': os.path.join(run, 'models')},
                 'bag_recorder': {'bag_path': os.path.join(run, 'bag'), 'storage': 'sqlite3',
                                  'split_by_build': False}}
    if info['source'] != 'shipped':
        overrides['rnn_prediction'] = {'model_path': info['path']}
        overrides['model_adapter']['model_path'] = info['path']
    record = not b.quick
    if not record:
        del overrides['bag_recorder']
    strategy = 'baseline' if b.quick else 'rnn'
    graph = Graph(default_graph(sim=True, record=record), os.path.join(run, 'logs'),
                  b.ros_env(), overrides=overrides)
    graph.start()
    procs = {}
    short = {}
    try:
        graph.wait_ready(120.0)
        time.sleep(1.0)
        idle = _idle_cpu(graph, 5.0 if b.quick else 15.0)
        for name, p in graph.procs.items():
            rss, nch, tm = _tree_rss(p.pid)
            procs[name] = {'nodes': NODE_NAMES.get(name, [name]), 'pid': p.pid,
                           'rss_start': rss, 'rss_peak': rss or 0, 'children': nch,
                           'torch_mapped': tm}
        stop = threading.Event()

        def sampler():
            while not stop.is_set():
                for name, p in graph.procs.items():
                    rss, _, tm = _tree_rss(p.pid)
                    if rss:
                        procs[name]['rss_peak'] = max(procs[name]['rss_peak'], rss)
                    if tm:
                        procs[name]['torch_mapped'] = True
                stop.wait(0.5)
        th = threading.Thread(target=sampler, daemon=True)
        th.start()
        args = argparse.Namespace(startup_timeout=60.0, timeout=600.0, strategy=strategy,
                                  layers=1, dwell=45.0, build_id='bench-memory')
        old = {k: os.environ.get(k) for k in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE')}
        os.environ['ROS_DOMAIN_ID'] = str(b.domain_id)
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        t0 = time.monotonic()
        buf = io.StringIO()
        try:
            with contextlib.redirect_stdout(buf):
                result = run_build_goal(args)
        finally:
            for k, v in old.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        short = {'success': bool(result and result['success']),
                 'wall_s': time.monotonic() - t0,
                 'layers_done': result['layers_done'] if result else 0, 'strategy': strategy,
                 'layers': 1, 'record': record}
        if b.quick:
            b.quick_graph = _graph_figures(result or {}, 1, 45.0, False, _layer_times(
                buf.getvalue()), float('nan'), 0 if short['success'] else 1)
            b.quick_graph.update({
                'command': 'the short run of section 6: a 1-layer baseline build goal '
                           '(waam_tools.build_client.run_build_goal) through '
                           'Graph(default_graph(sim=True, record=False))',
                'note': 'quick mode: from the memory section\'s run, no `waam build` '
                        'subprocess; start-up not timed'})
        time.sleep(0.5)
        stop.set()
        th.join(5.0)
        for name, p in graph.procs.items():
            rss, nch, tm = _tree_rss(p.pid)
            procs[name]['rss_after'] = rss
            procs[name]['rss_peak'] = max(procs[name]['rss_peak'], rss or 0)
            if tm:
                procs[name]['torch_mapped'] = True
    finally:
        graph.stop()
    # quick: the /proc/<pid>/maps check only (fresh interpreters cost seconds)
    imports = {} if b.quick else _import_check(list(NODE_MODULES.values()))
    targets = {}
    for name in LIGHT_NODES:
        p = procs.get(name, {})
        imp = imports.get(NODE_MODULES[name])
        targets[name] = bool(p and p['rss_peak'] < RSS_TARGET and p.get('rss_after')
                             and p['torch_mapped'] is False and imp is not True
                             and (b.quick or imp is False))
    out = {'domain_id': b.domain_id, 'processes': procs, 'short_run': short, 'idle': idle,
           'import_check': imports, 'targets': targets, 'target_bytes': RSS_TARGET,
           'pass': all(targets.values())}
    print('  %-20s %10s %10s %10s %6s %8s  %s' % ('process', 'start MB', 'after MB', 'peak MB',
                                                  'torch', 'import', 'nodes'))
    for name, p in procs.items():
        print('  %-20s %10s %10s %10s %6s %8s  %s' % (
            name, _mb(p['rss_start']), _mb(p.get('rss_after')), _mb(p['rss_peak']),
            'yes' if p['torch_mapped'] else 'no', {True: 'torch', False: 'no', None: '-'}[
                imports.get(NODE_MODULES.get(name))], ', '.join(p['nodes'])))
    print('  idle graph (no build, %.0f s): %.1f %% of one core (%s)'
          % (idle['seconds'], 100.0 * idle['cores'], ', '.join(
              '%s %.1f %%' % (n, 100.0 * c) for n, c in idle['per_process'].items())))
    b.check('memory', 'idle graph CPU (no build)', idle['cores'], 'cores', '< 5 % of a core',
            idle['cores'] < IDLE_TARGET, shown='%.1f %% of a core' % (100.0 * idle['cores']))
    print('  short run: 1-layer build goal (%s), success %s, %.1f s'
          % (strategy, short.get('success'), short.get('wall_s', float('nan'))))
    for name in LIGHT_NODES:
        p = procs.get(name, {})
        b.check('memory', '%s peak RSS, no torch' % name, p.get('rss_peak', float('nan')),
                'B', '< 120 MB, no torch', targets[name],
                shown='%s MB, %s' % (_mb(p.get('rss_peak')),
                                     'torch' if p.get('torch_mapped') or
                                     imports.get(NODE_MODULES[name]) else 'no torch'))
    return out


def _md_memory(w, r):
    sr = r['short_run']
    w('The node graph (`Graph(default_graph(sim=True, record=%s))`, ROS_DOMAIN_ID %d). RSS '
      'of each process with its children after start-up, after a short run (a 1-layer build '
      'goal, strategy %s: success %s, %.1f s) and the peak sampled every 0.5 s during it; '
      'torch: libtorch mapped (/proc/<pid>/maps); import: `import <module>` in a fresh '
      'interpreter puts torch in sys.modules.' % (
          sr.get('record'), r['domain_id'], sr.get('strategy'), sr.get('success'),
          sr.get('wall_s', float('nan'))))
    w('')
    idle = r.get('idle')
    if idle:
        w('Idle: the whole graph, started and with no build, took %.1f %% of one core over '
          '%.0f s (CPU seconds of every process and its children per wall second; target '
          '< 5 %%): %s.' % (100.0 * idle['cores'], idle['seconds'], ', '.join(
              '%s %.1f %%' % (n, 100.0 * c) for n, c in idle['per_process'].items())))
        w('')
    w('| process | nodes | start [MB] | after [MB] | peak [MB] | torch mapped | import pulls '
      'torch | target |')
    w('|---|---|---|---|---|---|---|---|')
    for name, p in r['processes'].items():
        imp = r['import_check'].get(NODE_MODULES.get(name))
        tgt = ('< 120 MB, no torch: **%s**' % _word(r['targets'][name])
               if name in r['targets'] else '-')
        w('| %s | %s | %s | %s | %s | %s | %s | %s |' % (
            name, ', '.join(p['nodes']), _mb(p['rss_start']), _mb(p.get('rss_after')),
            _mb(p['rss_peak']), 'yes' if p['torch_mapped'] else 'no',
            {True: 'yes', False: 'no', None: 'not checked'}[imp], tgt))

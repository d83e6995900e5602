"""`waam`: one command line for the jobs of the stack. `waam <job> --help` for each.

  waam bringup   start the node graph (simulated cell by default) until Ctrl-C
  waam build     one build of a thin wall through the node graph, with its table
  waam campaign  data collection: thin walls over the operating box, one bag per wall
  waam train     train a process model (and the log-log baseline) on bags or CSV
  waam ablation  train every structure and size, the paper's comparison tables
  waam predict   apply a trained model to recorded builds, as it was trained, with its errors
  waam experiment  the paper's comparison: the four strategies build the same wall, a bag
                 each, then the report
  waam evaluate  recompute every figure and table of the report from bags alone
  waam replay    play a recorded bag into the graph on its own clock
  waam bench     speed, throughput and memory of every stage (BENCHMARKS.md)
  waam offline   closed-loop builds in process (no ROS): tune and compare in seconds
"""
import argparse
import datetime
import json
import math
import os
import random
import signal
import sys
import time

from waam_controller.core.strategies import STRATEGY_NAMES
from waam_tools.build_client import _fmt, MM, run_build_goal
from waam_tools.build_client import wait_recorder  # noqa: F401 -- callers import it here
from waam_tools.graph import (bringup_graph, check_namespace, describe_overrides,
                              Graph, NODE_NAMES, POWER_SOURCES)


def _domain_env(args) -> dict:
    env = dict(os.environ)
    domain = args.domain_id if args.domain_id is not None else \
        int(env.get('ROS_DOMAIN_ID') or random.randint(100, 200))
    env['ROS_DOMAIN_ID'] = str(domain)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    os.environ.update({'ROS_DOMAIN_ID': env['ROS_DOMAIN_ID'],
                       'ROS_AUTOMATIC_DISCOVERY_RANGE': env['ROS_AUTOMATIC_DISCOVERY_RANGE']})
    return env


def _run_dir(args, kind: str) -> str:
    if getattr(args, 'out', None):
        path = args.out
    else:
        stamp = datetime.datetime.now().strftime('%Y%m%d-%H%M%S')
        path = os.path.join('runs', '%s-%s' % (kind, stamp))
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as err:
        raise RuntimeError('cannot create the run folder %s (%s)' % (path, err)) from None
    return path


def _start_graph(args, run_dir: str, env: dict) -> Graph:
    bag = getattr(args, 'bag', None)
    graph = bringup_graph(run_dir, params_dir=args.params_dir,
                          namespace=getattr(args, 'namespace', '') or '', sim=not args.no_sim,
                          power_source=getattr(args, 'power_source', 'sim'), seed=args.seed,
                          real_time_factor=args.real_time_factor,
                          model=getattr(args, 'model', '') or '', bag=bag,
                          storage=getattr(args, 'storage', 'sqlite3'),
                          split_bags=getattr(args, 'split_bags', False), env=env)
    # Say what is set over the YAML files (the files in logs/<node>.params.yaml hold it).
    print(describe_overrides(graph.overrides), flush=True)
    graph.start()
    try:
        graph.wait_ready(args.startup_timeout)
    except RuntimeError:
        graph.stop()
        raise
    return graph


def cmd_bringup(args) -> int:
    env = _domain_env(args)
    run_dir = _run_dir(args, 'bringup')
    graph = _start_graph(args, run_dir, env)
    hosted = ('wire_feed_driver', 'power_source') if args.power_source != 'sim' else ()
    names = [n for spec in graph.specs for n in NODE_NAMES.get(spec.name, [spec.name])
             if n not in hosted]
    print('node graph up on ROS_DOMAIN_ID=%s%s: %s'
          % (env['ROS_DOMAIN_ID'], ' in namespace %s' % graph.namespace if graph.namespace
             else '', ', '.join(names)))
    print('logs in %s; Ctrl-C stops every node' % os.path.join(run_dir, 'logs'))
    status = 0
    try:
        if args.show:
            status = _show_traffic(args.show, graph.namespace)
        else:
            # Every node is essential: any exit, even a clean one, stops the graph.
            while not graph.exited():
                time.sleep(0.2)
            status = 1
            print('a node exited (%s): stopping the graph'
                  % ', '.join('%s with status %s' % kv for kv in graph.exited().items()),
                  file=sys.stderr)
    except KeyboardInterrupt:
        pass
    finally:
        codes = graph.stop()
    bad = {n: c for n, c in codes.items() if c not in (0, -2)}
    if bad:
        print('exit statuses: %s' % bad, file=sys.stderr)
    return status or (1 if bad else 0)


def _show_traffic(seconds: float, namespace: str = '') -> int:
    """Count the messages on the graph's topics for a while and print the rates."""
    import rclpy
    from rclpy.node import Node
    from waam_common.qos import CONTROL, SENSOR, STATE
    from waam_interfaces.msg import BeadGeometry, LineProfile, TorchState, WireFeedState
    from rosgraph_msgs.msg import Clock
    rclpy.init()
    node = Node('waam_traffic_probe', namespace=namespace or None)
    topics = [(namespace + '/clock', Clock, SENSOR), ('torch_state', TorchState, STATE),
              ('line_profile', LineProfile, SENSOR), ('wire_feed_state', WireFeedState, CONTROL),
              ('bead_geometry', BeadGeometry, CONTROL)]
    counts = {t: 0 for t, _, _ in topics}
    for name, typ, q in topics:
        node.create_subscription(typ, name, lambda _m, n=name: counts.__setitem__(n, counts[n] + 1),
                                 q)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.1)
    for name, n in counts.items():
        print('%-18s %8d messages in %.1f s' % (name, n, seconds))
    node.destroy_node()
    rclpy.shutdown()
    return 0 if counts[namespace + '/clock'] > 0 else 1


def print_layer_table(layers, out=sys.stdout) -> None:
    out.write('layer dir  h_sd[mm] w_sd[mm] h_sd_ex  w_sd_ex  dh[mm]  w[mm]  fallbacks '
              'dwell[s]\n')
    for st in layers:
        dwell = st.get('dwell', math.nan)
        out.write('%5d %3d  %8s %8s %8s %8s %7s %6s %6d %9s\n' % (
            st['layer'], st['direction'], _fmt(st['height_sd']), _fmt(st['width_sd']),
            _fmt(st['height_sd_ex']), _fmt(st['width_sd_ex']),
            _fmt(st['mean_layer_height'], digits=2), _fmt(st['mean_width'], digits=2),
            st['fallback_count'], '-' if math.isnan(dwell) else '%.1f' % dwell))


def cmd_build(args) -> int:
    env = _domain_env(args)
    run_dir = _run_dir(args, 'build')
    graph = _start_graph(args, run_dir, env)
    result = None
    try:
        result = run_build_goal(args)
    finally:
        # with the goal's result in hand no build runs: the sequencer need not go first
        codes = graph.stop(build_ended=result is not None)
    if result is None:
        return 1
    layers = result['layers']
    print_layer_table(layers)
    print('mean height SD %s mm, width SD %s mm (edges excluded: %s, %s mm); build time '
          '%.0f s; %s' % (_fmt(result['mean_height_sd']), _fmt(result['mean_width_sd']),
                          _fmt(result['mean_height_sd_ex']), _fmt(result['mean_width_sd_ex']),
                          result['build_time'], result['message']))
    result['exit_statuses'] = codes
    result['run_dir'] = run_dir
    result['bag'] = overrides_bag(args, run_dir)
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(result, f, indent=2)
    return 0 if result['success'] else 1


def overrides_bag(args, run_dir):
    return None if args.bag is None else (args.bag or os.path.join(run_dir, 'bag'))


def run_recorded(args, run_dir: str, bags: str, goals):
    """Bring the graph up with the recorder writing one bag per build into `bags`, run the
    goals one after the other, stop the graph; the results, or None on failure."""
    if os.path.exists(bags) and os.listdir(bags):
        print('waam %s: %s is not empty' % (args.job, bags), file=sys.stderr)
        return None
    env = _domain_env(args)
    args.bag, args.split_bags = bags, True
    graph = _start_graph(args, run_dir, env)
    results = None
    try:
        results = run_build_goal(args, goals)
        return results
    finally:
        graph.stop(build_ended=results is not None)


def cmd_campaign(args) -> int:
    """Run the walls of a data campaign through the graph, one bag per wall."""
    from waam_tools.core.campaign import campaign
    from waam_interfaces.action import BuildPart
    run_dir = _run_dir(args, 'campaign')
    bags = os.path.join(run_dir, 'bags')
    walls = campaign(n_levels=args.levels, n_layers=args.layers, seed=args.seed)
    if args.walls:
        walls = [w for w in walls if w.wall in set(args.walls)]
    if args.in_process:
        return _campaign_in_process(args, run_dir, walls)
    goals = []
    for w in walls:
        layer, frac, v_t, v_w = w.arrays()
        goals.append(BuildPart.Goal(
            build_id=w.build_id, strategy='program', n_layers=args.layers, dwell=args.dwell,
            program_layer=[int(x) for x in layer], program_fraction=frac.tolist(),
            program_torch_speed=v_t.tolist(), program_wire_feed_rate=v_w.tolist()))
    results = run_recorded(args, run_dir, bags, goals)
    if results is None:
        return 1
    summary = {'run_dir': run_dir, 'bags': bags, 'walls': [
        {'build_id': w.build_id, 'wire_feed_rate': w.wire_feed_rate, 'vpd': w.vpd,
         'layers_done': r['layers_done'], 'success': r['success'], 'wall_time': r['wall_time']}
        for w, r in zip(walls, results)]}
    print('%-28s %10s %6s %7s' % ('wall', 'v_W[mm/s]', 'VPD', 'layers'))
    for w in summary['walls']:
        print('%-28s %10.1f %6.2f %7d' % (w['build_id'], w['wire_feed_rate'] * MM, w['vpd'],
                                         w['layers_done']))
    print('bags in %s; train with: waam train %s --out <dir>' % (bags, bags))
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(summary, f, indent=2)
    return 0 if all(r['success'] for r in results) else 1


def _campaign_in_process(args, run_dir: str, walls) -> int:
    """`waam campaign --in-process`: the walls on the in-process plant, one CSV file."""
    from waam_tools.core.campaign import run_in_process
    from waam_model.core.dataset import write_csv
    from waam_sim_hw.core.protocol import load_plant
    if args.panel is not None:
        args.plant = 'panel:%d' % args.panel
    try:
        load_plant(args.plant, args.preset)
    except (ValueError, OSError) as err:
        print('waam campaign: %s' % err, file=sys.stderr)
        return 2
    rows = []
    t0 = time.perf_counter()
    last = [t0]

    def progress(w, seqs):
        now = time.perf_counter()
        rows.append({'build_id': w.build_id, 'wire_feed_rate': w.wire_feed_rate,
                     'vpd': w.vpd, 'layers_done': len(seqs), 'success': True,
                     'wall_time': now - last[0]})
        last[0] = now
        print('%-28s %10.1f %6.2f %7d' % (w.build_id, w.wire_feed_rate * MM, w.vpd, len(seqs)),
              flush=True)

    print('%-28s %10s %6s %7s' % ('wall', 'v_W[mm/s]', 'VPD', 'layers'))
    seqs = run_in_process(walls, dwell=args.dwell, seed=args.seed, progress=progress,
                          plant_factory=lambda: load_plant(args.plant, args.preset))
    csv_path = write_csv(os.path.join(run_dir, 'campaign.csv'), seqs)
    print('%d layers in %s (%.0f s); train with: waam train %s --out <dir>'
          % (len(seqs), csv_path, time.perf_counter() - t0, csv_path))
    if args.json:
        with open(args.json, 'w') as f:
            json.dump({'run_dir': run_dir, 'csv': str(csv_path), 'walls': rows}, f, indent=2)
    return 0


STRATEGY_ORDER = STRATEGY_NAMES


def cmd_experiment(args) -> int:
    """The four strategies build the same wall through one graph; then the report."""
    from waam_tools.report.evaluate import write_report
    from waam_tools.report.bags import load_build
    from waam_interfaces.action import BuildPart
    strategies = [s for s in args.strategies.split(',') if s]
    unknown = [s for s in strategies if s not in STRATEGY_ORDER]
    if unknown:
        print('waam experiment: unknown strategies %s' % unknown, file=sys.stderr)
        return 2
    stamp = datetime.datetime.now().strftime('%Y%m%d-%H%M%S')
    run_dir = args.out or os.path.join('runs', 'experiment-%s-%s' % (stamp, '-'.join(strategies)))
    os.makedirs(run_dir, exist_ok=True)
    args.out = run_dir
    bags = os.path.join(run_dir, 'bags')
    goals = [BuildPart.Goal(build_id='%02d-%s' % (i, s), strategy=s, n_layers=args.layers,
                            dwell=args.dwell) for i, s in enumerate(strategies)]
    results = run_recorded(args, run_dir, bags, goals)
    if results is None:
        return 1
    builds = [load_build(os.path.join(bags, g.build_id)) for g in goals]
    report_dir = os.path.join(run_dir, 'report')
    from waam_model.defaults import DEFAULT_RNN, resolve
    model = resolve(args.model, DEFAULT_RNN)
    report = write_report(builds, report_dir, model_path=model, base_model_path=model)
    print_sd_table(results)
    print('report: %s' % os.path.join(report_dir, 'report.md'))
    if args.json:
        with open(args.json, 'w') as f:
            json.dump({'run_dir': run_dir, 'bags': bags, 'report': report_dir,
                       'builds': results}, f, indent=2)
    return 0 if all(r['success'] for r in results) else 1


def print_sd_table(results, out=sys.stdout) -> None:
    """The paper's Table of layer-averaged height and width SD (mm), one row per build."""
    out.write('%-14s %8s %8s %10s %10s %7s %8s %7s\n' % ('strategy', 'height', 'width',
                                                        'height(EX)', 'width(EX)', 'layers',
                                                        'build[s]', 'wall[s]'))
    for r in results:
        out.write('%-14s %8s %8s %10s %10s %7d %8.0f %7.0f\n' % (
            r['strategy'], _fmt(r['mean_height_sd']), _fmt(r['mean_width_sd']),
            _fmt(r['mean_height_sd_ex']), _fmt(r['mean_width_sd_ex']), r['layers_done'],
            r.get('build_time', float('nan')), r['wall_time']))


def _graph_args(p):
    p.add_argument('--domain-id', type=int, default=None,
                   help='ROS_DOMAIN_ID of the graph (default: $ROS_DOMAIN_ID or a random one)')
    p.add_argument('--params-dir', default=None,
                   help='folder of YAML files that replace the installed ones by name')
    p.add_argument('--no-sim', action='store_true',
                   help='do not start the simulated cell (real drivers provide the topics)')
    p.add_argument('--power-source', default='sim', choices=POWER_SOURCES,
                   help='sim: the simulated power source and feeder; fronius: the Fronius '
                   'driver and its fake (loopback, a free port) feed the simulated plant')
    p.add_argument('--seed', type=int, default=0, help='plant seed')
    p.add_argument('--real-time-factor', type=float, default=0.0,
                   help='sim seconds per wall second between layers (0: as fast as possible)')
    p.add_argument('--model', default='', help='model file for prediction and adaptation')
    p.add_argument('--startup-timeout', type=float, default=60.0, help='s')
    p.add_argument('--out', default=None, help='run folder (default runs/<job>-<time>)')
    p.add_argument('--namespace', default='',
                   help='ROS namespace of every node (and of the sim clock), so that several '
                   'cells share a ROS domain (default: none)')


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='waam', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest='job', required=True)
    p = sub.add_parser('bringup', help='start the node graph until Ctrl-C')
    _graph_args(p)
    p.add_argument('--show', type=float, default=0.0, metavar='SECONDS',
                   help='count the messages on the main topics for SECONDS, then stop')
    p.set_defaults(func=cmd_bringup)
    p = sub.add_parser('build', help='one build of a thin wall through the node graph')
    _graph_args(p)
    p.add_argument('--strategy', default='baseline',
                   choices=STRATEGY_NAMES)
    p.add_argument('--layers', type=int, default=25, help='layers to print')
    p.add_argument('--dwell', type=float, default=45.0, help='s, inter-layer wait (sim time)')
    p.add_argument('--build-id', default='', help='identifier of the build')
    p.add_argument('--timeout', type=float, default=3600.0, help='s (wall) for the build')
    p.add_argument('--json', default=None, metavar='PATH', help='write the figures as JSON')
    p.add_argument('--bag', default='', metavar='PATH',
                   help='record every topic into this rosbag2 bag (default <run>/bag)')
    p.add_argument('--no-bag', dest='bag', action='store_const', const=None,
                   help='do not record')
    p.add_argument('--storage', default='sqlite3', choices=('sqlite3', 'mcap'))
    p.set_defaults(func=cmd_build)
    p = sub.add_parser('campaign', help='data collection over the operating box, a bag per wall')
    _graph_args(p)
    p.add_argument('--levels', type=int, default=21, help='wire feed levels (walls)')
    p.add_argument('--layers', type=int, default=3, help='layers per wall')
    p.add_argument('--walls', type=int, nargs='*', default=None,
                   help='only these wall indices (default: all)')
    p.add_argument('--dwell', type=float, default=45.0, help='s, inter-layer wait (sim time)')
    p.add_argument('--timeout', type=float, default=3600.0, help='s (wall) per wall')
    p.add_argument('--storage', default='sqlite3', choices=('sqlite3', 'mcap'))
    p.add_argument('--in-process', action='store_true',
                   help='build the walls on the in-process plant (no graph, no scanner, '
                        'seconds per wall) and write <out>/campaign.csv instead of bags')
    p.add_argument('--plant', default='waam_sim_hw.core.plant:ThinWallPlant',
                   metavar='MODULE:CLASS', help='--in-process: the process plant (the plant '
                   'protocol, as cell_sim\'s plant parameter; default: %(default)s)')
    p.add_argument('--preset', default='', metavar='YAML',
                   help='--in-process: material preset of the plant ("": its default)')
    p.add_argument('--panel', type=int, default=None, metavar='SEED',
                   help='--in-process: the plant of the plant panel with this seed (the '
                   'same as --plant panel:SEED)')
    p.add_argument('--json', default=None, metavar='PATH', help='write the summary as JSON')
    p.set_defaults(func=cmd_campaign)
    from waam_tools.train import add_ablation_parser, add_train_parser
    add_train_parser(sub)
    add_ablation_parser(sub)
    from waam_tools.predict import add_predict_parser
    add_predict_parser(sub)
    p = sub.add_parser('experiment', help="the paper's comparison of the four strategies")
    _graph_args(p)
    p.add_argument('--strategies', default=','.join(STRATEGY_ORDER),
                   help='comma-separated, in build order (default: all four)')
    p.add_argument('--layers', type=int, default=25, help='layers per wall')
    p.add_argument('--dwell', type=float, default=45.0, help='s, inter-layer wait (sim time)')
    p.add_argument('--timeout', type=float, default=3600.0, help='s (wall) per build')
    p.add_argument('--storage', default='sqlite3', choices=('sqlite3', 'mcap'))
    p.add_argument('--json', default=None, metavar='PATH', help='write the figures as JSON')
    p.set_defaults(func=cmd_experiment)
    from waam_tools.report.evaluate import add_evaluate_parser
    add_evaluate_parser(sub)
    from waam_tools.replay import add_replay_parser
    add_replay_parser(sub)
    from waam_tools.bench import add_bench_parser
    add_bench_parser(sub)
    from waam_tools.offline import add_offline_parser
    add_offline_parser(sub)
    return parser


def check_args(args) -> str:
    """Why the arguments of a job cannot work, checked before anything starts, or ''.

    Only the arguments the job has are checked (`waam offline` and the model jobs check
    their own).
    """
    def finite(name, lo, hi):
        v = getattr(args, name, None)
        if v is not None and not (isinstance(v, (int, float)) and math.isfinite(v)
                                  and lo <= v <= hi):
            return '--%s %r is outside [%g, %g]' % (name.replace('_', '-'), v, lo, hi)
        return ''
    from waam_tools.offline import json_path_problem, out_dir_problem
    job = getattr(args, 'job', '')
    if job == 'offline':
        return ''  # checks its own (cmd_offline)
    for name, lo, hi in (('layers', 1, 10000), ('levels', 1, 1000), ('dwell', 0.0, 3600.0),
                         ('timeout', 1.0, 7 * 86400.0), ('startup_timeout', 1.0, 3600.0),
                         ('rate', 1e-3, 1e3), ('real_time_factor', 0.0, 1e6),
                         ('show', 0.0, 86400.0)):
        why = finite(name, lo, hi)
        if why:
            return why
    if job == 'campaign' and args.panel is not None:
        if not args.in_process:
            return ('--panel builds on the in-process plant (--in-process); through the graph '
                    "set cell_sim's plant parameter to panel:SEED")
        if not 0 <= args.panel <= 2 ** 31 - 1:
            return '--panel %d is outside [0, 2147483647]' % args.panel
    out = getattr(args, 'out', None)
    if isinstance(out, str) and out and os.path.exists(out) and not os.path.isdir(out):
        return '--out %s is a file, not a folder' % out
    if isinstance(out, str) and out:
        why = out_dir_problem(out)
        if why:
            return why
    path = getattr(args, 'json', None)
    if path and job not in ('train', 'ablation', 'predict'):
        why = json_path_problem(path)
        if why:
            return why
    if getattr(args, 'power_source', 'sim') != 'sim' and getattr(args, 'no_sim', False):
        return ('--power-source %s runs the fake with the simulated cell; without it '
                '(--no-sim) start the driver on its own' % args.power_source)
    try:
        check_namespace(getattr(args, 'namespace', '') or '')
    except ValueError as err:
        return '--%s' % err
    params_dir = getattr(args, 'params_dir', None)
    if params_dir and not os.path.isdir(params_dir):
        return '--params-dir %s is not a folder' % params_dir
    model = getattr(args, 'model', None)
    if model and job != 'evaluate':
        from waam_model.core.io import model_paths
        from waam_model.defaults import resolve
        pt, js = model_paths(resolve(model, model))
        if not (pt.is_file() and js.is_file()):
            return '--model %s: no model there (%s and %s are needed)' % (model, pt.name,
                                                                          js.name)
    return ''


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def main(argv=None) -> int:
    args = make_parser().parse_args(argv)
    why = check_args(args)
    if why:
        print('waam %s: %s' % (args.job, why), file=sys.stderr)
        return 2
    # SIGTERM and SIGHUP end a job as Ctrl-C does: the graph it started is stopped (its
    # nodes also get SIGTERM from the kernel if this process dies without cleaning up).
    # SIGINT too, even where the job was started with it ignored (a background job of a
    # script): a job that runs a cell must stop when told to.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, _interrupt)
    try:
        return args.func(args)
    except RuntimeError as err:
        print('waam %s: %s' % (args.job, err), file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print('waam %s: interrupted' % args.job, file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())

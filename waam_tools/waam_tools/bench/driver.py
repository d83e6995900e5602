"""The run of `waam bench`: the selected sections in turn, then BENCHMARKS.md and the JSON."""
import datetime
import json
import os
import random
import sys
import time
import traceback

from waam_tools.bench.common import _jsonable, _word, Bench, machine_info, SECTIONS, \
    TITLES
from waam_tools.bench.e2e import bench_e2e
from waam_tools.bench.fronius import bench_fronius
from waam_tools.bench.inference import bench_inference
from waam_tools.bench.memory import bench_memory
from waam_tools.bench.report import write_markdown
from waam_tools.bench.sim import bench_sim
from waam_tools.bench.tick import bench_tick
from waam_tools.bench.training import bench_training

RUNNERS = {'inference': bench_inference, 'tick': bench_tick, 'e2e': bench_e2e,
           'sim': bench_sim, 'training': bench_training, 'memory': bench_memory,
           'fronius': bench_fronius}


def run_bench(args) -> int:
    stamp = datetime.datetime.now().strftime('%Y%m%d-%H%M%S')
    out = args.out or os.path.join('runs', 'bench-%s' % stamp)
    os.makedirs(out, exist_ok=True)
    js = args.json or os.path.join(out, 'benchmarks.json')
    domain = args.domain_id if args.domain_id is not None else random.randint(201, 231)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    b = Bench(out, args.quick, domain, args.train_epochs)
    wanted = SECTIONS if not args.sections else tuple(
        s.strip() for s in args.sections.split(',') if s.strip())
    unknown = [s for s in wanted if s not in SECTIONS]
    if unknown:
        print('waam bench: unknown sections %s; allowed: %s' % (unknown, ', '.join(SECTIONS)),
              file=sys.stderr)
        return 2
    res = {'job': 'bench', 'quick': bool(args.quick),
           'created': datetime.datetime.now(datetime.timezone.utc).isoformat(
               timespec='seconds'),
           'machine': machine_info()}
    m = res['machine']
    print('waam bench%s: %s, %s logical cores, %.1f GiB RAM, load %s; Python %s, torch %s, '
          'numpy %s, osqp %s; ROS_DOMAIN_ID %d; out %s'
          % (' --quick' if args.quick else '', m['cpu_model'], m['cores_logical'],
             m['ram_bytes'] / 2 ** 30, ', '.join('%.2f' % x for x in m['loadavg_start']),
             m['python'], m['torch'], m['numpy'], m['osqp'], domain, out), flush=True)
    failed = False
    # The graph builds go last so the recording run can be sized to what is left of the
    # budget; the report keeps the numbered order.
    order = ('inference', 'tick', 'e2e', 'fronius', 'training', 'memory', 'sim')
    for sec in order:
        if sec not in wanted:
            res[sec] = {'skipped': 'not selected (--sections)'}
            continue
        print('\n== %s' % TITLES[sec], flush=True)
        t0 = time.monotonic()
        try:
            res[sec] = RUNNERS[sec](b)
            res[sec]['section_seconds'] = time.monotonic() - t0
        except Exception:  # noqa: B902 -- report the section as failed, go on
            failed = True
            res[sec] = {'error': traceback.format_exc()[-3000:]}
            print(res[sec]['error'], file=sys.stderr, flush=True)
        print('  (%.1f s)' % (time.monotonic() - t0), flush=True)
    res['model'] = b.model_info
    res['checks'] = b.checks
    m['loadavg_end'] = list(os.getloadavg())
    res['seconds'] = b.elapsed()
    res['exit_status'] = 1 if failed else 0
    md = os.path.join(out, 'BENCHMARKS.md')
    res['files'] = {'markdown': md, 'json': js}
    clean = _jsonable({k: res[k] for k in ('job', 'created', 'quick', 'seconds', 'exit_status',
                                           'files', 'machine', 'model', 'checks')
                       + SECTIONS})
    write_markdown(md, res)
    os.makedirs(os.path.dirname(os.path.abspath(js)), exist_ok=True)
    with open(js, 'w') as f:
        json.dump(clean, f, indent=2)
    print('\n== Summary')
    for c in res['checks']:
        print('  %-10s %-58s %14s  target %-18s %s' % (c['section'], c['name'], c['shown'],
                                                       c['target'], _word(c['pass'])))
    print('\nwrote %s and %s (%.0f s)' % (md, js, res['seconds']))
    return res['exit_status']


def render_markdown(json_path: str, out=None) -> int:
    """BENCHMARKS.md from the JSON of an earlier run (the committed figures): `out` is the
    markdown file or its folder (default BENCHMARKS.md here). 2 when the JSON is not one."""
    try:
        with open(json_path) as f:
            res = json.load(f)
        if not isinstance(res, dict) or res.get('job') != 'bench' or 'machine' not in res:
            raise ValueError('not the JSON of a waam bench run')
        res.setdefault('checks', [])
        md = out or 'BENCHMARKS.md'
        if os.path.isdir(md):
            md = os.path.join(md, 'BENCHMARKS.md')
        write_markdown(md, res)
    except (OSError, ValueError, KeyError, TypeError) as err:
        print('waam bench: --from-json %s: %s' % (json_path, err), file=sys.stderr)
        return 2
    print('wrote %s from %s' % (md, json_path))
    return 0

"""`waam bench --quick` runs every section end to end (node processes over DDS included) and
writes its JSON and BENCHMARKS.md. Only the structure is checked, never a timing value: the
figures depend on the machine and its load."""
import json
import subprocess
import sys

import pytest

pytest.importorskip('rclpy')
from conftest import next_domain_id  # noqa: E402

STATS = {'n', 'mean', 'sd', 'min', 'p50', 'p99', 'max'}
TOP = {'job', 'created', 'quick', 'seconds', 'exit_status', 'files', 'machine', 'model',
       'checks', 'inference', 'tick', 'e2e', 'sim', 'training', 'memory', 'fronius'}
MACHINE = {'cpu_model', 'cores_logical', 'cores_physical', 'ram_bytes', 'python', 'torch',
           'numpy', 'osqp', 'date', 'loadavg_start', 'loadavg_end', 'commit'}
TITLES = ('1. Single-step inference', '2. Control tick in process', '3. End to end over DDS',
          '4. Simulation throughput', '5. Training and fine-tuning',
          '6. Memory and torch imports', '7. Fronius driver: command to register')


@pytest.fixture(scope='module')
def quick(tmp_path_factory):
    tmp = tmp_path_factory.mktemp('bench')
    out, js = tmp / 'out', tmp / 'figures.json'
    cmd = [sys.executable, '-m', 'waam_tools.bench', '--quick', '--out', str(out),
           '--json', str(js), '--domain-id', str(next_domain_id())]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-4000:]
    return json.loads(js.read_text()), out, proc.stdout


def test_json_has_every_section_and_key(quick):
    data, out, _ = quick
    assert TOP <= set(data)
    assert data['job'] == 'bench' and data['quick'] is True and data['exit_status'] == 0
    assert MACHINE <= set(data['machine'])
    assert data['model']['source'] in ('shipped', 'fallback')
    for sec in ('inference', 'tick', 'e2e', 'sim', 'training', 'memory', 'fronius'):
        assert 'error' not in data[sec] and 'skipped' not in data[sec], sec

    inf = data['inference']
    assert inf['structures'] == ['rnn', 'lstm', 'gru', 'narx'] and inf['sizes'] == [3, 8, 16, 64]
    assert len(inf['results']) == 16
    for r in inf['results']:
        assert STATS <= set(r['torch']) and STATS <= set(r['numpy'])
        assert {'structure', 'size', 'ratio_mean', 'ratio_p50'} <= set(r)

    tick = data['tick']
    for key in ('numpy', 'numpy_predict', 'numpy_control', 'numpy_qp_solve', 'torch',
                'torch_predict'):
        assert STATS <= set(tick[key]), key
    assert {'ticks', 'ratio_p50', 'ratio_p99', 'qp_status', 'target_p99_s', 'pass'} <= set(tick)
    assert tick['ticks'] > 0

    e2e = data['e2e']
    assert STATS <= set(e2e['latency']) and STATS <= set(e2e['prediction_latency'])
    assert {'n', 'mean', 'sd', 'max_dev'} <= set(e2e['interarrival'])
    assert {'periods', 'missing', 'fallback_commands', 'note', 'target_p99_s',
            'pass'} <= set(e2e)
    assert e2e['periods'] > 0 and 'wire_feed_state' in e2e['note']
    floor = e2e['dds_floor']['round_trip']
    assert STATS <= set(floor) and floor['n'] > 0 and 0.0 < floor['p50'] < 0.1
    assert e2e['ratio_to_floor_p50'] > 0.0

    sim = data['sim']
    assert {'layers', 'sim_time_s', 'sim_time_source', 'wall_s', 'rtf', 'target',
            'pass'} <= set(sim['inprocess'])
    assert {'layers', 'sim_time_s', 'sim_time_source', 'wall_build_s', 'rtf', 'success',
            'target', 'pass'} <= set(sim['graph'])
    assert 'graph_recording' in sim

    tr = data['training']
    assert {'source', 'n_layers', 'n_samples', 'note'} <= set(tr['data'])
    assert {'per_epoch_s', 'epochs_5000_s', 'epochs_5000_source', 'runs'} <= set(tr)
    for key in ('finetune', 'finetune_all_weights'):
        assert {'samples', 'seconds', 'max_s', 'target_s', 'budget_s', 'pass'} <= set(tr[key])
    assert tr['finetune']['params']['scope'] == 'offset'
    assert tr['finetune_all_weights']['epochs_done'][0] == tr['finetune']['params']['epochs']

    mem = data['memory']
    assert {'cell_sim', 'profile_processor', 'build_sequencer', 'rnn_prediction',
            'geometry_controller', 'model_adapter'} <= set(mem['processes'])
    for p in mem['processes'].values():
        assert {'rss_start', 'rss_after', 'rss_peak', 'torch_mapped', 'nodes'} <= set(p)
    assert set(mem['targets']) == {'cell_sim', 'profile_processor', 'build_sequencer',
                                   'geometry_controller'}
    assert {'import_check', 'short_run', 'pass'} <= set(mem)

    for c in data['checks']:
        assert {'section', 'name', 'value', 'unit', 'target', 'pass'} <= set(c)
    assert {c['section'] for c in data['checks']} == {'inference', 'tick', 'e2e', 'sim',
                                                     'training', 'memory', 'fronius'}
    fr = data['fronius']
    assert STATS <= set(fr['latency']) and fr['commands'] > 0
    assert fr['missing'] == 0 and fr['latency']['n'] == fr['commands']
    assert 0.0 < fr['latency']['p50'] < 1.0 and fr['poll_period_s'] > 0.0


def test_markdown_mentions_every_section_and_the_machine(quick):
    data, out, stdout = quick
    md = (out / 'BENCHMARKS.md').read_text()
    assert data['files']['markdown'] == str(out / 'BENCHMARKS.md')
    for title in TITLES:
        assert '## ' + title in md, title
    assert '## Machine' in md and data['machine']['cpu_model'] in md
    for word in ('Python', 'torch', 'numpy', 'osqp', 'RAM'):
        assert word in md
    assert 'bead_geometry' in md  # the note on what the end-to-end path is
    # every figure with a target is printed with a plain PASS or MISS
    assert all(('PASS' in line or 'MISS' in line) for line in md.splitlines()
               if line.startswith('| ') and '| target |' not in line and ' < ' in line
               and line.count('|') == 6)
    assert 'PASS' in stdout or 'MISS' in stdout


def test_markdown_is_regenerated_from_the_json_alone(quick, tmp_path):
    """`waam bench --from-json` writes the same BENCHMARKS.md from the run's JSON (the
    committed figures) as the run wrote, and refuses a file that is not such a JSON."""
    data, out, _ = quick
    again = tmp_path / 'BENCHMARKS.md'
    cmd = [sys.executable, '-m', 'waam_tools.bench', '--from-json',
           data['files']['json'], '--out', str(again)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert again.read_text() == (out / 'BENCHMARKS.md').read_text()
    bad = tmp_path / 'bad.json'
    bad.write_text('{"job": "train"}')
    proc = subprocess.run(cmd[:4] + [str(bad), '--out', str(tmp_path)], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2 and 'not the JSON of a waam bench run' in proc.stderr

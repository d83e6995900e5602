"""A short constant-input build through the real node graph on sim time (real rclpy nodes
over DDS, the OSQP controller, the recorder): it completes, is recorded, every command lies
within the bounds and the rate limits, and the lockstep loses no command."""
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip('rclpy')
from rosbags.highlevel import AnyReader  # noqa: E402

from conftest import next_domain_id  # noqa: E402
from waam_common.bag_types import waam_typestore  # noqa: E402

U_MIN, U_MAX = np.array([0.002, 0.0212]), np.array([0.015, 0.1058])
MODE_CRATER_FILL = 4        # ProcessCommand.MODE_CRATER_FILL
DU_MAX = np.array([0.002, 0.00423])


def run_build(tmp_path, strategy, layers=2, dwell=5.0, extra=()):
    out = tmp_path / strategy
    cmd = [sys.executable, '-m', 'waam_tools.cli', 'build', '--strategy', strategy,
           '--layers', str(layers), '--dwell', str(dwell), '--out', str(out),
           '--json', str(out) + '.json', '--domain-id', str(next_domain_id())] + list(extra)
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    with open(str(out) + '.json') as f:
        return json.load(f), out, proc.stdout


def read_bag(path):
    topics = {}
    with AnyReader([Path(path)], default_typestore=waam_typestore()) as reader:
        for conn, stamp, raw in reader.messages():
            topics.setdefault(conn.topic, []).append((stamp, reader.deserialize(raw,
                                                                                conn.msgtype)))
    return topics


def check_commands(topics, strategy):
    """Every command in bounds, within the rate limit of its predecessor in the layer."""
    cmds = [m for _, m in topics['/process_command']]
    assert cmds
    by_layer = {}
    for m in cmds:
        by_layer.setdefault(m.layer, []).append(m)
    for layer, ms in by_layer.items():
        ms.sort(key=lambda m: m.period)
        assert [m.period for m in ms] == list(range(len(ms))), 'a period without command'
        # a crater fill (the torch standing at the path end) ends the layer: v_T 0, v_W at
        # most the layer's last and within the box
        fill = [m for m in ms if m.mode == MODE_CRATER_FILL]
        ms = ms[:len(ms) - len(fill)]
        assert all(m.mode != MODE_CRATER_FILL for m in ms), 'fill mid-layer'
        if fill:
            assert all(m.torch_speed == 0.0 for m in fill)
            v = np.array([m.wire_feed_rate for m in fill])
            assert np.all(v >= U_MIN[1] - 1e-12) and np.all(v <= ms[-1].wire_feed_rate + 1e-12)
        u = np.array([[m.torch_speed, m.wire_feed_rate] for m in ms])
        assert np.all(np.isfinite(u))
        assert np.all(u >= U_MIN - 1e-12) and np.all(u <= U_MAX + 1e-12)
        assert np.all(np.abs(np.diff(u, axis=0)) <= DU_MAX + 1e-12)
        stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in ms]
        assert np.allclose(np.diff(stamps), 0.1, atol=1e-6), 'commands on the 10 Hz grid'
    return by_layer


@pytest.fixture
def baseline(baseline_build):
    return baseline_build


def test_baseline_build_completes_and_prints_table(baseline):
    result, _, stdout = baseline
    assert result['success'] and result['layers_done'] == 2
    assert 'h_sd[mm]' in stdout and 'mean height SD' in stdout
    # what the job sets over the YAML files is said, not silent
    said = [line for line in stdout.splitlines()
            if line.startswith('parameters set over the YAML files: ')]
    assert said and ('geometry_controller: first_prediction_timeout=1.5, prediction_timeout=0.5'
                     in said[0]), stdout[:2000]
    for st in result['layers']:
        assert 0.0 < st['height_sd'] < 0.002 and 0.0 < st['width_sd'] < 0.002
        assert 0.0012 < st['mean_layer_height'] < 0.0026
        assert 0.004 < st['mean_width'] < 0.0065
        assert st['fallback_count'] == 0
    assert all(code == 0 for code in result['exit_statuses'].values()), result['exit_statuses']


def test_baseline_bag_holds_the_graph_and_safe_commands(baseline):
    result, out, _ = baseline
    topics = read_bag(result['bag'])
    for name in ('/clock', '/process_command', '/wire_feed_state', '/torch_state',
                 '/joint_states', '/line_profile', '/bead_geometry', '/layer_plan',
                 '/layer_record', '/control_step', '/arc_state', '/temperature_proxy'):
        assert topics.get(name), name
    by_layer = check_commands(topics, 'baseline')
    for ms in by_layer.values():  # constant input
        assert all(m.torch_speed == 0.0075 and m.wire_feed_rate == 0.0635 for m in ms)
    records = [m for _, m in topics['/layer_record']]
    assert [r.stats.layer for r in records] == [0, 1]
    for r in records:
        assert len(r.s) == len(r.torch_speed) == len(r.layer_height) == len(by_layer[
            r.stats.layer])
        assert np.isfinite(np.asarray(r.layer_height)).mean() > 0.8
    geoms = [m for _, m in topics['/bead_geometry'] if m.valid]
    assert np.median([g.n_profiles for g in geoms]) == 25, 'laser lines lost'
    # the recorded SDs are the wall's along its path, not the samples': each sample weighs
    # the stretch of path nearer to it than to its neighbours (the scanner samples once a
    # period, and the run-out after arc off carries it faster than the layer's speed)
    for r in records:
        g = sorted((m.s, m.total_height, m.width) for m in geoms if m.layer == r.stats.layer
                   and np.isfinite(m.total_height) and 0.0 <= m.s <= 0.11)
        s, h, w = (np.array(x) for x in zip(*g))
        d = np.diff(s)
        run_out = d[-6:] if r.stats.direction > 0 else d[:6]       # where the arc went off
        assert d.max() < 0.005 and np.median(run_out) > 1.2 * np.median(d), 'no run-out'
        cells = np.diff(np.concatenate(([s[0] - d[0] / 2], (s[1:] + s[:-1]) / 2,
                                        [s[-1] + d[-1] / 2])))
        for got, x in ((r.stats.height_sd, h), (r.stats.width_sd, w)):
            mean = np.sum(cells * x) / np.sum(cells)
            assert got == pytest.approx(np.sqrt(np.sum(cells * (x - mean) ** 2) / np.sum(cells)),
                                        rel=1e-6)
        print('layer %d height SD [mm]: along the path %.4f, per sample %.4f' % (
            r.stats.layer, r.stats.height_sd * 1e3, np.std(h) * 1e3))
    log = open(os.path.join(out, 'logs', 'cell_sim.log')).read()
    assert 'no command for period' not in log and 'not out within' not in log, log
    # every message with a header names its frame (diagnostics aside)
    frames = {name: {m.header.frame_id for _, m in msgs}
              for name, msgs in topics.items()
              if name != '/diagnostics' and hasattr(msgs[0][1], 'header')}
    assert all(f and '' not in f for f in frames.values()), frames
    for name in ('/process_command', '/wire_feed_state', '/arc_state', '/layer_plan',
                 '/layer_record', '/control_step', '/bead_geometry'):
        assert frames[name] == {'waam_path'}, (name, frames[name])


def test_baseline_bag_holds_the_250hz_streams_in_order(baseline):
    """The simulator publishes a period's joint states and laser lines after the next
    boundary (so that control overlaps with it): they must still come in stamp order, one
    per stamp, 25 per printing period (the processor's 25 lines per geometry, checked above,
    show they are also in time for it). The bag's receive times are the recorder's own sim
    clock, which runs in 1 s steps between layers, so they are not compared here."""
    result, _, _ = baseline
    topics = read_bag(result['bag'])
    for name in ('/joint_states', '/line_profile'):
        stamp = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
                          for _, m in topics[name]])
        assert np.all(np.diff(stamp) > 0), name + ' out of stamp order or repeated'
    lines = [m for _, m in topics['/line_profile']]
    periods = np.floor(np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
                                 for m in lines]) / 0.1 + 1e-9).astype(int)
    _, counts = np.unique(periods, return_counts=True)
    assert np.median(counts) == 25 and counts.max() == 25


def test_recorded_layer_stats_match_the_bag(baseline):
    """The sequencer records a layer only once the geometry of its last period is in: the
    LayerStats it published equal those `waam evaluate` recomputes from the bag's
    bead_geometry (a geometry that came after the layer was recorded would differ)."""
    from waam_tools.report.bags import load_build
    from waam_tools.report.evaluate import _build_entry
    result, _, _ = baseline
    entry, _ = _build_entry(load_build(result['bag']))
    assert entry['stats_check']['checked']
    assert entry['stats_check']['mismatches'] == []

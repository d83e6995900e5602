"""Two simulated cells in one ROS domain, each under its own namespace (`--namespace`):
the installed YAML files apply in both (the builds run on their own sim clocks), each
build goal reaches its own cell, and each bag holds its own cell's topics only."""
import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip('rclpy')
from rosbags.highlevel import AnyReader  # noqa: E402

from conftest import next_domain_id  # noqa: E402
from waam_common.bag_types import waam_typestore  # noqa: E402


def _start(tmp_path, name, domain, seed):
    cmd = [sys.executable, '-m', 'waam_tools.cli', 'build', '--namespace', name,
           '--domain-id', str(domain), '--seed', str(seed), '--layers', '1',
           '--strategy', 'baseline', '--dwell', '2', '--bag', '', '--startup-timeout', '120',
           '--out', str(tmp_path / name), '--json', str(tmp_path / (name + '.json'))]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _topics(bag):
    counts, clock = Counter(), []
    with AnyReader([Path(bag)], default_typestore=waam_typestore()) as reader:
        for conn, _, raw in reader.messages():
            counts[conn.topic] += 1
            if conn.topic.endswith('/clock'):
                m = reader.deserialize(raw, conn.msgtype)
                clock.append(m.clock.sec + m.clock.nanosec * 1e-9)
    return counts, np.array(clock)


def test_two_namespaced_cells_share_a_domain(tmp_path):
    domain = next_domain_id()
    procs = {name: _start(tmp_path, name, domain, seed)
             for name, seed in (('cellA', 0), ('cellB', 1))}
    logs = {name: p.communicate(timeout=600)[0] for name, p in procs.items()}
    for name, p in procs.items():
        assert p.returncode == 0, logs[name]
    heights = {}
    for name in procs:
        result = json.load(open(tmp_path / (name + '.json')))
        assert result['success'] and result['layers_done'] == 1, result
        heights[name] = result['mean_height_sd']
        counts, clock = _topics(result['bag'])
        assert counts, name
        # only this cell's topics, under its namespace, its own clock among them
        assert all(t.startswith('/%s/' % name) for t in counts), sorted(counts)
        for t in ('layer_record', 'process_command', 'bead_geometry', 'clock'):
            assert counts['/%s/%s' % (name, t)] > 0, (t, sorted(counts))
        assert counts['/%s/layer_record' % name] == 1
        # one clock, not two interleaved: sim time never goes back
        assert clock.size > 10 and np.all(np.diff(clock) >= 0.0), name
    # the cells ran their own plants (seeds 0 and 1)
    assert heights['cellA'] != heights['cellB']


def test_a_bad_namespace_is_refused_before_anything_starts(tmp_path):
    proc = subprocess.run([sys.executable, '-m', 'waam_tools.cli', 'build',
                           '--namespace', 'cell-A', '--out', str(tmp_path / 'x')],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "namespace 'cell-A' is invalid" in proc.stderr
    assert not (tmp_path / 'x' / 'logs').exists()

"""Every node a `waam` job starts dies with it, however the job ends."""
import os
import signal
import sys
import time

import psutil
import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), 'helpers'))
from procs import alive as proc_alive, Proc  # noqa: E402

pytestmark = pytest.mark.slow


def _stop_bound():
    from waam_tools.graph import RECORDER_STOP_S, SEQUENCER_STOP_S
    return SEQUENCER_STOP_S + 5.0 + RECORDER_STOP_S + 2.0


STOP_BOUND_S = _stop_bound()


def _bringup(domain_id, tmp_path):
    p = Proc([sys.executable, '-m', 'waam_tools.cli', 'bringup', '--out',
              str(tmp_path / 'run')], domain_id, str(tmp_path / 'bringup.log'))
    assert p.wait_for('node graph up', 90.0), p.output()[-3000:]
    nodes = psutil.Process(p.proc.pid).children(recursive=True)
    assert len(nodes) >= 5, nodes
    return p, nodes


def _gone_within(procs, seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        alive = [q for q in procs if proc_alive(q)]
        if not alive:
            return []
        time.sleep(0.1)
    return alive


@pytest.mark.parametrize('sig', [signal.SIGKILL, signal.SIGTERM, signal.SIGINT])
def test_no_node_outlives_waam(domain_id, tmp_path, sig):
    p, nodes = _bringup(domain_id, tmp_path)
    os.kill(p.proc.pid, sig)
    # SIGKILL: the kernel's SIGTERM to every node; otherwise the job's own stop, whose
    # longest path is the sequencer's, the other nodes' and the recorder's time in turn
    alive = _gone_within(nodes, 5.0 if sig == signal.SIGKILL else STOP_BOUND_S)
    names = []
    for q in alive:
        try:
            names.append(q.cmdline()[:2])
            q.kill()
        except psutil.Error:
            pass
    assert not alive, names
    p.proc.wait(10.0)
    if sig != signal.SIGKILL:
        assert 'Traceback' not in p.output(), p.output()[-3000:]


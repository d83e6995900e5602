"""Every node a `waam` job starts dies with it, however the job ends."""
import os
import signal
import sys
import time

import psutil
import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), 'helpers'))
from procs import Proc  # noqa: E402

pytestmark = pytest.mark.slow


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
        alive = [q for q in procs if q.is_running() and q.status() != psutil.STATUS_ZOMBIE]
        if not alive:
            return []
        time.sleep(0.1)
    return alive


@pytest.mark.parametrize('sig', [signal.SIGKILL, signal.SIGTERM, signal.SIGINT])
def test_no_node_outlives_waam(domain_id, tmp_path, sig):
    p, nodes = _bringup(domain_id, tmp_path)
    os.kill(p.proc.pid, sig)
    alive = _gone_within(nodes, 10.0 if sig != signal.SIGKILL else 5.0)
    for q in alive:
        q.kill()
    assert not alive, [q.cmdline()[:2] for q in alive]
    p.proc.wait(10.0)
    if sig != signal.SIGKILL:
        assert 'Traceback' not in p.output(), p.output()[-3000:]

"""`waam bringup` supervises its graph: every node is essential, so any exit of one, a
clean one too, is reported and stops the whole graph."""
import os
import signal
import sys
import time

import psutil
import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), 'helpers'))
from procs import alive as proc_alive, Proc  # noqa: E402

pytestmark = pytest.mark.slow


def test_a_node_that_exits_cleanly_stops_the_bringup(domain_id, tmp_path):
    p = Proc([sys.executable, '-m', 'waam_tools.cli', 'bringup', '--out',
              str(tmp_path / 'run')], domain_id, str(tmp_path / 'bringup.log'))
    try:
        assert p.wait_for('node graph up', 90.0), p.output()[-3000:]
        kids = psutil.Process(p.proc.pid).children(recursive=True)
        target = [c for c in kids if any('profile_processor' in a for a in c.cmdline())]
        assert target, [c.cmdline() for c in kids]
        os.kill(target[0].pid, signal.SIGINT)          # exits 0
        t0 = time.monotonic()
        code = p.proc.wait(30.0)
        assert code == 1, p.output()[-3000:]
        assert time.monotonic() - t0 < 30.0
        out = p.output()
        assert 'a node exited' in out and 'profile_processor with status 0' in out, out[-2000:]
        time.sleep(1.0)
        assert not [c for c in kids if proc_alive(c)]
    finally:
        p.close()

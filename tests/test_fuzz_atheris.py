"""Runs the atheris fuzz targets (tests/fuzz/fuzz_targets.py) with a fixed seed and a fixed
number of inputs; an invariant violation is a libFuzzer crash and fails the test.

The suite's budget is 30 000 profile inputs and 5 000 controller sequences (about a minute
on 2 cores); WAAM_FUZZ_LONG=1 runs the long budget (100 000 and 15 000, about 3 minutes)."""
import os
import re
import subprocess
import sys

import pytest

pytest.importorskip('atheris')
HERE = os.path.dirname(os.path.abspath(__file__))
TARGETS = os.path.join(HERE, 'fuzz', 'fuzz_targets.py')


LONG = os.environ.get('WAAM_FUZZ_LONG', '') not in ('', '0')
BUDGET = [('profile', 100000), ('controller', 15000)] if LONG else \
    [('profile', 30000), ('controller', 5000)]


@pytest.mark.parametrize('target,runs', BUDGET)
def test_atheris_target(target, runs, tmp_path, capsys):
    proc = subprocess.run([sys.executable, TARGETS, target, '-runs=%d' % runs, '-seed=1',
                           '-max_len=4096', '-artifact_prefix=%s/' % tmp_path],
                          capture_output=True, text=True, timeout=900, cwd=str(tmp_path))
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log[-4000:]
    done = re.search(r'Done (\d+) runs', log)
    assert done and int(done.group(1)) >= runs, log[-2000:]
    cov = re.findall(r'cov: (\d+)', log)
    with capsys.disabled():
        print('\n[atheris %s] %s inputs run, coverage %s edges'
              % (target, done.group(1), cov[-1] if cov else '?'))

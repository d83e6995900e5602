"""Runs the atheris fuzz targets (tests/fuzz/fuzz_targets.py) with a fixed seed and a fixed
number of inputs; an invariant violation is a libFuzzer crash and fails the test."""
import os
import re
import subprocess
import sys

import pytest

pytest.importorskip('atheris')
HERE = os.path.dirname(os.path.abspath(__file__))
TARGETS = os.path.join(HERE, 'fuzz', 'fuzz_targets.py')


@pytest.mark.parametrize('target,runs', [('profile', 100000), ('controller', 15000)])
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

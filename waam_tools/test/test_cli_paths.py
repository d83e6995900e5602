"""Output paths are checked by trying them, before a job does any work: a folder under a
file, a file where nothing can be created (/proc refuses even root), a folder that is a
file. Nothing is left behind by the check."""
import os

import pytest

from waam_tools.cli import check_args, make_parser
from waam_tools.offline import json_path_problem, out_dir_problem


def _why(argv):
    return check_args(make_parser().parse_args([str(a) for a in argv]))


@pytest.fixture
def afile(tmp_path):
    f = tmp_path / 'a_file'
    f.write_text('x')
    return f


@pytest.mark.parametrize('job', [['experiment'], ['evaluate', 'bags'], ['bench']])
def test_out_under_a_file_is_refused_naming_it(job, afile):
    why = _why(job + ['--out', afile / 'sub'])
    assert 'is a file, not a folder' in why and str(afile) in why, why


def test_out_and_json_where_nothing_can_be_created(tmp_path):
    assert 'cannot be written' in _why(['experiment', '--out', '/proc/waam-out'])
    why = _why(['offline', '--json', '/proc/waam.json'])
    assert why == '' or 'cannot be written' in why   # offline checks its own, below
    assert 'cannot be written' in json_path_problem('/proc/waam.json')
    assert 'cannot be written' in json_path_problem(tmp_path / 'missing' / 'x.json')
    assert 'cannot be written' in json_path_problem(tmp_path)


def test_good_paths_pass_and_the_checks_leave_nothing(tmp_path):
    before = set(os.listdir(tmp_path))
    assert out_dir_problem(tmp_path / 'new' / 'deeper') == ''
    assert json_path_problem(tmp_path / 'x.json') == ''
    existing = tmp_path / 'old.json'
    existing.write_text('{"kept": true}')
    assert json_path_problem(existing) == ''
    assert existing.read_text() == '{"kept": true}'
    assert set(os.listdir(tmp_path)) == before | {'old.json'}
    assert _why(['experiment', '--out', tmp_path / 'exp', '--json', tmp_path / 'e.json']) == ''

"""Every job's arguments are range-checked before anything starts: one line, status 2."""
import os

import pytest

pytest.importorskip('rclpy')
from waam_tools.cli import main  # noqa: E402


@pytest.mark.parametrize('argv, word', [
    (['build', '--layers', '-1'], '--layers'), (['build', '--layers', '1000000000'], '--layers'),
    (['build', '--dwell', 'nan'], '--dwell'), (['experiment', '--dwell', '-1'], '--dwell'),
    (['campaign', '--in-process', '--levels', '0'], '--levels'),
    (['campaign', '--in-process', '--levels', '-1'], '--levels'),
    (['replay', '/tmp', '--rate', 'nan'], '--rate'), (['replay', '/tmp', '--rate', '0'], '--rate'),
    (['build', '--model', '/nonexistent.pt'], '--model'),
    (['build', '--params-dir', '/nonexistent'], '--params-dir'),
    (['build', '--json', '/nonexistent/x.json'], '--json'),
    (['offline', '--layers', '0'], '--layers'), (['offline', '--dwell', 'inf'], '--dwell'),
])
def test_bad_argument_stops_the_job_before_it_starts(argv, word, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith('waam ') and word in err[0]


def test_out_that_is_a_file_is_refused(tmp_path, capsys):
    f = tmp_path / 'afile'
    f.write_text('x')
    assert main(['build', '--out', str(f)]) == 2
    assert 'is a file' in capsys.readouterr().err


@pytest.mark.parametrize('job', [['offline', '--layers', '1'],
                                 ['campaign', '--in-process', '--levels', '1', '--layers', '1']])
def test_a_plant_that_cannot_be_loaded_is_named(job, tmp_path, capsys):
    argv = job + ['--plant', 'no_such_module:Plant']
    if job[0] == 'campaign':
        argv += ['--out', str(tmp_path / 'c')]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert 'no_such_module:Plant' in err and 'cannot load plant' in err


def test_in_process_campaign_takes_a_preset(tmp_path, capsys):
    from waam_model.core.dataset import read_csv
    from ament_index_python.packages import get_package_share_directory
    hot = os.path.join(get_package_share_directory('waam_sim_hw'), 'config',
                       'material_er316l_hot.yaml')
    out = tmp_path / 'c'
    assert main(['campaign', '--in-process', '--levels', '1', '--layers', '2', '--preset', hot,
                 '--out', str(out)]) == 0
    seqs = read_csv(out / 'campaign.csv')
    assert len(seqs) == 2 and all('temperature' in q.context for q in seqs)

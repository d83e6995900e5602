"""Every job's arguments are range-checked before anything starts: one line, status 2."""
import pytest

pytest.importorskip('rclpy')
from waam_controller.cli import main  # noqa: E402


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

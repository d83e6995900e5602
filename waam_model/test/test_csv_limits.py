"""Hostile CSV files: read_csv refuses a file too large, a line too long and a NUL byte
without reading the file whole (real files, sparse where large), and `waam train` says so
in one line."""
import argparse
import os
import threading
import time
import tracemalloc

import pytest

from waam_model.core import dataset
from waam_model.core.dataset import CSV_MAX_BYTES, CSV_MAX_LINE, read_csv
from waam_tools.train import add_train_parser

HEADER = 'build,layer,direction,s,v_T,v_W,dh,w\n'
ROW = 'b,0,1,%r,0.008,0.07,0.0015,0.005\n'
GB = 2**30


def _good_rows(n):
    return ''.join(ROW % (0.001 * (k + 1)) for k in range(n))


def _nul_flood(path, size=5 * GB):
    """A few KB of good CSV, then NUL bytes up to `size` (a sparse file: no disk used)."""
    path.write_text(HEADER + _good_rows(100))
    good = path.stat().st_size
    os.truncate(path, size)
    return good


def _measured(fn):
    """(exception raised by fn(), seconds, peak bytes allocated by Python)."""
    tracemalloc.start()
    t0 = time.monotonic()
    try:
        with pytest.raises(ValueError) as exc:
            fn()
        return exc.value, time.monotonic() - t0, tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_a_file_larger_than_the_limit_is_refused_before_reading(tmp_path):
    p = tmp_path / 'flood.csv'
    _nul_flood(p)
    err, seconds, peak = _measured(lambda: read_csv(p))
    msg = str(err)
    assert msg.startswith(f'{p}: {5 * GB} bytes') and str(CSV_MAX_BYTES) in msg, msg
    assert '\n' not in msg
    assert seconds < 1.0 and peak < 1 * 2**20


def test_a_nul_flood_within_the_size_limit_is_refused_at_its_first_line(tmp_path,
                                                                      monkeypatch):
    """With the size check out of the way (a limit above 5 GB), the line reader still stops
    at the first NUL byte: it never holds more than a line's worth of the file."""
    monkeypatch.setattr(dataset, 'CSV_MAX_BYTES', 10 * GB)
    p = tmp_path / 'flood.csv'
    _nul_flood(p)
    err, seconds, peak = _measured(lambda: read_csv(p))
    assert str(err) == f'{p}:102: NUL byte at column 1: not a CSV text file'
    assert seconds < 2.0 and peak < 2 * 2**20


def test_a_nul_byte_inside_a_row_is_named(tmp_path):
    p = tmp_path / 'nul.csv'
    p.write_text(HEADER + _good_rows(3) + 'b,0,1,0.004,0.0\x008,0.07,0.0015,0.005\n'
                 + _good_rows(2))
    with pytest.raises(ValueError, match=r'nul\.csv:5: NUL byte at column 16:'):
        read_csv(p)


def test_a_line_longer_than_the_limit_is_refused_naming_it(tmp_path):
    p = tmp_path / 'long.csv'
    p.write_text(HEADER + _good_rows(2) + 'b,0,1,0.003,0.008,0.07,0.0015,0.005'
                 + ' ' * (3 * CSV_MAX_LINE) + '\n')
    err, _, peak = _measured(lambda: read_csv(p))
    assert str(err) == (f'{p}:4: line longer than {CSV_MAX_LINE} characters (the most a '
                        f'CSV line may have)')
    assert peak < 2 * 2**20
    # a line of exactly the limit, with a CRLF line end, is read; one character more is not
    row = (ROW % 0.003).rstrip('\n')
    for extra, ok in [(0, True), (1, False)]:
        pad = ' ' * (CSV_MAX_LINE - len(row) + extra)
        p.write_text(HEADER + _good_rows(2) + row + pad + '\r\n', newline='')
        if ok:
            assert len(read_csv(p)[0]) == 3
        else:
            with pytest.raises(ValueError, match=r'long\.csv:4: line longer'):
                read_csv(p)


def test_a_file_growing_past_the_limit_while_read_is_stopped(tmp_path, monkeypatch):
    """What the size check before reading cannot see (a file that grows, a pipe) the line
    reader counts: past the limit it stops, naming the line."""
    p = tmp_path / 'rows.csv'
    p.write_text(HEADER + _good_rows(200))
    monkeypatch.setattr(dataset, 'CSV_MAX_BYTES', p.stat().st_size)
    assert len(read_csv(p)[0]) == 200                    # exactly at the limit: read
    monkeypatch.setattr(dataset, 'CSV_MAX_BYTES', p.stat().st_size - 1)
    with pytest.raises(ValueError, match=r'rows\.csv: \d+ bytes, larger than'):
        read_csv(p)
    fifo = tmp_path / 'pipe.csv'
    os.mkfifo(fifo)
    monkeypatch.setattr(dataset, 'CSV_MAX_BYTES', 1000)

    def write():  # more than the limit (and less than a pipe buffer: it never blocks)
        with open(fifo, 'w') as f:
            try:
                f.write(HEADER + _good_rows(200))
            except BrokenPipeError:
                pass
    writer = threading.Thread(target=write, daemon=True)
    writer.start()
    with pytest.raises(ValueError, match=r'pipe\.csv:\d+: more than 1000 bytes'):
        read_csv(fifo)
    writer.join(10.0)


def test_not_utf8_and_bad_quoting_are_one_line_value_errors(tmp_path):
    p = tmp_path / 'latin1.csv'
    p.write_bytes((HEADER + 'b\xe9,0,1,0.001,0.008,0.07,0.0015,0.005\n').encode('latin-1'))
    with pytest.raises(ValueError, match=r'latin1\.csv:\d+: not UTF-8 text'):
        read_csv(p)
    p = tmp_path / 'quote.csv'
    # a quoted field over several lines, each within the line limit, all longer than the
    # csv module's field limit
    p.write_text(HEADER + '"b' + ('x' * 60000 + '\n') * 3 + '",0,1,0.001,0.008,0.07,,\n')
    with pytest.raises(ValueError, match=r'quote\.csv:\d+: field larger than field limit'):
        read_csv(p)


def test_waam_train_refuses_the_nul_flood_in_one_line(tmp_path, capsys):
    p = tmp_path / 'flood.csv'
    _nul_flood(p)
    parser = argparse.ArgumentParser(prog='waam')
    add_train_parser(parser.add_subparsers(dest='command', required=True))
    args = parser.parse_args(['train', str(p), '--out', str(tmp_path / 'o'), '--epochs', '2',
                              '--no-progress'])
    t0 = time.monotonic()
    assert args.func(args) == 1
    assert time.monotonic() - t0 < 10.0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f'waam train: error: {p}: ') \
        and 'larger than' in err[0], err

"""Sequences, CSV/npz files, group-wise splits and fingerprints."""

from pathlib import Path
import sys

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hypothesis import given, settings, strategies as st  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from waam_model.core import (compute_normalisation, Dataset, fingerprint,  # noqa: E402
                             load_dataset, make_synthetic, read_csv, save_dataset, Sequence,
                             split_by_group, split_keys, write_csv)

HEADER = 'build,layer,direction,s,v_T,v_W,dh,w\n'


def _same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x.equals(y), (x.key, y.key)


def test_sequence_validation():
    with pytest.raises(ValueError):
        Sequence('b', 0, 1, np.zeros(3), np.zeros((3, 2)), np.zeros((2, 2)))
    with pytest.raises(ValueError):
        Sequence('b', 0, 1, np.zeros(2), [[1.0, np.nan], [1.0, 1.0]], np.zeros((2, 2)))
    q = Sequence('b', '3', 1.0, [0, 1], [[1, 2], [3, 4]], [[np.nan, 1], [2, 3]])
    assert q.key == ('b', 3) and len(q) == 2 and q.u.dtype == float


def test_csv_round_trip(tmp_path):
    seqs = make_synthetic(6, 25, seed=1, nan_frac=0.2, noise=0.01)
    seqs[0].build = 'weird, "name"'
    path = write_csv(tmp_path / 'data.csv', seqs)
    back = read_csv(path)
    _same(seqs, back)
    assert fingerprint(back) == fingerprint(seqs)
    text = path.read_text().splitlines()
    assert text[0] == HEADER.strip()
    assert len(text) == 1 + 6 * 25
    assert any(ln.endswith(',') or ',,' in ln for ln in text[1:])  # empty cell = missing


def test_csv_grouping_preserves_row_order(tmp_path):
    p = tmp_path / 'g.csv'
    p.write_text('# comment line\n'
                 'layer,build,direction,s,v_T,v_W,dh,w\n'  # column order is free
                 '0,A,1,0.001,0.008,0.07,0.0015,0.005\n'
                 '0,B,-1,0.002,0.009,0.07,,0.005\n'
                 '\n'
                 '0,A,1,0.003,0.010,0.07,0.0014,\n'
                 '1,A,-1,0.004,0.011,0.07,0.0013,0.004\n')
    seqs = read_csv(p)
    assert [q.key for q in seqs] == [('A', 0), ('B', 0), ('A', 1)]
    a0 = seqs[0]
    assert np.allclose(a0.s, [0.001, 0.003]) and np.allclose(a0.u[:, 0], [0.008, 0.010])
    assert np.isnan(a0.y[1, 1]) and np.isnan(seqs[1].y[0, 0])
    assert seqs[1].direction == -1


@pytest.mark.parametrize('body, line, what', [
    ('build,layer,direction,s,v_T,v_W,dh\n', 1, 'header'),
    (HEADER + 'A,0,1,0.1,0.008,0.07,0.001,0.005\nA,0,1,0.2,0.008,0.07,0.001\n', 3, 'columns'),
    (HEADER + 'A,0,1,0.1,fast,0.07,0.001,0.005\n', 2, 'v_T'),
    (HEADER + 'A,zero,1,0.1,0.008,0.07,0.001,0.005\n', 2, 'layer'),
    (HEADER + 'A,0,1,,0.008,0.07,0.001,0.005\n', 2, 's is missing'),
    (HEADER + 'A,0,1,0.1,0.008,inf,0.001,0.005\n', 2, 'not finite'),
    (HEADER + 'A,0,1,0.1,0.008,0.07,0.001,0.005\nA,0,-1,0.2,0.008,0.07,0.001,0.005\n', 3,
     'direction'),
    (HEADER + ',0,1,0.1,0.008,0.07,0.001,0.005\n', 2, 'build'),
    ('', 1, 'empty'),
])
def test_malformed_csv(tmp_path, body, line, what):
    p = tmp_path / 'bad.csv'
    p.write_text(body)
    with pytest.raises(ValueError) as exc:
        read_csv(p)
    msg = str(exc.value)
    assert f'bad.csv:{line}:' in msg and what in msg, msg


def test_dataset_save_load(tmp_path):
    ds = Dataset(make_synthetic(10, 20, seed=2, nan_frac=0.1))
    ds.make_split(val_frac=0.3, seed=1, by='build')
    npz = save_dataset(tmp_path / 'ds', ds)
    assert npz.suffix == '.npz' and (tmp_path / 'ds.json').is_file()
    back = load_dataset(tmp_path / 'ds.json')
    _same(ds.sequences, back.sequences)
    assert back.split == ds.split
    _same(back.train_sequences(), ds.train_sequences())
    _same(back.val_sequences(), ds.val_sequences())
    assert back.fingerprint() == ds.fingerprint()
    # tampering with the arrays is detected
    with np.load(npz) as z:
        arr = {k: z[k] for k in z.files}
    arr['y'][0, 0] += 1e-6
    np.savez_compressed(npz, **arr)
    with pytest.raises(ValueError, match='fingerprint'):
        load_dataset(tmp_path / 'ds')
    with pytest.raises(ValueError):
        load_dataset(tmp_path / 'missing')


def test_fingerprint_sensitivity():
    seqs = make_synthetic(3, 10, seed=0, nan_frac=0.1)
    f0 = fingerprint(seqs)
    assert len(f0) == 64 and f0 == fingerprint(make_synthetic(3, 10, seed=0, nan_frac=0.1))
    seqs[1].u[3, 1] += 1e-12
    assert fingerprint(seqs) != f0
    seqs = make_synthetic(3, 10, seed=0, nan_frac=0.1)
    seqs[2].layer += 1
    assert fingerprint(seqs) != f0


@pytest.mark.parametrize('by', ['build', 'layer'])
def test_split_never_mixes_groups(by):
    seqs = make_synthetic(23, 5, seed=0, n_builds=6)
    tr, va = split_by_group(seqs, val_frac=0.2, seed=4, by=by)
    assert len(tr) + len(va) == len(seqs) and va
    group = (lambda q: q.build) if by == 'build' else (lambda q: q.key)
    assert not {group(q) for q in tr} & {group(q) for q in va}
    tr2, va2 = split_by_group(list(reversed(seqs)), val_frac=0.2, seed=4, by=by)
    assert {q.key for q in va2} == {q.key for q in va}  # independent of list order


@settings(max_examples=30, deadline=None)
@given(n_seq=st.integers(2, 30), n_builds=st.integers(2, 8),
       val_frac=st.floats(0.05, 0.9), seed=st.integers(0, 1000),
       by=st.sampled_from(['build', 'layer']))
def test_split_property(n_seq, n_builds, val_frac, seed, by):
    seqs = make_synthetic(n_seq, 3, seed=0, n_builds=n_builds)
    sp = split_keys(seqs, val_frac=val_frac, seed=seed, by=by)
    tr = {tuple(k) for k in sp['train']}
    va = {tuple(k) for k in sp['val']}
    assert tr | va == {q.key for q in seqs} and not tr & va
    assert va and tr
    if by == 'build':
        assert not {b for b, _ in tr} & {b for b, _ in va}


def test_split_needs_two_groups():
    seqs = make_synthetic(4, 3, n_builds=1)
    with pytest.raises(ValueError):
        split_by_group(seqs, by='build')
    tr, va = split_by_group(seqs, val_frac=0.0)
    assert len(tr) == 4 and va == []


def test_normalisation():
    seqs = make_synthetic(5, 40, seed=0, nan_frac=0.3)
    n = compute_normalisation(seqs)
    y = np.concatenate([q.y for q in seqs])
    assert np.allclose(n['y_mean'], np.nanmean(y, axis=0))
    assert all(v > 0 for v in n['u_std'] + n['y_std'])

"""Model files: round trip, and refusal of missing, corrupt, mismatched and malicious files."""

import hashlib
import json
from pathlib import Path
import pickle
import sys

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

from waam_model.core import (fingerprint, load_model, make_model, make_synthetic,  # noqa: E402
                             model_paths, ModelFileError, save_model, STRUCTURES)
from waam_model.core.fastpath import random_inputs  # noqa: E402

torch.set_num_threads(1)

NORM = {'u_mean': [0.008, 0.07], 'u_std': [0.002, 0.015],
        'y_mean': [0.0015, 0.005], 'y_std': [0.0004, 0.001]}


def _resign(stem: Path):
    """Update the metadata hash to the current .pt bytes (an attacker rewriting both files)."""
    pt, js = model_paths(stem)
    meta = json.loads(js.read_text())
    meta['weights_sha256'] = hashlib.sha256(pt.read_bytes()).hexdigest()
    js.write_text(json.dumps(meta))


@pytest.mark.parametrize('structure', STRUCTURES)
def test_round_trip_identical_predictions(tmp_path, structure):
    m = make_model(structure, 5, NORM, seed=2, narx_hidden=7)
    data = make_synthetic(3, 10)
    meta_in = {'version': 3, 'parent_version': 2, 'data_fingerprint': fingerprint(data),
               'metrics': {'mse_norm': np.float32(0.5), 'mae_dh': float('nan')},
               'note': 'hello'}
    pt = save_model(m, tmp_path / 'models' / 'm1', meta_in)
    assert pt == tmp_path / 'models' / 'm1.pt' and pt.with_suffix('.json').is_file()
    for arg in (pt, pt.with_suffix('.json'), tmp_path / 'models' / 'm1'):
        m2, meta = load_model(arg)
        u = torch.as_tensor(random_inputs(m, 40, 0), dtype=torch.float32)
        with torch.no_grad():
            assert torch.equal(m(u), m2(u))
    assert meta['structure'] == structure and meta['size'] == 5 and meta['narx_hidden'] == 7
    assert meta['version'] == 3 and meta['parent_version'] == 2 and meta['note'] == 'hello'
    assert meta['data_fingerprint'] == fingerprint(data)
    assert meta['metrics']['mse_norm'] == 0.5 and meta['metrics']['mae_dh'] is None
    assert meta['normalisation'] == m.normalisation()
    assert meta['weights_sha256'] == hashlib.sha256(pt.read_bytes()).hexdigest()
    assert meta['format_version'] == 1 and 'T' in meta['created']


def test_defaults_and_bad_metadata(tmp_path):
    m = make_model('rnn', 3, NORM)
    _, meta = load_model(save_model(m, tmp_path / 'a', {}))
    assert meta['version'] == 1 and meta['parent_version'] is None
    with pytest.raises(ValueError):
        save_model(m, tmp_path / 'b', {'version': '2'})


def test_missing_files(tmp_path):
    with pytest.raises(ModelFileError, match='does not exist'):
        load_model(tmp_path / 'nothing')
    pt = save_model(make_model('rnn', 3, NORM), tmp_path / 'm', {})
    pt.unlink()
    with pytest.raises(ModelFileError, match='do not exist'):
        load_model(tmp_path / 'm')


def test_corrupt_files(tmp_path):
    stem = tmp_path / 'm'
    pt = save_model(make_model('gru', 4, NORM), stem, {})
    data = bytearray(pt.read_bytes())
    data[len(data) // 2] ^= 0xFF
    pt.write_bytes(bytes(data))
    with pytest.raises(ModelFileError, match='SHA-256'):
        load_model(stem)
    pt.write_bytes(b'not a torch file at all')
    _resign(stem)
    with pytest.raises(ModelFileError, match='refused'):
        load_model(stem)
    model_paths(stem)[1].write_text('{broken json')
    with pytest.raises(ModelFileError, match='unreadable'):
        load_model(stem)


def test_mismatched_files(tmp_path):
    stem = tmp_path / 'm'
    save_model(make_model('rnn', 8, NORM), stem, {})
    pt, js = model_paths(stem)
    meta = json.loads(js.read_text())
    for change, what in (({'size': 16}, 'declared size'), ({'structure': 'gru'}, 'shapes'),
                         ({'structure': 'narx'}, 'keys'), ({'structure': 'tcn'}, 'structure'),
                         ({'format_version': 99}, 'format_version')):
        js.write_text(json.dumps({**meta, **change}))
        with pytest.raises(ModelFileError, match=what):
            load_model(stem)
    bad_norm = json.loads(json.dumps(meta))
    bad_norm['normalisation']['y_std'] = [1.0, 1.0]
    js.write_text(json.dumps(bad_norm))
    with pytest.raises(ModelFileError, match='normalisation'):
        load_model(stem)
    # a foreign state_dict (extra key) with a valid hash
    js.write_text(json.dumps(meta))
    state = torch.load(pt, weights_only=True)
    state['extra.weight'] = torch.zeros(2)
    torch.save(state, pt)
    _resign(stem)
    with pytest.raises(ModelFileError, match='unexpected'):
        load_model(stem)


class _Evil:
    def __init__(self, target):
        self.target = str(target)

    def __reduce__(self):
        return (exec, (f'open({self.target!r}, "w").write("pwned")',))


@pytest.mark.parametrize('container', ['raw_pickle', 'torch_zip'])
def test_malicious_pickle_is_refused(tmp_path, container):
    stem = tmp_path / 'm'
    save_model(make_model('rnn', 3, NORM), stem, {})
    pt, _ = model_paths(stem)
    target = tmp_path / 'pwned.txt'
    if container == 'raw_pickle':
        pt.write_bytes(pickle.dumps({'rnn.weight_ih_l0': _Evil(target)}, protocol=2))
    else:
        torch.save({'rnn.weight_ih_l0': _Evil(target)}, pt)
    _resign(stem)  # the hash alone cannot protect us: both files rewritten
    with pytest.raises(ModelFileError, match='refused'):
        load_model(stem)
    assert not target.exists()
    if container == 'raw_pickle':
        # the payload is live: an unrestricted unpickler would have written the file
        pickle.loads(pt.read_bytes())
        assert target.read_text() == 'pwned'


def test_archive_that_would_inflate_too_far_is_refused_before_loading(tmp_path):
    import hashlib
    import zipfile
    stem = tmp_path / 'bomb'
    save_model(make_model('rnn', 4, NORM), stem, {})
    pt, js = model_paths(stem)
    with zipfile.ZipFile(pt, 'w', zipfile.ZIP_DEFLATED) as z:
        z.writestr('bomb/data/0', b'\0' * (70 * 1024 * 1024))   # 70 MiB of zeros, ~70 KB
    assert pt.stat().st_size < 1024 * 1024
    meta = json.loads(js.read_text())
    meta['weights_sha256'] = hashlib.sha256(pt.read_bytes()).hexdigest()
    js.write_text(json.dumps(meta))
    with pytest.raises(ModelFileError, match='inflate'):
        load_model(stem)


def test_declared_size_beyond_the_limit_is_refused_before_building(tmp_path):
    stem = tmp_path / 'big'
    save_model(make_model('rnn', 4, NORM), stem, {})
    _, js = model_paths(stem)
    meta = json.loads(js.read_text())
    js.write_text(json.dumps({**meta, 'size': 30000}))
    with pytest.raises(ModelFileError, match='size = 30000'):
        load_model(stem)


def test_oversized_metadata_is_refused_before_it_is_read(tmp_path):
    """A metadata file beyond the cap (a sparse 1 GB file here) is refused at its size."""
    import os
    import tracemalloc
    from waam_model.core.io import METADATA_MAX_BYTES
    pt = save_model(make_model('rnn', 3, NORM), tmp_path / 'm', {})
    js = pt.with_suffix('.json')
    os.truncate(js, 2**30)
    tracemalloc.start()
    try:
        with pytest.raises(ModelFileError, match='larger than %d bytes' % METADATA_MAX_BYTES):
            load_model(pt)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 2 * METADATA_MAX_BYTES + 2**20

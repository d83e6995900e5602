"""Static log-log baseline: exact recovery, inversion, Jacobian and files."""

import json
from pathlib import Path
import sys

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from waam_model.core import fit_sequences, LogLogModel, make_synthetic  # noqa: E402

ALPHA = np.array([-0.62, 0.48, -3.9])
BETA = np.array([-0.31, 0.42, -4.1])


def _data(n=200, seed=0):
    rng = np.random.default_rng(seed)
    u = np.column_stack([rng.uniform(4e-3, 12e-3, n), rng.uniform(0.04, 0.10, n)])
    return u, LogLogModel(ALPHA, BETA).predict(u)


def test_fit_recovers_coefficients_exactly():
    u, y = _data()
    m = LogLogModel().fit(u, y)
    assert np.allclose(m.alpha, ALPHA, rtol=0, atol=1e-10)
    assert np.allclose(m.beta, BETA, rtol=0, atol=1e-10)
    assert np.all(m.rms_log < 1e-12) and list(m.n_fit) == [200, 200]


def test_fit_ignores_nan_and_nonpositive():
    u, y = _data()
    y[:10, 0] = np.nan
    y[10:20, 1] = -1.0
    y[20:25, 0] = 0.0
    u[30, 0] = 0.0
    m = LogLogModel().fit(u, y)
    assert np.allclose(m.alpha, ALPHA, atol=1e-10) and np.allclose(m.beta, BETA, atol=1e-10)
    assert list(m.n_fit) == [200 - 16, 200 - 11]


def test_invert_predict_identity():
    u, _ = _data(50, 1)
    m = LogLogModel(ALPHA, BETA)
    assert np.allclose(m.invert(m.predict(u)), u, rtol=1e-12, atol=0)
    assert np.allclose(m.invert(m.predict(u[0])), u[0], rtol=1e-12, atol=0)
    with pytest.raises(ValueError):
        m.invert([0.0, 0.005])
    with pytest.raises(ValueError):
        LogLogModel([1, 1, 0], [2, 2, 0]).invert([0.001, 0.005])


def test_jacobian_vs_finite_differences():
    m = LogLogModel(ALPHA, BETA)
    u0 = np.array([0.008, 0.07])
    jac = m.jacobian(u0)
    jfd = np.zeros((2, 2))
    for j in range(2):
        e = np.zeros(2)
        e[j] = 1e-7 * u0[j]
        jfd[:, j] = (m.predict(u0 + e) - m.predict(u0 - e)) / (2 * e[j])
    assert np.allclose(jac, jfd, rtol=1e-6)


def test_fit_errors():
    u, y = _data(2)
    with pytest.raises(ValueError, match='usable'):
        LogLogModel().fit(u, y)
    u, y = _data(20)
    u[:, 1] = 10.0 * u[:, 0]  # v_W moves with v_T -> rank deficient
    with pytest.raises(ValueError, match='rank'):
        LogLogModel().fit(u, y)


def test_constant_input_is_dropped_and_missing_output_not_fitted():
    u, y = _data(40)
    u[:, 1] = 0.07  # v_W never varies: no exponent for it
    y[:, 1] = np.nan  # no width measured
    m = LogLogModel().fit(u, y)
    assert m.identified == [True, False]
    assert m.alpha[1] == 0.0 and np.isfinite(m.alpha[0]) and np.all(np.isnan(m.beta))
    assert m.outputs == ['dh']
    pred = m.predict(u)
    assert np.all(np.isfinite(pred[:, 0])) and np.all(np.isnan(pred[:, 1]))
    assert 0.0 < m.rms_log[0] < 0.5 and np.isnan(m.rms_log[1])
    back = LogLogModel.from_dict(json.loads(json.dumps(m.to_dict())))
    assert back.identified == [True, False] and np.all(np.isnan(back.beta))


def test_save_load(tmp_path):
    u, y = _data()
    m = LogLogModel().fit(u, y)
    path = m.save(tmp_path / 'loglog.json')
    d = json.loads(path.read_text())
    assert d['units'] == 'SI' and len(d['alpha']) == 3
    back = LogLogModel.load(path)
    assert np.array_equal(back.alpha, m.alpha) and np.array_equal(back.beta, m.beta)
    assert np.array_equal(back.predict(u), m.predict(u))
    d['units'] = 'mm'
    (tmp_path / 'mm.json').write_text(json.dumps(d))
    with pytest.raises(ValueError, match='SI'):
        LogLogModel.load(tmp_path / 'mm.json')
    (tmp_path / 'bad.json').write_text('{not json')
    with pytest.raises(ValueError):
        LogLogModel.load(tmp_path / 'bad.json')


def test_fit_sequences_on_synthetic_steady_state():
    # the synthetic plant's steady state is an exact power law; with a = 0 it is static
    seqs = make_synthetic(5, 40, seed=0, a=0.0)
    m = fit_sequences(seqs)
    assert np.allclose(m.alpha[:2], [-0.6, 0.5], atol=1e-9)
    assert np.allclose(m.beta[:2], [-0.3, 0.4], atol=1e-9)

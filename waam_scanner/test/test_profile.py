"""Tests of the synthetic line-scanner profile and the geometry extractor."""

import dataclasses
import math
import os
import sys
import time

_PKG_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if _PKG_ROOT not in sys.path:
    sys.path.insert(0, _PKG_ROOT)
if getattr(sys.modules.get('waam_scanner'), '__file__', 0) is None:
    del sys.modules['waam_scanner']  # namespace package shadowing the real one

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from waam_scanner.core import extract_geometry  # noqa: E402
from waam_scanner.core import Geometry  # noqa: E402
from waam_scanner.core import INVALID_REASONS  # noqa: E402
from waam_scanner.core import lateral_grid  # noqa: E402
from waam_scanner.core import render_profile  # noqa: E402
from waam_scanner.core import ScannerParams  # noqa: E402
from waam_scanner.core import window_geometry  # noqa: E402
from waam_scanner.core import WindowMeasurement  # noqa: E402

MM = 1e-3
CLEAN = ScannerParams(point_noise_std=0.0, dropout_prob=0.0, outlier_prob=0.0)
DEFAULT = ScannerParams()


def _report(capsys, text):
    with capsys.disabled():
        print('\n' + text)


def _assert_invalid(g, reason):
    assert not g.valid
    assert g.reason == reason
    assert g.reason in INVALID_REASONS
    assert math.isnan(g.top_height) and math.isnan(g.width) and math.isnan(g.center)


def _assert_valid(g):
    assert g.valid, g.reason
    assert g.reason == 'ok'
    assert math.isfinite(g.top_height) and math.isfinite(g.center)
    assert math.isfinite(g.width) and g.width > 0.0


def _accuracy_grid():
    """(top, width, prev, offset): heights 1-60 mm, widths 3-8 mm, offsets +-3 mm."""
    cases = []
    for top in np.linspace(1.0, 60.0, 12) * MM:
        prev = max(0.0, top - 1.8 * MM)
        for width in np.linspace(3.0, 8.0, 6) * MM:
            for offset in np.linspace(-3.0, 3.0, 7) * MM:
                cases.append((top, width, prev, offset))
    return cases


# ---------------------------------------------------------------------------
# render_profile
# ---------------------------------------------------------------------------

def test_render_shape_and_grid():
    rng = np.random.default_rng(0)
    y, z = render_profile(10 * MM, 5 * MM, 8 * MM, DEFAULT, rng)
    assert y.dtype == np.float64 and z.dtype == np.float64
    assert y.shape == z.shape == (DEFAULT.n_points,)
    assert np.all(np.diff(y) > 0)
    assert y[0] == pytest.approx(-DEFAULT.half_span)
    assert y[-1] == pytest.approx(DEFAULT.half_span)
    # The grid is shared and read-only, the returned y is a private copy.
    assert not lateral_grid(DEFAULT).flags.writeable
    y[0] = 1.0
    assert lateral_grid(DEFAULT)[0] == pytest.approx(-DEFAULT.half_span)


def test_render_clean_shape():
    top, width, prev, off = 20 * MM, 5 * MM, 18 * MM, 1 * MM
    y, z = render_profile(top, width, prev, CLEAN, np.random.default_rng(0), off)
    outside = np.abs(y - off) > width / 2 + CLEAN.pitch
    inside = np.abs(y - off) < width / 2 - CLEAN.pitch
    assert np.all(z[outside] == CLEAN.substrate_z)
    # Flanks at prev + 0.5 * dh, crown at top.
    assert np.all(z[inside] >= prev + 0.5 * (top - prev) - 1e-12)
    assert np.max(z) <= top + 1e-12
    assert np.max(z) == pytest.approx(top, abs=0.01 * MM)
    # Steep edges: at most one (mixed) sample between wall and substrate per edge.
    between = (z > CLEAN.substrate_z + 1e-9) & (z < prev)
    assert np.count_nonzero(between) <= 2


def test_render_first_layer_and_flat():
    rng = np.random.default_rng(1)
    y, z = render_profile(1.5 * MM, 4 * MM, 0.0, CLEAN, rng)
    assert np.max(z) == pytest.approx(1.5 * MM, abs=0.01 * MM)
    for width in (0.0, -1.0):
        _, z = render_profile(5 * MM, width, 3 * MM, CLEAN, rng)
        assert np.all(z == CLEAN.substrate_z)
    # A tall cap is limited to a semicircle (max_cap_aspect = 1).
    point = dataclasses.replace(CLEAN, edge_mixing=False)
    _, z = render_profile(20 * MM, 4 * MM, 0.0, point, rng)
    assert np.min(z[z > 1 * MM]) >= 20 * MM - 2 * MM - 1e-12


def test_params_validation():
    assert DEFAULT.pitch == pytest.approx(0.024 / 159)
    for kwargs in ({'n_points': 0}, {'n_points': 2.5}, {'half_span': 0.0},
                   {'half_span': float('nan')}, {'point_noise_std': -1.0},
                   {'dropout_prob': 1.5}, {'outlier_prob': -0.1}):
        with pytest.raises(ValueError):
            ScannerParams(**kwargs)


def test_render_noise_statistics():
    params = ScannerParams(n_points=4000, dropout_prob=0.05, outlier_prob=0.0)
    y, z = render_profile(5 * MM, 0.0, 0.0, params, np.random.default_rng(2))
    nan_frac = np.mean(np.isnan(z))
    assert 0.03 < nan_frac < 0.07
    assert np.nanstd(z) == pytest.approx(params.point_noise_std, rel=0.1)


def test_render_speed(capsys):
    rng = np.random.default_rng(3)
    n = 2000
    best = math.inf
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(n):
            render_profile(20 * MM, 5 * MM, 18.2 * MM, DEFAULT, rng, 0.5 * MM)
        best = min(best, (time.perf_counter() - t0) / n)
    _report(capsys, 'render_profile: %.1f us per %d-point profile (best of 3 x %d)'
            % (best * 1e6, DEFAULT.n_points, n))
    assert best < 1e-3


# ---------------------------------------------------------------------------
# extract_geometry: accuracy
# ---------------------------------------------------------------------------

@pytest.mark.parametrize('top,width,prev,off', [
    (1.0 * MM, 3.0 * MM, 0.0, 0.0),
    (2.0 * MM, 5.2 * MM, 0.0, -2.0 * MM),
    (12.3 * MM, 4.4 * MM, 10.4 * MM, 0.77 * MM),
    (60.0 * MM, 8.0 * MM, 58.0 * MM, 3.0 * MM),
])
def test_extract_clean(top, width, prev, off):
    y, z = render_profile(top, width, prev, CLEAN, np.random.default_rng(0), off)
    g = extract_geometry(y, z, CLEAN)
    _assert_valid(g)
    assert g.top_height == pytest.approx(top, abs=0.005 * MM)
    assert g.width == pytest.approx(width, abs=0.04 * MM)
    assert g.center == pytest.approx(off, abs=0.02 * MM)
    assert g.n_points == CLEAN.n_points


def _grid_errors(params, repeats, seed):
    rng = np.random.default_rng(seed)
    eh, ew, ec = [], [], []
    n_invalid = 0
    for top, width, prev, off in _accuracy_grid():
        for _ in range(repeats):
            y, z = render_profile(top, width, prev, params, rng, off)
            g = extract_geometry(y, z, params)
            if not g.valid:
                n_invalid += 1
                continue
            eh.append(g.top_height - top)
            ew.append(g.width - width)
            ec.append(g.center - off)
    return np.abs(eh), np.abs(ew), np.abs(ec), n_invalid


def _fmt(name, e):
    return '%s |err| mean %.4f  p95 %.4f  p99 %.4f  max %.4f mm' % (
        name, e.mean() / MM, np.percentile(e, 95) / MM, np.percentile(e, 99) / MM,
        e.max() / MM)


def test_extract_accuracy_grid_default_noise(capsys):
    eh, ew, ec, n_invalid = _grid_errors(DEFAULT, repeats=4, seed=10)
    total = eh.size + n_invalid
    _report(capsys, 'accuracy, default noise, %d profiles (%d invalid):\n  %s\n  %s\n  %s'
            % (total, n_invalid, _fmt('top  ', eh), _fmt('width', ew), _fmt('centr', ec)))
    assert n_invalid <= 0.01 * total
    assert eh.max() < 0.05 * MM
    # Per profile the width is within 0.1 mm except where a dropout or spike
    # removes the mixed pixel of an edge (then up to ~half a pitch per edge).
    assert np.percentile(ew, 99) < 0.1 * MM
    assert ew.max() < 0.2 * MM
    assert np.percentile(ec, 99) < 0.05 * MM


def test_extract_accuracy_grid_clean(capsys):
    eh, ew, ec, n_invalid = _grid_errors(CLEAN, repeats=1, seed=11)
    _report(capsys, 'accuracy, noise-free, %d profiles:\n  %s\n  %s'
            % (eh.size, _fmt('top  ', eh), _fmt('width', ew)))
    assert n_invalid == 0
    assert eh.max() < 0.005 * MM
    assert ew.max() < 0.05 * MM


def test_extract_accuracy_point_sampling(capsys):
    """Without mixed pixels an edge is only known to within one pitch."""
    params = dataclasses.replace(DEFAULT, edge_mixing=False)
    eh, ew, ec, n_invalid = _grid_errors(params, repeats=1, seed=12)
    _report(capsys, 'accuracy, point sampling (edge_mixing=False), %d profiles:\n  %s\n  %s'
            % (eh.size, _fmt('top  ', eh), _fmt('width', ew)))
    assert eh.max() < 0.05 * MM
    assert np.percentile(ew, 99) < 1.1 * params.pitch
    assert ew.max() < 2.0 * params.pitch


def test_window_median_accuracy(capsys):
    """25 profiles of one control period: the window median meets the target."""
    rng = np.random.default_rng(13)
    errs_h, errs_w = [], []
    for top, width, prev, off in _accuracy_grid()[::5]:
        geoms = [extract_geometry(*render_profile(top, width, prev, DEFAULT, rng, off),
                                  DEFAULT) for _ in range(25)]
        m = window_geometry(geoms, np.linspace(0.0, 0.01, 25))
        assert m.valid
        errs_h.append(abs(m.top_height - top))
        errs_w.append(abs(m.width - width))
    _report(capsys, 'window median of 25: max |err| top %.4f mm, width %.4f mm'
            % (max(errs_h) / MM, max(errs_w) / MM))
    assert max(errs_h) < 0.02 * MM
    assert max(errs_w) < 0.05 * MM


def test_extract_heavy_outliers_and_dropouts():
    params = ScannerParams(dropout_prob=0.1, outlier_prob=0.03)
    rng = np.random.default_rng(14)
    geoms = [extract_geometry(*render_profile(30 * MM, 5 * MM, 28 * MM, params, rng),
                              params) for _ in range(200)]
    valid = [g for g in geoms if g.valid]
    assert len(valid) > 150
    m = window_geometry(geoms, np.zeros(len(geoms)))
    assert m.top_height == pytest.approx(30 * MM, abs=0.03 * MM)
    assert m.width == pytest.approx(5 * MM, abs=0.05 * MM)
    for g in valid:
        assert abs(g.top_height - 30 * MM) < 0.2 * MM
        assert abs(g.width - 5 * MM) < 0.5 * MM


def test_extract_spike_next_to_edge():
    y, z = render_profile(20 * MM, 5 * MM, 18 * MM, CLEAN, np.random.default_rng(0))
    ref = extract_geometry(y, z, CLEAN)
    inner = int(np.searchsorted(y, -2.5 * MM)) + 2  # two samples inside the left edge
    for delta in (-5 * MM, 3 * MM):
        zs = z.copy()
        zs[inner] += delta
        zs[inner + 40] -= delta  # and one on the crown
        g = extract_geometry(y, zs, CLEAN)
        _assert_valid(g)
        assert g.width == pytest.approx(ref.width, abs=0.02 * MM)
        assert g.top_height == pytest.approx(ref.top_height, abs=0.01 * MM)


def test_extract_without_params():
    rng = np.random.default_rng(15)
    y, z = render_profile(15 * MM, 6 * MM, 13 * MM, DEFAULT, rng, -1 * MM)
    g = extract_geometry(y, z)
    _assert_valid(g)
    assert g.top_height == pytest.approx(15 * MM, abs=0.05 * MM)
    assert g.width == pytest.approx(6 * MM, abs=0.2 * MM)


def test_extract_other_substrate_and_resolution():
    params = ScannerParams(n_points=640, half_span=0.02, substrate_z=-0.1)
    rng = np.random.default_rng(16)
    y, z = render_profile(-0.05, 5.2 * MM, -0.052, params, rng, 4 * MM)
    g = extract_geometry(y, z, params)
    _assert_valid(g)
    assert g.top_height == pytest.approx(-0.05, abs=0.05 * MM)
    assert g.width == pytest.approx(5.2 * MM, abs=0.1 * MM)
    assert g.center == pytest.approx(4 * MM, abs=0.05 * MM)


# ---------------------------------------------------------------------------
# extract_geometry: input handling and invalid profiles
# ---------------------------------------------------------------------------

def _good_profile(seed=0):
    return render_profile(20 * MM, 5 * MM, 18 * MM, DEFAULT, np.random.default_rng(seed))


def test_unsorted_profiles_are_sorted():
    y, z = _good_profile()
    ref = extract_geometry(y, z, DEFAULT)
    _assert_valid(ref)
    perm = np.random.default_rng(1).permutation(y.size)
    for yy, zz in ((y[perm], z[perm]), (y[::-1], z[::-1])):
        g = extract_geometry(yy, zz, DEFAULT)
        assert g == ref


def test_nan_and_inf_samples_are_dropouts():
    y, z = render_profile(20 * MM, 5 * MM, 18 * MM, CLEAN, np.random.default_rng(0))
    zz = z.copy()
    yy = y.copy()
    zz[[3, 50, 90]] = [np.inf, -np.inf, np.nan]
    yy[[10, 120]] = [np.nan, np.inf]
    g = extract_geometry(yy, zz, CLEAN)
    _assert_valid(g)
    assert g.n_points == y.size - 5
    assert g.top_height == pytest.approx(20 * MM, abs=0.01 * MM)
    assert g.width == pytest.approx(5 * MM, abs=0.05 * MM)


def test_lists_are_accepted():
    y, z = _good_profile()
    assert extract_geometry(list(y), list(z), DEFAULT) == extract_geometry(y, z, DEFAULT)


def test_invalid_empty_and_nan():
    _assert_invalid(extract_geometry([], []), 'empty')
    _assert_invalid(extract_geometry(np.zeros(0), np.zeros(0)), 'empty')
    y = lateral_grid(DEFAULT)
    _assert_invalid(extract_geometry(y, np.full(y.size, np.nan)), 'all_nan')
    _assert_invalid(extract_geometry(y, np.full(y.size, np.inf)), 'all_nan')
    _assert_invalid(extract_geometry(np.full(y.size, np.nan), y), 'all_nan')


def test_invalid_lengths_and_shapes():
    y, z = _good_profile()
    _assert_invalid(extract_geometry(y, z[:-1]), 'length_mismatch')
    _assert_invalid(extract_geometry(y[:5], z[:5]), 'too_few_points')
    zz = z.copy()
    zz[10:] = np.nan
    _assert_invalid(extract_geometry(y, zz), 'too_few_points')
    _assert_invalid(extract_geometry(y.reshape(2, -1), z.reshape(2, -1)), 'bad_input')
    _assert_invalid(extract_geometry(1.0, 2.0), 'bad_input')
    _assert_invalid(extract_geometry(['a', 'b'], [1, 2]), 'bad_input')
    _assert_invalid(extract_geometry([10 ** 400] * 30, [1.0] * 30), 'bad_input')
    _assert_invalid(extract_geometry([None] * 30, [1.0] * 30), 'all_nan')  # None is NaN


def test_invalid_oversized():
    y = np.linspace(-0.012, 0.012, 4097)
    z = np.where(np.abs(y) < 2.5 * MM, 20 * MM, 0.0)
    _assert_invalid(extract_geometry(y, z), 'oversized')
    g = extract_geometry(y[:4096], z[:4096])
    _assert_valid(g)
    _assert_invalid(extract_geometry(y[:4096], z[:4096], max_points=1000), 'oversized')


def test_invalid_flat_profiles():
    rng = np.random.default_rng(4)
    for top in (0.0, 0.05 * MM):
        y, z = render_profile(top, 5 * MM, 0.0, DEFAULT, rng)
        _assert_invalid(extract_geometry(y, z, DEFAULT), 'no_wall')
    y, z = render_profile(5 * MM, 0.0, 3 * MM, DEFAULT, rng)
    _assert_invalid(extract_geometry(y, z, DEFAULT), 'no_wall')
    y = lateral_grid(DEFAULT)
    _assert_invalid(extract_geometry(y, np.full(y.size, 0.02)), 'no_wall')
    _assert_invalid(extract_geometry(np.zeros(200), np.zeros(200)), 'no_wall')


def test_invalid_one_sided_and_no_edges():
    rng = np.random.default_rng(5)
    for off in (-11.0 * MM, 10.5 * MM, 14.0 * MM):
        y, z = render_profile(20 * MM, 5 * MM, 18 * MM, DEFAULT, rng, off)
        g = extract_geometry(y, z, DEFAULT)
        assert g.reason in ('one_sided', 'no_wall'), g
        _assert_invalid(g, g.reason)
    y, z = render_profile(20 * MM, 5 * MM, 18 * MM, DEFAULT, rng, 10.5 * MM)
    _assert_invalid(extract_geometry(y, z, DEFAULT), 'one_sided')
    y, z = render_profile(20 * MM, 30 * MM, 18 * MM, DEFAULT, rng)
    _assert_invalid(extract_geometry(y, z, DEFAULT), 'no_edges')
    # The far side dropped out (occluded): only one edge visible.
    y, z = _good_profile()
    z[y > 2.6 * MM] = np.nan
    _assert_invalid(extract_geometry(y, z, DEFAULT), 'one_sided')


def test_invalid_edge_gap_and_out_of_range():
    y, z = render_profile(20 * MM, 5 * MM, 18 * MM, CLEAN, np.random.default_rng(0))
    zz = z.copy()
    zz[np.abs(y - 2.5 * MM) < 0.5 * MM] = np.nan
    _assert_invalid(extract_geometry(y, zz, CLEAN), 'edge_gap')
    y, z = render_profile(1.5, 5 * MM, 1.498, CLEAN, np.random.default_rng(0))
    _assert_invalid(extract_geometry(y, z, CLEAN), 'out_of_range')
    _assert_valid(extract_geometry(y, z, CLEAN, max_abs_top=2.0))
    # Coordinates beyond max_abs_coord are discarded like dropouts.
    _assert_invalid(extract_geometry(y, z * 10.0, CLEAN), 'no_wall')


def test_invalid_geometry_is_nan_and_frozen():
    g = Geometry.invalid('empty')
    _assert_invalid(g, 'empty')
    with pytest.raises(dataclasses.FrozenInstanceError):
        g.width = 1.0
    assert 'ok' not in INVALID_REASONS


def test_extract_speed(capsys):
    rng = np.random.default_rng(6)
    profiles = [render_profile(20 * MM, 5 * MM, 18.2 * MM, DEFAULT, rng, 0.5 * MM)
                for _ in range(200)]
    best = math.inf
    for _ in range(5):
        t0 = time.perf_counter()
        for y, z in profiles:
            extract_geometry(y, z, DEFAULT)
        best = min(best, (time.perf_counter() - t0) / len(profiles))
    _report(capsys, 'extract_geometry: %.1f us per %d-point profile (best of 5 x 200)'
            % (best * 1e6, DEFAULT.n_points))
    assert best < 2e-3


# ---------------------------------------------------------------------------
# window_geometry
# ---------------------------------------------------------------------------

def _geom(top, width, valid=True):
    if not valid:
        return Geometry.invalid('no_wall', 10)
    return Geometry(True, top, width, 0.0, 160, 'ok')


def test_window_median_and_outliers():
    geoms = [_geom(10 * MM + 0.01 * MM * i, 5 * MM) for i in range(9)]
    geoms += [_geom(30 * MM, 1 * MM), _geom(0.0, 20 * MM)]  # wild but 'valid'
    geoms += [_geom(0, 0, valid=False)] * 5
    s = np.arange(len(geoms)) * 1e-4
    m = window_geometry(geoms, s)
    assert isinstance(m, WindowMeasurement)
    valid, top, width, s_med = m
    assert valid
    assert top == pytest.approx(10.04 * MM)
    assert width == pytest.approx(5 * MM)
    assert s_med == pytest.approx(np.median(s[:11]))


def test_window_invalid_when_too_few():
    geoms = [_geom(10 * MM, 5 * MM)] * 4 + [_geom(0, 0, valid=False)] * 20
    m = window_geometry(geoms, np.zeros(len(geoms)))
    assert not m.valid
    assert math.isnan(m.top_height) and math.isnan(m.width) and math.isnan(m.s)
    assert window_geometry(geoms, np.zeros(len(geoms)), min_valid=4).valid
    assert not window_geometry([], []).valid
    assert window_geometry([_geom(1 * MM, 2 * MM)], [0.5], min_valid=0).valid


def test_window_ignores_nonfinite_positions_and_checks_lengths():
    geoms = [_geom(10 * MM, 5 * MM)] * 6
    s = [0.0, 1.0, 2.0, 3.0, np.nan, np.inf]
    assert not window_geometry(geoms, s).valid
    m = window_geometry(geoms, s, min_valid=4)
    assert m.valid and m.s == pytest.approx(1.5)
    with pytest.raises(ValueError):
        window_geometry(geoms, s[:-1])

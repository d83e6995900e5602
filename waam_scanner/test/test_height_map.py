"""Tests of the layer height map (previous-layer reference for dh)."""

import math
import os
import sys

_PKG_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if _PKG_ROOT not in sys.path:
    sys.path.insert(0, _PKG_ROOT)
if getattr(sys.modules.get('waam_scanner'), '__file__', 0) is None:
    del sys.modules['waam_scanner']  # namespace package shadowing the real one

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from waam_scanner.core import extract_geometry  # noqa: E402
from waam_scanner.core import LayerHeightMap  # noqa: E402
from waam_scanner.core import render_profile  # noqa: E402
from waam_scanner.core import ScannerParams  # noqa: E402
from waam_scanner.core import window_geometry  # noqa: E402

MM = 1e-3
LENGTH = 0.11  # m, wall length of the paper's test wall


def _layer_height(layer, s):
    """A wavy, layer dependent wall top (m) at path position s (m)."""
    return 2.0 * MM * layer + 0.2 * MM * np.sin(2 * np.pi * s / 0.04 + layer)


def _fill(hmap, layer, forward, n=800):
    s = np.linspace(0.0, LENGTH, n)
    if not forward:
        s = s[::-1]
    for si in s:
        assert hmap.add(si, _layer_height(layer, si))


def test_layer0_reference_is_substrate():
    hmap = LayerHeightMap(substrate_z=-0.002)
    assert hmap.layer == 0
    assert hmap.previous(0.05) == -0.002
    assert hmap.previous(-10.0) == -0.002
    assert math.isnan(hmap.previous(float('nan')))
    hmap.start_layer(0)
    assert hmap.previous(0.01) == -0.002
    assert hmap.dh(0.01, 0.0) == pytest.approx(0.002)
    s, h = hmap.previous_arrays()
    assert s.size == 0 and h.size == 0


def test_previous_is_last_layer_and_interpolates():
    hmap = LayerHeightMap(bin_width=0.5 * MM, extrapolate=1 * MM)
    _fill(hmap, 0, forward=True)
    hmap.start_layer(1)
    assert hmap.layer == 1
    s_query = np.linspace(0.0, LENGTH, 333)
    got = hmap.previous(s_query)
    assert got.shape == s_query.shape
    # Inside the measured range: interpolation; in the last half bin at the
    # ends the end value is held (error up to slope * half a bin).
    ps, _ = hmap.previous_arrays()
    inside = (s_query >= ps[0]) & (s_query <= ps[-1])
    assert np.count_nonzero(~inside) <= 2
    np.testing.assert_allclose(got[inside], _layer_height(0, s_query[inside]),
                               atol=0.005 * MM)
    np.testing.assert_allclose(got[~inside], _layer_height(0, s_query[~inside]),
                               atol=0.02 * MM)
    assert isinstance(hmap.previous(0.05), float)
    assert hmap.dh(0.05, 0.002) == pytest.approx(0.002 - _layer_height(0, 0.05),
                                                 abs=0.005 * MM)
    # The current layer starts empty.
    s, h = hmap.current_arrays()
    assert s.size == 0 and h.size == 0


def test_extrapolation_tolerance():
    hmap = LayerHeightMap(bin_width=0.5 * MM, extrapolate=1 * MM)
    for s in np.linspace(0.01, 0.02, 50):
        hmap.add(s, 0.003 + s)
    hmap.start_layer(1)
    ps, ph = hmap.previous_arrays()
    assert hmap.previous(ps[0] - 0.9 * MM) == pytest.approx(ph[0])
    assert hmap.previous(ps[-1] + 0.9 * MM) == pytest.approx(ph[-1])
    assert math.isnan(hmap.previous(ps[0] - 1.1 * MM))
    assert math.isnan(hmap.previous(ps[-1] + 1.1 * MM))
    assert math.isnan(hmap.previous(float('inf')))
    out = hmap.previous([0.0, 0.015, 1.0])
    assert math.isnan(out[0]) and math.isnan(out[2])
    assert out[1] == pytest.approx(0.018, abs=1e-6)


def test_no_previous_data_is_nan():
    hmap = LayerHeightMap()
    hmap.start_layer(1)
    assert math.isnan(hmap.previous(0.05))
    assert math.isnan(hmap.dh(0.05, 0.002))
    assert np.all(np.isnan(hmap.previous(np.array([0.0, 0.1]))))


def test_bins_are_median_and_sorted():
    hmap = LayerHeightMap(bin_width=0.5 * MM)
    rng = np.random.default_rng(0)
    s = rng.uniform(0.0, 0.02, 2000)  # random order
    h = 0.004 + 0.1 * s
    h[::20] += 0.01  # 5 % wild measurements
    for si, hi in zip(s, h):
        hmap.add(si, hi)
    cs, ch = hmap.current_arrays()
    assert np.all(np.diff(cs) > 0)
    assert cs.size == 40
    np.testing.assert_allclose(ch, 0.004 + 0.1 * cs, atol=0.01 * MM)
    hmap.start_layer(1)
    ps, ph = hmap.previous_arrays()
    np.testing.assert_array_equal(ps, cs)
    np.testing.assert_array_equal(ph, ch)


def test_rejects_nonfinite_and_bad_args():
    hmap = LayerHeightMap()
    assert not hmap.add(float('nan'), 0.001)
    assert not hmap.add(0.01, float('inf'))
    assert not hmap.add(1e300, 0.001)
    assert not hmap.add('x', 0.001)
    assert hmap.add(0.01, 0.001)
    assert hmap.current_arrays()[0].size == 1
    for kwargs in ({'bin_width': 0.0}, {'bin_width': float('nan')},
                   {'extrapolate': -1.0}, {'substrate_z': float('inf')}):
        with pytest.raises(ValueError):
            LayerHeightMap(**kwargs)
    with pytest.raises(ValueError):
        hmap.start_layer(-1)


def test_back_and_forth_layers_line_up_by_s():
    """Layers printed in opposite directions are compared at the same s."""
    hmap = LayerHeightMap()
    _fill(hmap, 0, forward=True)
    for layer in (1, 2, 3):
        hmap.start_layer(layer)
        forward = layer % 2 == 0
        s_path = np.linspace(0.0, LENGTH, 400)
        if not forward:
            s_path = s_path[::-1]
        for s in s_path:
            top = _layer_height(layer, s)
            expected = _layer_height(layer, s) - _layer_height(layer - 1, s)
            tol = 0.005 * MM if 0.5 * MM < s < LENGTH - 0.5 * MM else 0.02 * MM
            assert hmap.dh(s, top) == pytest.approx(expected, abs=tol)
            hmap.add(s, top)
        # Traversal order does not matter: the current layer is sorted by s.
        cs, ch = hmap.current_arrays()
        assert np.all(np.diff(cs) > 0)
        np.testing.assert_allclose(ch, _layer_height(layer, cs), atol=0.005 * MM)


def test_scan_to_dh_chain():
    """Render -> extract -> window -> height map gives dh within 0.05 mm."""
    params = ScannerParams()
    rng = np.random.default_rng(7)
    hmap = LayerHeightMap()
    dh_true = 1.9 * MM
    errors = []
    for layer in range(3):
        hmap.start_layer(layer)
        # 25 profiles per 10 Hz period at 7.5 mm/s over a 110 mm wall.
        n_windows = 20
        s_all = np.linspace(0.0, LENGTH, n_windows * 25)
        if layer % 2:
            s_all = s_all[::-1]
        for w in range(n_windows):
            s_win = s_all[w * 25:(w + 1) * 25]
            geoms = []
            for s in s_win:
                prev = layer * dh_true
                top = prev + dh_true
                geoms.append(extract_geometry(
                    *render_profile(top, 5.2 * MM, prev, params, rng), params))
            m = window_geometry(geoms, s_win)
            assert m.valid
            dh = hmap.dh(m.s, m.top_height)
            if math.isfinite(dh):
                errors.append(dh - dh_true)
            for s, g in zip(s_win, geoms):
                if g.valid:
                    hmap.add(s, g.top_height)
    errors = np.abs(errors)
    assert errors.size > 35
    assert errors.max() < 0.05 * MM

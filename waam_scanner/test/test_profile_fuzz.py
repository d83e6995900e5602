"""Property-based fuzzing of extract_geometry: it never raises, never lies.

Whatever arrays come in, ``extract_geometry`` returns a ``Geometry``; a valid
one has a finite height inside the sanity bound, a finite positive width and
edges inside the measured span; an invalid one carries NaN geometry and a
known reason.
"""

import math
import os
import sys
import warnings

_PKG_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if _PKG_ROOT not in sys.path:
    sys.path.insert(0, _PKG_ROOT)
if getattr(sys.modules.get('waam_scanner'), '__file__', 0) is None:
    del sys.modules['waam_scanner']  # namespace package shadowing the real one

from hypothesis import given  # noqa: E402
from hypothesis import HealthCheck  # noqa: E402
from hypothesis import settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.extra import numpy as hnp  # noqa: E402
import numpy as np  # noqa: E402

from waam_scanner.core import extract_geometry  # noqa: E402
from waam_scanner.core import Geometry  # noqa: E402
from waam_scanner.core import INVALID_REASONS  # noqa: E402
from waam_scanner.core import render_profile  # noqa: E402
from waam_scanner.core import ScannerParams  # noqa: E402

MM = 1e-3
FUZZ_SETTINGS = settings(
    max_examples=500,
    deadline=None,
    database=None,  # write nothing into the source tree
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                           HealthCheck.large_base_example],
)

ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True)
SPECIAL = st.sampled_from([np.nan, np.inf, -np.inf, 0.0, -0.0, 1e308, -1e308,
                           5e-324, 1.0, -1.0, 0.012, 0.02, 1e-4])


def _check(y, z, **kwargs):
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        g = extract_geometry(y, z, **kwargs)
    assert isinstance(g, Geometry)
    assert isinstance(g.n_points, int) and g.n_points >= 0
    if g.valid:
        assert g.reason == 'ok'
        assert math.isfinite(g.top_height) and abs(g.top_height) <= 1.0
        assert math.isfinite(g.width) and g.width > 0.0
        assert math.isfinite(g.center)
        ya = np.asarray(y, dtype=np.float64)
        za = np.asarray(z, dtype=np.float64)
        ok = np.isfinite(ya) & np.isfinite(za)
        lo, hi = ya[ok].min(), ya[ok].max()
        tol = 1e-9 * max(1.0, abs(lo), abs(hi))
        assert lo - tol <= g.center - 0.5 * g.width
        assert g.center + 0.5 * g.width <= hi + tol
    else:
        assert g.reason in INVALID_REASONS
        assert math.isnan(g.top_height)
        assert math.isnan(g.width)
        assert math.isnan(g.center)
    return g


def _report(capsys, name, count, reasons):
    summary = ', '.join('%s %d' % kv for kv in sorted(reasons.items()))
    with capsys.disabled():
        print('\n%s: %d cases run (%s)' % (name, count, summary))


@st.composite
def random_arrays(draw):
    """Arbitrary float arrays, 0-5000 long, equal or (sometimes) unequal length."""
    n = draw(st.integers(0, 5000))
    m = n if draw(st.booleans()) or n == 0 else draw(st.integers(0, 5000))
    elements = st.one_of(ANY_FLOAT, SPECIAL)
    y = draw(hnp.arrays(np.float64, n, elements=elements, fill=elements))
    z = draw(hnp.arrays(np.float64, m, elements=elements, fill=elements))
    if draw(st.booleans()):
        y = np.sort(y)  # NaNs sort to the end
    return y, z


@st.composite
def adversarial_profiles(draw):
    """Plausible wall profiles, then corrupted: specials, shuffles, clipping."""
    if draw(st.booleans()):
        # Realistic scanner and wall, so that the valid path is exercised.
        n = draw(st.integers(60, 1200))
        half_span = draw(st.floats(0.006, 0.03))
        params = ScannerParams(
            n_points=n, half_span=half_span,
            point_noise_std=draw(st.sampled_from([0.0, 2e-5, 5e-5])),
            dropout_prob=draw(st.sampled_from([0.0, 0.01, 0.05])),
            outlier_prob=draw(st.sampled_from([0.0, 0.002, 0.02])),
            substrate_z=draw(st.floats(-0.5, 0.5)),
            edge_mixing=draw(st.booleans()))
        width = draw(st.floats(0.001, 1.2 * half_span))
        top = params.substrate_z + draw(st.floats(0.001, 0.4))
        prev = top - draw(st.floats(0.0, 0.004))
        offset = draw(st.floats(-half_span, half_span))
    else:
        n = draw(st.integers(1, 4200))
        half_span = draw(st.floats(1e-4, 0.5))
        params = ScannerParams(
            n_points=n, half_span=half_span,
            point_noise_std=draw(st.sampled_from([0.0, 2e-5, 1e-4, 1e-3])),
            dropout_prob=draw(st.sampled_from([0.0, 0.01, 0.3, 0.9, 1.0])),
            outlier_prob=draw(st.sampled_from([0.0, 0.002, 0.05, 0.5])),
            substrate_z=draw(st.floats(-2.0, 2.0)),
            edge_mixing=draw(st.booleans()))
        top = params.substrate_z + draw(st.floats(-0.1, 1.5))
        width = draw(st.floats(-0.01, 3.0 * half_span))
        prev = top - draw(st.floats(-0.01, 0.05))
        offset = draw(st.floats(-1.5 * half_span, 1.5 * half_span))
    seed = draw(st.integers(0, 2 ** 32 - 1))
    y, z = render_profile(top, width, prev, params, np.random.default_rng(seed), offset)
    # Corruptions.
    n_bad = draw(st.integers(0, min(n, 30))) if draw(st.booleans()) else 0
    if n_bad:
        idx = draw(hnp.arrays(np.int64, n_bad, elements=st.integers(0, n - 1)))
        target = y if draw(st.booleans()) else z
        target[idx] = draw(hnp.arrays(np.float64, n_bad, elements=SPECIAL))
    mutation = draw(st.sampled_from(['none', 'none', 'shift', 'shuffle', 'reverse',
                                     'duplicate', 'truncate']))
    if mutation == 'shift':
        z = z + draw(st.floats(-1e3, 1e3))
    elif mutation == 'shuffle':
        perm = np.random.default_rng(seed).permutation(n)
        y, z = y[perm], z[perm]
    elif mutation == 'reverse':
        y, z = y[::-1], z[::-1]
    elif mutation == 'duplicate':
        y[: draw(st.integers(0, n))] = y[0]  # duplicated positions
    elif mutation == 'truncate':
        cut = draw(st.integers(0, n))
        y, z = y[:cut], z[:cut]
    kwargs = {}
    if draw(st.booleans()):
        kwargs['params'] = params
    if draw(st.booleans()):
        kwargs['min_points'] = draw(st.integers(-5, 50))
        kwargs['min_floor_points'] = draw(st.integers(-5, 5))
        kwargs['min_wall_points'] = draw(st.integers(-5, 5))
    return y, z, kwargs


def test_fuzz_random_arrays(capsys):
    count = [0]
    reasons = {}

    @FUZZ_SETTINGS
    @given(random_arrays())
    def run(arrays):
        g = _check(*arrays)
        count[0] += 1
        reasons[g.reason] = reasons.get(g.reason, 0) + 1

    run()
    _report(capsys, 'fuzz random arrays', count[0], reasons)
    assert count[0] >= 100


def test_fuzz_adversarial_profiles(capsys):
    count = [0]
    reasons = {}

    @FUZZ_SETTINGS
    @given(adversarial_profiles())
    def run(case):
        y, z, kwargs = case
        g = _check(y, z, **kwargs)
        count[0] += 1
        reasons[g.reason] = reasons.get(g.reason, 0) + 1

    run()
    _report(capsys, 'fuzz adversarial profiles', count[0], reasons)
    assert count[0] >= 100
    assert reasons.get('ok', 0) > 0  # the valid path is exercised too

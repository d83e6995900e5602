"""Bead geometry measurements the layer record refuses, and the wall-end steps (no ROS)."""
import math

import numpy as np
import pytest

from waam_controller.core.measurements import geometry_problem

L = 0.11
S = 1_000_000_000  # ns


def test_physical_ranges_and_stamp_spacing():
    ok = dict(valid=True, layer_height=0.0018, width=0.0052, total_height=0.02, s=0.05,
              stamp_ns=10 * S, newest_ns=-1, path_length=L)
    assert geometry_problem(**ok) == ''
    for change, word in ((dict(layer_height=0.5), 'layer_height'),
                         (dict(layer_height=math.nan), 'layer_height'),
                         (dict(width=0.3), 'width'), (dict(width=0.0), 'width'),
                         (dict(total_height=math.inf), 'total_height'),
                         (dict(s=0.3), 's '), (dict(s=math.nan), 's '),
                         (dict(newest_ns=10 * S), 'stamped'),
                         (dict(newest_ns=10 * S - S // 100), 'stamped')):
        assert word in geometry_problem(**dict(ok, **change)), change
    # one period after the newest: taken; an unreadable bead is taken (the record counts it)
    assert geometry_problem(**dict(ok, newest_ns=10 * S - S // 10)) == ''
    assert geometry_problem(**dict(ok, valid=False, layer_height=math.nan, width=math.nan,
                                   total_height=math.nan)) == ''


def test_a_flood_keeps_at_most_one_measurement_per_half_period():
    newest, taken = -1, 0
    for i in range(55000):                      # 10 s of a 5.5 kHz flood
        stamp = i * S // 5500
        if not geometry_problem(True, 0.0018, 0.0052, 0.02, 0.05, stamp, newest, L):
            newest, taken = stamp, taken + 1
    assert taken <= 201


def test_wall_end_steps_are_the_end_zones_less_the_middle():
    from waam_controller.core.stats import wall_end_steps
    s = np.linspace(0.0, 0.11, 221)
    h = np.full_like(s, 0.010)
    h[s <= 0.005] += 0.0005
    h[s >= 0.105] -= 0.0003
    first, last = wall_end_steps(s, h)
    assert first == pytest.approx(0.0005) and last == pytest.approx(-0.0003)
    h[s <= 0.005] = np.nan                        # an unread end
    first, last = wall_end_steps(s[::-1], h[::-1])    # any order of s
    assert last == pytest.approx(-0.0003)
    assert all(math.isnan(v) for v in wall_end_steps(s[:5], h[:5]))


def _crater_profile(s):
    """m: a level wall with a crater over the last 14 mm of a 110 mm path."""
    s = np.asarray(s, dtype=float)
    return 0.030 + 0.0002 * np.sin(60.0 * s) - 0.0015 * np.clip((s - 0.096) / 0.014, 0.0, 1.0)


def test_layer_sds_are_taken_along_the_path_not_per_sample():
    """The scanner samples once per control period: 0.2 mm apart at the layer's travel
    speed, 1 mm apart over the run-out. The SD is that of the wall, not of the samples."""
    from waam_controller.core.stats import layer_statistics
    s = np.concatenate((np.arange(0.0, 0.096, 0.0002), np.arange(0.096, 0.1100001, 0.001)))
    fine = np.linspace(0.0, 0.11, 22001)
    h_true = float(np.std(_crater_profile(fine)))
    st = layer_statistics(3, 1, L, s, _crater_profile(s), np.full_like(s, 0.006))
    assert st.height_sd == pytest.approx(h_true, rel=0.05)   # the end samples: a full cell
    assert float(np.std(_crater_profile(s))) < 0.8 * h_true      # what per-sample would say
    assert st.width_sd == pytest.approx(0.0, abs=1e-12)
    # on a uniform grid the weights are equal: the plain SD, as the in-process build's map
    g = np.linspace(0.0, L, 221)
    assert layer_statistics(3, 1, L, g, _crater_profile(g), g).height_sd == pytest.approx(
        float(np.std(_crater_profile(g))), rel=1e-12)
    # the torch at rest (samples repeated at one position) does not weigh that point more
    rest = np.concatenate((s, np.full(300, 0.11)))
    st_rest = layer_statistics(3, 1, L, rest, _crater_profile(rest), np.full_like(rest, 0.006))
    assert st_rest.height_sd == pytest.approx(st.height_sd, rel=0.01)
    # a 20 mm hole in the measurement stands for no more than PATH_GAP on either side
    from waam_controller.core.stats import PATH_GAP, path_weights
    holed = s[(s < 0.03) | (s > 0.05)]
    w = path_weights(holed)
    assert w.max() <= 0.5 * (PATH_GAP + 0.001) + 1e-12
    assert w.sum() == pytest.approx(0.11 - 0.02 + PATH_GAP, abs=0.0015)


def test_mean_width_and_end_steps_are_taken_along_the_path():
    from waam_controller.core.stats import layer_statistics, wall_end_steps
    s = np.concatenate((np.arange(0.0, 0.096, 0.0002), np.arange(0.096, 0.1100001, 0.001)))
    w = np.where(s > 0.096, 0.004, 0.006)        # narrow over the last 14 mm
    assert layer_statistics(0, 1, L, s, np.full_like(s, 0.01), w).mean_width == pytest.approx(
        (0.096 * 0.006 + 0.014 * 0.004) / 0.11, rel=0.01)
    first, last = wall_end_steps(s, _crater_profile(s))
    fine = np.linspace(0.0, 0.11, 22001)
    ref_first, ref_last = wall_end_steps(fine, _crater_profile(fine))
    assert last == pytest.approx(ref_last, abs=2e-5)
    assert first == pytest.approx(ref_first, abs=2e-5)

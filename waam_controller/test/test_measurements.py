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

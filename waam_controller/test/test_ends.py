"""End programs: settings, the start program on the command, the learner (no ROS)."""
import math

import numpy as np
import pytest

from waam_controller.core.ends import (apply_start_program, crater_fill_feed, EndLearner,
                                       EndProgramConfig, start_multiplier)

L = 0.11
U_MIN, U_MAX, DU = (0.002, 0.0212), (0.015, 0.1058), (0.002, 0.00423)


def test_config_is_validated_naming_the_field():
    EndProgramConfig(mode='learned', crater_fill_time=1.0, start_factor=1.5).validate()
    for kw, name in (({'mode': 'on'}, 'mode'),
                     ({'crater_fill_time': 4.0}, 'crater_fill_time'),
                     ({'crater_fill_time_max': 11.0}, 'crater_fill_time_max'),
                     ({'crater_fill_feed_ratio': 1.5}, 'crater_fill_feed_ratio'),
                     ({'start_factor': 3.0}, 'start_factor'),
                     ({'start_factor_range': (1.2, 2.0)}, 'start_factor_range'),
                     ({'start_factor_range': (0.5,)}, 'start_factor_range'),
                     ({'start_length': 0.0}, 'start_length'),
                     ({'zone': float('nan')}, 'zone'),
                     ({'gain': 0.0}, 'gain'),
                     ({'max_change': (0.5, -1.0)}, 'max_change'),
                     ({'wire_diameter': True}, 'wire_diameter')):
        with pytest.raises(ValueError, match=name):
            EndProgramConfig(**kw).validate()
    assert not EndProgramConfig().active
    assert EndLearner(EndProgramConfig(), L).for_layer(1) is None


def test_start_program_multiplies_the_torch_speed_within_the_box_and_the_rate_limit():
    assert start_multiplier(0.0, 1.5, 0.008) == pytest.approx(1.5)
    assert start_multiplier(0.004, 1.5, 0.008) == pytest.approx(1.25)
    assert start_multiplier(0.01, 1.5, 0.008) == 1.0
    ends = EndLearner(EndProgramConfig(mode='fixed', start_factor=1.8), L).for_layer(1)
    u = apply_start_program([0.0075, 0.0635], 0.0, ends, U_MIN, U_MAX)
    assert u[0] == pytest.approx(0.0135) and u[1] == 0.0635
    u = apply_start_program([0.012, 0.0635], 0.0, ends, U_MIN, U_MAX)
    assert u[0] == U_MAX[0]                               # held in the box
    u = apply_start_program([0.0075, 0.0635], 0.001, ends, U_MIN, U_MAX,
                            u_before=[0.008, 0.0635], max_increment=DU)
    assert u[0] == pytest.approx(0.010)                   # within du of the command before
    assert apply_start_program([0.0075, 0.0635], 0.02, ends, U_MIN, U_MAX)[0] == 0.0075
    # past the program's length the command returns to u within the rate limit
    u = apply_start_program([0.0075, 0.0635], 0.02, ends, U_MIN, U_MAX,
                            u_before=[0.012, 0.0635], max_increment=DU)
    assert u[0] == pytest.approx(0.012 - DU[0])
    assert apply_start_program([0.0075, 0.0635], 0.02, ends, U_MIN, U_MAX,
                               u_before=[0.008, 0.0635], max_increment=DU)[0] == 0.0075
    slow = EndLearner(EndProgramConfig(mode='fixed', start_factor=0.5), L).for_layer(-1)
    assert apply_start_program([0.003, 0.0635], 0.0, slow, U_MIN, U_MAX)[0] == U_MIN[0]


def test_crater_fill_feed_is_bounded_by_the_last_feed_and_the_minimum():
    ends = EndLearner(EndProgramConfig(mode='fixed', crater_fill_feed_ratio=0.5), L).for_layer(1)
    assert crater_fill_feed(ends, 0.08, 0.0212) == pytest.approx(0.04)
    assert crater_fill_feed(ends, 0.03, 0.0212) == pytest.approx(0.0212)
    assert crater_fill_feed(ends, float('nan'), 0.0212) == pytest.approx(0.0212)


def test_each_physical_end_alternates_between_start_and_stop():
    lr = EndLearner(EndProgramConfig(mode='learned'), L)
    lr.start[0].value, lr.start[1].value = 1.1, 1.3
    lr.crater[0].value, lr.crater[1].value = 0.2, 0.4
    a, b = lr.for_layer(1), lr.for_layer(-1)
    assert (a.start_end, a.stop_end, a.start_factor, a.crater_fill_time) == (0, 1, 1.1, 0.4)
    assert (b.start_end, b.stop_end, b.start_factor, b.crater_fill_time) == (1, 0, 1.3, 0.2)


class _ToyWall:
    """A wall whose ends respond to the programs as the learner's sensitivities assume, but
    with other gains (half the crater fill's efficiency, 1.4x the start's): the learner
    must level the ends from the measured heights alone."""

    def __init__(self):
        self.s = np.linspace(0.0, L, 441)
        self.h = np.zeros_like(self.s)

    def lay(self, ends, feed):
        dh = np.full_like(self.s, 0.0018)
        d_start = self.s if ends.start_end == 0 else L - self.s
        d_stop = L - self.s if ends.start_end == 0 else self.s
        start = d_start < 0.005
        stop = d_stop < 0.005
        dh[start] += 0.0006 - 1.4 * 0.0018 * 0.69 * (ends.start_factor - 1.0)
        fill = 0.5 * math.pi * 0.0012 ** 2 / 4 * feed * ends.crater_fill_time / (0.005 * 0.0052)
        dh[stop] += -0.0005 + fill
        before = self.h.copy()
        self.h = self.h + dh
        return before, self.h.copy(), np.full_like(self.s, 0.0052)


def test_learner_levels_both_ends_from_the_measurement():
    wall = _ToyWall()
    lr = EndLearner(EndProgramConfig(mode='learned'), L)
    for layer in range(30):
        direction = 1 if layer % 2 == 0 else -1
        ends = lr.for_layer(direction)
        before, after, w = wall.lay(ends, 0.0635)
        rec = lr.update(layer, direction, wall.s, before, after, w, crater_feed=0.0635)
        assert not rec['frozen']
        for p in lr.crater:
            assert 0.0 <= p.value <= 3.0
        for p in lr.start:
            assert 0.5 <= p.value <= 2.0
    mid = (wall.s > 0.015) & (wall.s < L - 0.015)
    for zone in (wall.s <= 0.005, wall.s >= L - 0.005):
        assert abs(wall.h[zone].mean() - wall.h[mid].mean()) < 2e-4
    # each change was within its per-layer limit
    values = [(e['end0'].get('crater_fill_time_s'), e['end0'].get('start_factor'))
              for e in lr.log]
    cf = [v[0] for v in values if v[0] is not None]
    assert max(abs(np.diff(cf))) <= 0.5 + 1e-12


def test_learner_freezes_on_invalid_readings_and_refuses_mismatched_arrays():
    lr = EndLearner(EndProgramConfig(mode='learned', start_factor=1.2), L)
    s = np.linspace(0.0, L, 200)
    h = np.full_like(s, 0.0018)
    h[s < 0.005] = np.nan                       # the scanner lost the start zone
    rec = lr.update(0, 1, s, np.zeros_like(s), h, np.full_like(s, 0.005), 0.06)
    assert rec['frozen'] and 'end 0' in rec['reason']
    assert lr.start[0].value == 1.2 and lr.frozen == 1
    rec = lr.update(0, 1, s, np.zeros(3), h, None, 0.06)
    assert rec['frozen'] and 'differ in length' in rec['reason']
    assert lr.update(0, 1, s, np.zeros_like(s), np.zeros_like(s), None, 0.06)['frozen']


def test_oscillating_errors_halve_the_gain():
    lr = EndLearner(EndProgramConfig(mode='learned'), L)
    p = lr.start[0]
    for err in (1e-4, -1e-4, 1e-4):
        lr._learn(p, err, -1e-3, 0.15, 0.5, 2.0)
    assert p.gain_scale == 0.5
    for err in (-1e-4, 1e-4, -1e-4, 1e-4):
        lr._learn(p, err, -1e-3, 0.15, 0.5, 2.0)
    assert p.gain_scale == 0.125

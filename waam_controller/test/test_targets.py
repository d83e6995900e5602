# Copyright 2025 The WAAM closed-loop control authors.
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

import os
import sys

import numpy as np
import pytest

# Source checkout: make the package importable without an install.
sys.path.insert(0, os.path.abspath(os.path.join(os.path.dirname(__file__), '..')))

from waam_controller.core.targets import (  # noqa: E402
    layer_direction, layer_target, LayerPlanner, LayerRecorder, PreviousLayer,
    reference_offset, scanner_position, target_position)

L = 0.110


def test_rectangle_slicing():
    p = LayerPlanner()
    assert p.n_layers == 28  # ceil(50 / 1.8)
    assert float(p.target_height(0, 0.05)) == pytest.approx(0.0018)
    assert float(p.target_height(9, 0.0)) == pytest.approx(0.018)
    assert float(p.target_height(26, L)) == pytest.approx(27 * 0.0018)
    assert float(p.target_height(27, 0.03)) == pytest.approx(0.050)  # thinner last layer
    assert float(p.target_height(40, 0.03)) == pytest.approx(0.050)
    assert float(p.target_height(-1, 0.03)) == 0.0
    s = np.linspace(-0.01, 0.12, 7)  # outside [0, L] clipped, shape kept
    np.testing.assert_allclose(p.target_height(3, s), np.full(7, 4 * 0.0018))
    # Exact multiple: no spurious extra layer.
    assert LayerPlanner(total_height=0.018, layer_height=0.0018).n_layers == 10


def test_profile_callable_and_arrays():
    def ramp(s):
        return 0.02 + 0.2 * np.asarray(s)  # 20 mm at s=0 to 42 mm at s=L

    for prof in (ramp, (np.array([0.0, L]), np.array([0.02, 0.042])),
                 np.linspace(0.02, 0.042, 5)):
        p = LayerPlanner(profile=prof)
        assert p.total_height == pytest.approx(0.042)
        assert p.n_layers == 24  # ceil(42 / 1.8)
        # Layer i: h_final(s) * (i+1) * 1.8 / 42 -> proportional layers along s.
        s = np.array([0.0, 0.055, L])
        np.testing.assert_allclose(p.target_height(4, s), ramp(s) * 5 * 0.0018 / 0.042)
        np.testing.assert_allclose(p.target_height(p.n_layers - 1, s), ramp(s))

    # A scalar-only callable is vectorised.
    p = LayerPlanner(profile=lambda s: 0.03 if s < 0.05 else 0.04)
    np.testing.assert_allclose(p.final_height([0.01, 0.09]), [0.03, 0.04])


@pytest.mark.parametrize('kwargs', [
    dict(length=0.0), dict(layer_height=-1.0), dict(total_height=float('nan')),
    dict(profile=lambda s: -np.ones_like(s)), dict(profile=[0.01]),
])
def test_planner_rejects_bad_arguments(kwargs):
    with pytest.raises(ValueError):
        LayerPlanner(**kwargs)


def test_previous_layer_interpolation_and_hold():
    prev = PreviousLayer([0.0, 0.05, 0.1], [0.010, 0.012, 0.011])
    assert float(prev.at(0.025)) == pytest.approx(0.011)
    assert float(prev.at(0.075)) == pytest.approx(0.0115)
    assert float(prev.at(-0.02)) == pytest.approx(0.010)  # end values held
    assert float(prev.at(0.2)) == pytest.approx(0.011)
    np.testing.assert_allclose(prev.at([0.0, 0.05]), [0.010, 0.012])


def test_previous_layer_nan_and_duplicates():
    s = [0.02, np.nan, 0.04, 0.04, 0.06, 0.08]
    h = [0.010, 0.011, 0.012, 0.014, np.nan, 0.010]
    prev = PreviousLayer(s, h)
    np.testing.assert_allclose(prev.s, [0.02, 0.04, 0.08])
    np.testing.assert_allclose(prev.h, [0.010, 0.013, 0.010])  # duplicates averaged
    assert float(prev.at(0.06)) == pytest.approx(0.0115)
    assert np.isnan(prev.at(np.nan))
    empty = PreviousLayer([np.nan], [0.01])
    assert empty.empty and np.isnan(empty.at(0.05))
    with pytest.raises(ValueError):
        PreviousLayer([0.0, 0.1], [0.01])


def test_substrate():
    sub = PreviousLayer.substrate()
    assert not sub.empty
    np.testing.assert_array_equal(sub.at([0.0, 0.05, L]), 0.0)
    p = LayerPlanner()
    np.testing.assert_allclose(layer_target(p, 0, None, 0.03), [0.0018, 0.0052])
    # Layer 0 always starts from the plate, whatever map is passed.
    np.testing.assert_allclose(layer_target(p, 0, PreviousLayer([0.0], [0.5]), 0.03),
                               [0.0018, 0.0052])


def test_back_and_forth_uses_absolute_positions():
    # Layer 1 is printed in direction +1 and recorded as the torch goes; layer 2 runs -1.
    assert layer_direction(1) == -1 and layer_direction(2) == 1
    p = LayerPlanner()
    s_path = np.linspace(0.0, L, 56)

    def measured(s):
        return 2 * 0.0018 + 0.0003 * np.sin(40 * s)

    rec = LayerRecorder()
    for s in s_path:  # direction +1: s increasing
        rec.add(s, measured(s))
    prev_fwd = rec.finish()
    assert len(rec) == 0
    prev_rev = PreviousLayer(s_path[::-1], measured(s_path[::-1]))  # recorded backwards
    s_query = np.linspace(L, 0.0, 31)  # the next layer, travelling -1
    np.testing.assert_allclose(prev_fwd.at(s_query), prev_rev.at(s_query))
    np.testing.assert_allclose(prev_fwd.at(s_path), measured(s_path), atol=1e-15)
    y = layer_target(p, 2, prev_fwd, s_query)
    assert y.shape == (31, 2)
    np.testing.assert_allclose(y[:, 0], 3 * 0.0018 - prev_fwd.at(s_query))
    np.testing.assert_allclose(y[:, 1], 0.0052)
    # A map mistakenly flipped (indexed by travel distance) would not match.
    assert not np.allclose(prev_fwd.at(s_query), prev_fwd.at(L - s_query))


def test_layer_target_clipping_and_fallbacks():
    p = LayerPlanner()
    over = PreviousLayer([0.0, L], [0.006, 0.006])  # layer 1 plan is 3.6 mm: overshoot
    assert layer_target(p, 2, over, 0.05)[0] == pytest.approx(0.0)
    low = PreviousLayer([0.0, L], [0.0, 0.0])  # scanner dropout reading the plate
    assert layer_target(p, 5, low, 0.05)[0] == pytest.approx(0.004)
    assert layer_target(p, 5, low, 0.05, dh_max_target=0.003)[0] == pytest.approx(0.003)
    # No or empty map: assume the previous layer met its plan.
    for prev in (None, PreviousLayer([], [])):
        np.testing.assert_allclose(layer_target(p, 5, prev, [0.01, 0.09]),
                                   [[0.0018, 0.0052], [0.0018, 0.0052]])
    assert np.isnan(layer_target(p, 3, over, np.nan)[0])
    assert layer_target(p, 1, None, 0.02, width=0.006)[1] == 0.006


def test_wall_reference_levels_against_the_wall_not_the_plan():
    p = LayerPlanner()
    s = np.linspace(0.0, L, 221)
    # After layer 4 (plan 9.0 mm) the wall stands at 6.0 mm, its last 5 mm at 4.0 mm.
    h = np.where(s > L - 0.005, 0.004, 0.006)
    prev = PreviousLayer(s, h)
    assert reference_offset(p, 5, prev, 0.0) == 0.0
    assert reference_offset(p, 5, prev, 0.0, 0.001) == 0.001
    assert reference_offset(p, 5, prev, 1.0) == pytest.approx(0.003)
    assert reference_offset(p, 5, prev, 0.5) == pytest.approx(0.0015)
    assert reference_offset(p, 5, prev, 0.5, 0.001) == pytest.approx(0.002)
    # The plan asks for its whole lag everywhere, clipped: no point is levelled.
    y_plan = layer_target(p, 5, prev, [0.05, L])
    np.testing.assert_allclose(y_plan[:, 0], [0.004, 0.004])
    # Against the wall: one layer on its level, the low end its step more.
    o = reference_offset(p, 5, prev, 1.0)
    y_wall = layer_target(p, 5, prev, [0.05, L], offset=o)
    np.testing.assert_allclose(y_wall[:, 0], [0.0018, 0.0038])
    np.testing.assert_allclose(y_wall[:, 1], [0.0052, 0.0052])
    # A wall ahead of its plan moves the target up; a met reference moves nothing.
    ahead = PreviousLayer(s, np.full_like(s, 0.0100))
    assert reference_offset(p, 5, ahead, 1.0) == pytest.approx(-0.001)
    met = PreviousLayer(s, p.target_height(4, s) - 0.002)
    assert reference_offset(p, 5, met, 0.3, 0.002) == pytest.approx(0.002)
    # Layer 0, the substrate and a lost map keep the offset.
    for i, m in ((0, prev), (3, PreviousLayer.substrate()), (3, PreviousLayer([], [])),
                 (3, None)):
        assert reference_offset(p, i, m, 1.0, 0.0007) == 0.0007
    for bad in (-0.1, 1.5, float('nan')):
        with pytest.raises(ValueError, match=r'layer reference gain .* is invalid; '
                                             r'allowed: \[0, 1\]'):
            reference_offset(p, 5, prev, bad)
    for bad in ('0.5', True, None):
        with pytest.raises(ValueError, match='layer reference gain'):
            reference_offset(p, 5, prev, bad)
    with pytest.raises(ValueError, match='previous reference offset'):
        reference_offset(p, 5, prev, 0.5, float('inf'))


def test_target_position():
    # Torch at s = 0.05 going +1 at 7.5 mm/s: 0.75 mm further at the end of the period.
    assert target_position(0.05, 0.0075, 0.1, 1, L) == pytest.approx(0.05075)
    assert target_position(0.05, 0.0075, 0.1, -1, L) == pytest.approx(0.04925)
    assert target_position(0.1098, 0.0075, 0.1, 1, L) == L  # clamped at the end
    assert target_position(0.0002, 0.0075, 0.1, -1, L) == 0.0
    assert target_position(0.05, -0.01, 0.1, 1, L) == 0.05  # negative speed is no motion
    assert np.isnan(target_position(0.05, np.nan, 0.1, 1, L))
    with pytest.raises(ValueError):
        target_position(0.05, 0.0075, 0.1, 0, L)


def test_scanner_trails_torch():
    offset = 0.02
    assert scanner_position(0.05, offset, 1) == pytest.approx(0.03)
    assert scanner_position(0.05, offset, -1) == pytest.approx(0.07)
    # At the start of a -1 layer the scanner is beyond L: off the wall, not clamped.
    assert scanner_position(L, offset, -1) > L
    np.testing.assert_allclose(scanner_position(np.array([0.03, 0.04]), offset, 1),
                               [0.01, 0.02])
    with pytest.raises(ValueError):
        scanner_position(0.05, offset, 2)
    # Measurements matched by position: what the scanner sees at time t is the height at
    # s_torch(t) - direction * offset, whichever way the layer runs.
    for direction in (1, -1):
        s_torch = np.linspace(0.03, 0.08, 11)
        s_seen = scanner_position(s_torch, offset, direction)
        prev = PreviousLayer(s_seen, 0.01 + 0.1 * s_seen)
        np.testing.assert_allclose(prev.at(0.05), 0.015)

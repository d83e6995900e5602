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

"""In-process 25-layer builds: how constant input fails, records, statistics, speed."""
import os
import sys

import numpy as np
import pytest

# Source checkout: make the package importable without an install.
sys.path.insert(0, os.path.abspath(os.path.join(os.path.dirname(__file__), '..')))

from waam_sim_hw.core import build  # noqa: E402
from waam_sim_hw.core.build import RUNOUT_TIME_S, run_open_loop_build  # noqa: E402
from waam_sim_hw.core.plant import ThinWallPlant  # noqa: E402
from waam_sim_hw.core.robot import RobotParams, SimRobot  # noqa: E402


@pytest.fixture(scope='module')
def baseline():
    """The paper's baseline: 25 layers at constant u* = (7.5, 63.5) mm/s, 45 s dwell."""
    return run_open_loop_build(ThinWallPlant(), SimRobot(), n_layers=25, seed=0)


def region(s, lo, hi):
    return (s >= lo) & (s <= hi)


def test_in_process_build_runs_much_faster_than_real_time(baseline):
    res = run_open_loop_build(ThinWallPlant(), SimRobot(), n_layers=25, seed=1)
    print('\n25-layer build: %.0f s of process in %.3f s wall, %.0fx real time'
          % (res.sim_time, res.wall_time, res.real_time_factor))
    # each layer: the path at u*'s speed, the robot's run-out past the end, the dwell
    assert res.sim_time == pytest.approx(25 * (0.110 / 0.0075 + RUNOUT_TIME_S + 45.0),
                                         rel=0.01)
    assert res.real_time_factor >= 300.0


def test_constant_input_height_sd_grows_with_the_layers(baseline):
    st = baseline.layer_stats()
    early, late = st.height_sd[:5].mean(), st.height_sd[19:].mean()
    early_ex = st.height_sd_edge_excluded[:5].mean()
    late_ex = st.height_sd_edge_excluded[19:].mean()
    print('\nheight SD layers 1-5: %.3f mm (edge-excluded %.3f), layers 20-25: %.3f mm (%.3f)'
          % (1e3 * early, 1e3 * early_ex, 1e3 * late, 1e3 * late_ex))
    print(baseline.stats_table())
    assert late > 2.5 * early
    assert late_ex > 2.0 * early_ex
    assert np.all(st.height_sd_edge_excluded <= st.height_sd + 1e-12)


def test_constant_input_wall_curves_ends_lower_and_wider(baseline):
    s = baseline.s_grid
    h = baseline.height_maps[-1]
    w = baseline.layer_width_maps[-1]
    mid = region(s, 0.040, 0.070)
    # the hotter ends (heat accumulates where the wall loses less) lay a lower, wider
    # bead over 10-25 mm from each end; the outermost millimetres are the arc-on and
    # arc-off transients, which balance out back and forth
    ends = region(s, 0.010, 0.025) | region(s, 0.085, 0.100)
    shoulders = region(s, 0.003, 0.015) | region(s, 0.095, 0.107)
    print('\nafter 25 layers: h ends %.2f mm, middle %.2f mm; w shoulders %.2f, middle %.2f'
          % (1e3 * h[ends].mean(), 1e3 * h[mid].mean(), 1e3 * w[shoulders].mean(),
             1e3 * w[mid].mean()))
    assert h[ends].mean() < h[mid].mean() - 0.0005
    assert w[shoulders].mean() > 1.03 * w[mid].mean()
    # the curvature builds up: the ends fall behind the middle layer after layer
    drop = [hh[mid].mean() - hh[ends].mean() for hh in baseline.height_maps]
    assert drop[-1] > drop[4] + 0.0005


def test_heat_accumulation_widens_later_layers(baseline):
    s = baseline.s_grid
    mid = region(s, 0.040, 0.070)
    w = [lw[mid].mean() for lw in baseline.layer_width_maps]
    dh = [lh[mid].mean() for lh in baseline.layer_height_maps]
    assert w[24] > 1.05 * w[3]
    assert dh[24] < dh[3] / 1.05
    temps = [np.median(rec.temperature) for rec in baseline.layers]
    assert temps[24] > temps[3] + 100.0


def test_back_and_forth_gives_a_saw_tooth(baseline):
    s = baseline.s_grid
    tilt = np.array([h[region(s, 0.0, 0.010)].mean() - h[region(s, 0.100, 0.110)].mean()
                     for h in baseline.height_maps])
    step = np.diff(tilt)
    # odd layers (started at L) raise the L end, even layers the 0 end: the tilt zig-zags
    assert np.all(step[0::2] < 0.0) and np.all(step[1::2] > 0.0)
    for rec, dh in zip(baseline.layers, baseline.layer_height_maps):
        first = region(s, 0.001, 0.004) if rec.direction > 0 else region(s, 0.106, 0.109)
        last = region(s, 0.106, 0.109) if rec.direction > 0 else region(s, 0.001, 0.004)
        assert dh[first].mean() > dh[last].mean() + 0.0003      # hump at start, crater at end


def test_layer_records(baseline):
    assert len(baseline.layers) == 25 == len(baseline.height_maps)
    for i, rec in enumerate(baseline.layers):
        assert rec.layer == i and rec.direction == (1 if i % 2 == 0 else -1)
        n = len(rec.t)
        assert n == pytest.approx(0.110 / 0.0075 / 0.1, abs=3)
        for col in (rec.s, rec.v_T, rec.v_W, rec.dh, rec.w, rec.temperature):
            assert len(col) == n and np.all(np.isfinite(col))
        assert np.all(rec.direction * np.diff(rec.s) >= 0.0)
        assert rec.s[-1] == (0.110 if rec.direction > 0 else 0.0)
        assert np.all(rec.v_T == 0.0075) and np.all(rec.v_W == 0.0635)
        assert np.all(np.diff(rec.t) == pytest.approx(0.1))
    # the per-period samples agree with the finished map where nothing changed since
    rec, dh = baseline.layers[10], baseline.layer_height_maps[10]
    k = len(rec.t) // 2
    s_k = rec.s[k] - rec.direction * build.SAMPLE_LAG
    assert rec.dh[k] == pytest.approx(np.interp(s_k, baseline.s_grid, dh), rel=1e-6)


def test_layer_stats_match_a_direct_computation(baseline):
    st = baseline.layer_stats(edge_exclusion=0.005)
    s = baseline.s_grid
    inner = region(s, 0.005, 0.105)
    for i in (0, 12, 24):
        assert st.height_sd[i] == pytest.approx(baseline.height_maps[i].std())
        assert st.width_sd[i] == pytest.approx(baseline.layer_width_maps[i].std())
        assert st.height_sd_edge_excluded[i] == pytest.approx(
            baseline.height_maps[i][inner].std())
        assert st.width_sd_edge_excluded[i] == pytest.approx(
            baseline.layer_width_maps[i][inner].std())
    assert np.array_equal(st.layer, np.arange(25))
    loose = baseline.layer_stats(edge_exclusion=0.0)
    assert np.allclose(loose.height_sd_edge_excluded, loose.height_sd)


def test_input_function_drives_the_build():
    calls = []

    def fast_second_layer(layer, k, s):
        calls.append((layer, k, s))
        return (0.012, 0.0635) if layer == 1 else (0.0075, 0.0635)

    res = run_open_loop_build(ThinWallPlant(), SimRobot(), n_layers=3, seed=0,
                              input_fn=fast_second_layer)
    assert calls[0] == (0, 0, 0.0) and calls[-1][0] == 2
    assert [c[1] for c in calls if c[0] == 1][:3] == [0, 1, 2]
    assert len(res.layers[1].t) < 0.8 * len(res.layers[0].t)
    s = res.s_grid
    mid = region(s, 0.040, 0.070)
    assert res.layer_height_maps[1][mid].mean() < 0.9 * res.layer_height_maps[0][mid].mean()


def test_same_seed_same_build_and_length_check():
    a = run_open_loop_build(ThinWallPlant(), SimRobot(), n_layers=2, seed=5)
    b = run_open_loop_build(ThinWallPlant(), SimRobot(), n_layers=2, seed=5)
    assert all(np.array_equal(x, y) for x, y in zip(a.height_maps, b.height_maps))
    assert np.array_equal(a.layers[1].temperature, b.layers[1].temperature)
    with pytest.raises(ValueError, match='length'):
        run_open_loop_build(ThinWallPlant(), SimRobot(RobotParams(length=0.1)), n_layers=1)


def test_main_prints_the_table(capsys):
    build.main(['--layers', '2', '--dwell', '10'])
    out = capsys.readouterr().out
    assert 'h_sd[mm]' in out and 'real time' in out
    assert len(out.strip().splitlines()) == 5


@pytest.mark.parametrize('make', [
    lambda: ThinWallPlant.from_preset(None),
    lambda: __import__('waam_sim_hw.core.fd_plant', fromlist=['x']).FdWallPlant(),
    lambda: __import__('waam_sim_hw.core.rosenthal_plant', fromlist=['x']).RosenthalWallPlant(),
], ids=['thin_wall', 'fd_wall', 'rosenthal'])
def test_the_plants_own_sensitivity_has_the_process_signs_and_touches_nothing(make):
    """Half-way along the second layer at u*: more wire lays a wider bead, faster travel a
    narrower one, and on the thin-wall and FD plants a higher and a lower one (the
    Rosenthal plant's dh is the bead's area less its parabolic cap over the layer below, so
    a narrower bead on a wider layer rises: there faster travel lays higher); the plant and
    robot go on exactly as without the probe."""
    def run(probe):
        plant = make()
        robot = SimRobot(RobotParams(length=plant.length))
        plant.reset(3)
        jac = None
        for layer in range(2):
            direction = 1 if layer == 0 else -1
            plant.start_layer(layer, direction)
            robot.start_layer(layer, direction)
            k = 0
            while not robot.at_end:
                if probe and layer == 1 and k == 60:
                    jac = build.plant_sensitivity(plant, robot, (0.0075, 0.0635))
                robot.set_speed(0.0075)
                for _ in range(build.SUBSTEPS_PER_PERIOD):
                    plant.step(0.02, robot.s, robot.speed, 0.0635, True)
                    robot.step(0.02)
                k += 1
            plant.end_layer()
            plant.idle(30.0)
        return jac, plant.height_map()[1], plant.layer_width_maps()[-1]

    jac, h, w = run(True)
    _, h0, w0 = run(False)
    np.testing.assert_array_equal(h, h0)
    np.testing.assert_array_equal(w, w0)
    assert jac[1, 0] < 0.0 and jac[1, 1] > 0.0, jac
    if not isinstance(make(), __import__('waam_sim_hw.core.rosenthal_plant',
                                         fromlist=['x']).RosenthalWallPlant):
        assert jac[0, 0] < 0.0 and jac[0, 1] > 0.0, jac
    with pytest.raises(ValueError):
        build.plant_sensitivity(make(), SimRobot(), (0.0, 0.0635))

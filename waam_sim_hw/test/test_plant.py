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

"""Acceptance tests of the thin-wall plant, its presets and the plant protocol."""
import copy
import dataclasses
import math
import os
import sys
import time

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest
import yaml

# Source checkout: make the package importable without an install.
sys.path.insert(0, os.path.abspath(os.path.join(os.path.dirname(__file__), '..')))

from waam_sim_hw.core.build import run_open_loop_build  # noqa: E402
from waam_sim_hw.core.plant import ThinWallPlant  # noqa: E402
from waam_sim_hw.core.presets import load_preset, PlantParams, preset_path  # noqa: E402
from waam_sim_hw.core.protocol import check_plant, Plant  # noqa: E402
from waam_sim_hw.core.robot import SimRobot  # noqa: E402

V_T, V_W = 0.0075, 0.0635          # u*, m/s
QUIET = {'width_noise_std': 0.0, 'melt_noise_std': 0.0}


def quiet_plant(**overrides) -> ThinWallPlant:
    return ThinWallPlant(dataclasses.replace(PlantParams(), **QUIET, **overrides))


def run_layer(plant, layer, v_t=V_T, v_w=V_W, dt=0.02, until=None, dwell=None):
    """Run a layer at constant input (ideal kinematics); stop after `until` [m] of travel."""
    d = 1 if layer % 2 == 0 else -1
    plant.start_layer(layer, d)
    s = 0.0 if d > 0 else plant.length
    stop = plant.length if until is None else until
    while (d > 0 and s < stop) or (d < 0 and s > plant.length - stop):
        plant.step(dt, s, v_t, v_w, True)
        s = min(max(s + d * v_t * dt, 0.0), plant.length)
    if until is None:
        plant.end_layer()
        if dwell:
            plant.idle(dwell)
    return s


def cell_lengths(s):
    ds = np.diff(s).mean()
    c = np.full(len(s), ds)
    c[0] = c[-1] = 0.5 * ds
    return c


def mid_mean(s, values, lo=0.040, hi=0.070):
    m = (s > lo) & (s < hi)
    return float(values[m].mean())


@pytest.fixture(scope='module')
def quiet_build():
    """Five noise-free layers at u* with the in-process build driver."""
    plant = quiet_plant()
    return plant, run_open_loop_build(plant, SimRobot(), n_layers=5)


# --- protocol ---------------------------------------------------------------------------
def test_thin_wall_plant_follows_the_protocol():
    plant = ThinWallPlant()
    check_plant(plant)
    assert isinstance(plant, Plant)
    assert plant.length == pytest.approx(0.110)
    assert plant.max_substep == pytest.approx(0.02)


class _Good:
    length = 0.11
    layer = 0

    def reset(self, seed=None):
        pass

    def start_layer(self, layer, direction):
        pass

    def step(self, dt, s, torch_speed, wire_feed_rate, arc_on):
        pass

    def idle(self, dt):
        pass

    def end_layer(self):
        pass

    def surface(self, s):
        return 0.0, 0.0, 0.0

    def height_map(self):
        return np.zeros(2), np.zeros(2)

    def width_map(self):
        return np.zeros(2), np.zeros(2)

    def layer_height_maps(self):
        return []

    def layer_width_maps(self):
        return []

    def temperature_proxy(self, s_torch, direction):
        return 25.0


def _variant(**members):
    return type('Variant', (_Good,), members)()


@pytest.mark.parametrize('obj, needle', [
    (_variant(length='long'), "'length'"),
    (_variant(layer=1.5), "'layer'"),
    (_variant(length=-1.0), "'length'"),
    (_variant(idle=None), "'idle'"),
    (_variant(surface=3.0), "'surface'"),
    (_variant(step=lambda self, dt, s, v, w, arc: None), "'step'"),
    (_variant(start_layer=lambda self, layer: None), "'start_layer'"),
    (_variant(idle=lambda self, dt, extra: None), "'idle'"),
    (_variant(reset=lambda self, seed: None), "'reset'"),
])
def test_check_plant_names_the_bad_member(obj, needle):
    with pytest.raises(TypeError, match=needle):
        check_plant(obj)


def test_check_plant_accepts_a_minimal_plant_and_rejects_a_missing_attribute():
    check_plant(_Good())

    class NoLength:
        layer = 0
    with pytest.raises(TypeError, match="'length'"):
        check_plant(NoLength())


# --- presets ----------------------------------------------------------------------------
def test_yaml_preset_equals_built_in_defaults():
    path = preset_path()
    assert path.name == 'material_er316l.yaml'
    with open(path) as fh:
        data = yaml.safe_load(fh)
    assert set(data) == {f.name for f in dataclasses.fields(PlantParams)}
    assert load_preset() == PlantParams()
    assert load_preset('er316l') == PlantParams()
    assert load_preset(str(path)) == PlantParams()
    assert ThinWallPlant.from_preset(str(path)).params == PlantParams()


def test_preset_rejects_unknown_keys_wrong_types_and_ranges(tmp_path):
    with pytest.raises(ValueError, match="'band_dpth_m'.*allowed.*band_depth_m"):
        PlantParams.from_dict({'band_dpth_m': 0.007})
    with pytest.raises(ValueError, match=r"'emissivity'.*\[0, 1\]"):
        PlantParams.from_dict({'emissivity': 'high'})
    with pytest.raises(ValueError, match="'crater_depth'"):
        PlantParams.from_dict({'crater_depth': True})
    with pytest.raises(ValueError, match=r"'emissivity'.*outside.*\[0, 1\]"):
        PlantParams.from_dict({'emissivity': 1.5})
    with pytest.raises(ValueError, match="'ambient_c'"):
        PlantParams.from_dict({'ambient_c': float('nan')})
    assert PlantParams.from_dict({'ambient_c': 20}).ambient_c == 20.0
    default, (lo, hi), doc = PlantParams.describe()['emissivity']
    assert (default, lo, hi) == (0.6, 0.0, 1.0) and doc
    with pytest.raises(ValueError, match="'min_width_m'"):
        PlantParams(min_width_m=0.01, max_width_m=0.009)
    bad = tmp_path / 'bad.yaml'
    bad.write_text('arc_efficiency: 0.8\nwire_diamter_m: 0.0012\n')
    with pytest.raises(ValueError, match='wire_diamter_m'):
        load_preset(str(bad))
    with pytest.raises(FileNotFoundError):
        load_preset('no_such_material')


# --- mass conservation ------------------------------------------------------------------
def test_mid_wall_deposit_matches_the_wire_cross_section(quiet_build):
    plant, res = quiet_build
    p = plant.params
    s = res.s_grid
    area = p.deposition_efficiency * math.pi * p.wire_diameter_m ** 2 / 4 * V_W / V_T
    m = (s >= 0.010) & (s <= 0.100)
    c = cell_lengths(s)
    for dh, w in zip(res.layer_height_maps, res.layer_width_maps):
        dep = float((dh * w * c)[m].sum())
        expected = p.rectangle_fill * area * float(c[m].sum())
        assert dep == pytest.approx(expected, rel=0.01)
        # the thin-wall rectangle holds point by point once the hot start is over
        steady = (s >= 0.030) & (s <= 0.080)
        assert np.allclose(dh[steady] * w[steady], p.rectangle_fill * area, rtol=0.01)


def test_layer_volume_ledger_closes_and_matches_the_wire_fed():
    plant = ThinWallPlant()              # with process noise
    plant.reset(3)
    for layer in range(3):
        run_layer(plant, layer, dwell=45.0)
    s, _ = plant.height_map()
    c = cell_lengths(s)
    fill = plant.params.rectangle_fill
    eta = plant.params.deposition_efficiency
    for dh, w, vol in zip(plant.layer_height_maps(), plant.layer_width_maps(),
                          plant.layer_volumes()):
        in_map = float((dh * w * c).sum())
        assert in_map == pytest.approx(fill * vol['deposited_m3'], rel=1e-9)
        balance = (vol['melted_m3'] + vol['ignition_m3'] - vol['runoff_m3']
                   - vol['overflow_m3'])
        assert vol['deposited_m3'] == pytest.approx(balance, rel=1e-9)
        # hump and crater almost balance: the whole layer holds the wire fed while the
        # arc burned and the stick-out melted at arc on (the start deposit)
        held = eta * vol['wire_m3'] + plant.params.start_deposit_m3
        assert in_map == pytest.approx(fill * held, rel=0.01)
        assert vol['overflow_m3'] == 0.0


# --- calibration and steady response ----------------------------------------------------
def test_calibration_at_u_star_early_layers(quiet_build):
    _, res = quiet_build
    s = res.s_grid
    dh = np.mean([mid_mean(s, res.layer_height_maps[i]) for i in (2, 3, 4)])
    w = np.mean([mid_mean(s, res.layer_width_maps[i]) for i in (2, 3, 4)])
    print('\nsteady mid-wall at u*, layers 3-5: dh %.3f mm, w %.3f mm' % (dh * 1e3, w * 1e3))
    assert dh == pytest.approx(0.0018, rel=0.05)
    assert w == pytest.approx(0.0052, rel=0.05)


def _steady(plant0, v_t, v_w, layer=3):
    """Mid-wall steady (dh, w, camera) of layer `layer` at constant input, from a copy."""
    pl = copy.deepcopy(plant0)
    s = run_layer(pl, layer, v_t, v_w, until=0.060)
    d = 1 if layer % 2 == 0 else -1
    xs = [x if d > 0 else pl.length - x for x in np.linspace(0.045, 0.058, 8)]
    tops = np.array([pl.surface(x) for x in xs])
    return (float(np.mean(tops[:, 0] - tops[:, 2])), float(np.mean(tops[:, 1])),
            pl.temperature_proxy(s, d))


@pytest.fixture(scope='module')
def three_layers(quiet_build):
    plant = quiet_plant()
    run_open_loop_build(plant, SimRobot(), n_layers=3)
    return plant


def _fit(rows):
    x = np.array([[math.log(vt), math.log(vw), 1.0] for vt, vw, _, _ in rows])
    y = np.array([[math.log(dh), math.log(w)] for _, _, dh, w in rows])
    coef, *_ = np.linalg.lstsq(x, y, rcond=None)
    rms = np.sqrt(((x @ coef - y) ** 2).mean(axis=0))
    return coef, rms


def test_steady_response_is_a_power_law_with_316l_exponents(three_layers):
    v_ts = np.array([2.0, 4.0, 7.5, 11.0, 15.0]) * 1e-3
    v_ws = np.array([21.2, 42.3, 63.5, 84.7, 105.8]) * 1e-3
    rows = [(vt, vw) + _steady(three_layers, vt, vw)[:2] for vt in v_ts for vw in v_ws]
    coef, rms = _fit(rows)
    print('\nfull box:  dh ~ vT^%.3f vW^%.3f, w ~ vT^%.3f vW^%.3f (rms log %.3f, %.3f)'
          % (coef[0, 0], coef[1, 0], coef[0, 1], coef[1, 1], rms[0], rms[1]))
    assert -0.45 <= coef[0, 0] <= -0.2
    assert coef[0, 1] < 0.0 and coef[1, 0] > 0.0 and coef[1, 1] > 0.0
    assert rms.max() < 0.10
    # operating band (VPD within a factor 2.5 of u*): nearly an exact power law
    vpd0 = V_W / V_T
    band = [r for r in rows if 0.4 <= r[1] / r[0] / vpd0 <= 2.5]
    coef, rms = _fit(band)
    print('VPD band:  dh ~ vT^%.3f vW^%.3f, w ~ vT^%.3f vW^%.3f (rms log %.3f, %.3f)'
          % (coef[0, 0], coef[1, 0], coef[0, 1], coef[1, 1], rms[0], rms[1]))
    assert -0.45 <= coef[0, 0] <= -0.2
    assert coef[0, 1] < 0.0 and coef[1, 0] > 0.0 and coef[1, 1] > 0.0
    assert rms.max() < 0.03
    # mass conservation fixes the sums of the exponents
    assert coef[0, 0] + coef[0, 1] == pytest.approx(-1.0, abs=0.03)
    assert coef[1, 0] + coef[1, 1] == pytest.approx(1.0, abs=0.03)


def test_heat_input_per_length_grows_with_feed_and_falls_with_speed(three_layers):
    t_ref = _steady(three_layers, V_T, V_W)[2]
    assert _steady(three_layers, V_T, 0.080)[2] > t_ref + 50.0
    assert _steady(three_layers, 0.010, V_W)[2] < t_ref - 50.0


def test_hotter_pool_spreads_wider_and_lower_for_the_same_area(three_layers):
    # same VPD, so the same cross-section; the faster pair puts more heat per length
    # (arc power grows faster than linearly with the feed on the synergic line)
    dh1, w1, t1 = _steady(three_layers, 0.005, 0.0423)
    dh2, w2, t2 = _steady(three_layers, 0.010, 0.0847)
    assert t2 > t1
    assert w2 > w1 and dh2 < dh1
    assert dh1 * w1 == pytest.approx(dh2 * w2, rel=0.01)
    # preheat alone: the same input on a hotter wall (short dwell) spreads wider
    cold, hot = quiet_plant(), quiet_plant()
    for layer in range(3):
        run_layer(cold, layer, dwell=90.0)
        run_layer(hot, layer, dwell=5.0)
    a = _steady(cold, V_T, V_W)
    b = _steady(hot, V_T, V_W)
    assert b[1] > a[1] * 1.03 and b[0] < a[0] / 1.03


# --- thermal dynamics -------------------------------------------------------------------
def test_heat_accumulates_with_height_and_at_the_ends():
    plant = quiet_plant()
    interpass = []
    for layer in range(20):
        run_layer(plant, layer, dwell=45.0)
        s, T = plant.temperature_field()
        interpass.append(mid_mean(s, T))
    assert interpass[-1] > interpass[2] + 100.0
    assert np.all(np.diff(interpass[2:]) > -5.0)
    ends = np.r_[T[s < 0.005], T[s > 0.105]].mean()
    assert ends > interpass[-1] + 50.0


def test_wall_cools_toward_ambient_and_idle_is_cheap():
    plant = quiet_plant()
    run_layer(plant, 0)
    means = []
    t0 = time.perf_counter()
    for _ in range(10):
        plant.idle(45.0)
        means.append(plant.temperature_field()[1].mean())
    per_call = (time.perf_counter() - t0) / 10
    print('\nidle(45 s) takes %.2f ms' % (per_call * 1e3))
    assert np.all(np.diff(means) < 0.0)
    assert per_call < 0.05                    # generous: the machine may be loaded
    plant.idle(1e5)
    _, T = plant.temperature_field()
    assert np.all(np.abs(T - plant.params.ambient_c) < 1.0)
    # many small idle steps agree with one long one
    a, b = quiet_plant(), quiet_plant()
    run_layer(a, 0)
    run_layer(b, 0)
    a.idle(45.0)
    for _ in range(450):
        b.idle(0.1)
    excess = a.temperature_field()[1] - plant.params.ambient_c
    assert np.all(abs(a.temperature_field()[1] - b.temperature_field()[1]) < 0.05 * excess)


def test_bead_responds_through_pool_dynamics_not_instantly(three_layers):
    pl = copy.deepcopy(three_layers)
    s = run_layer(pl, 3, until=0.030)         # direction -1: torch at 80 mm
    d = -1
    samples = []
    for _ in range(60):                       # 6 s after a v_T step 7.5 -> 10 mm/s
        for _ in range(5):
            pl.step(0.02, s, 0.010, V_W, True)
            s += d * 0.010 * 0.02
        top, w, prev = pl.surface(s - d * 0.0005)
        samples.append((top - prev, w))
    dh = np.array(samples)[:, 0]
    w = np.array(samples)[:, 1]
    dh0, w0, _ = _steady(three_layers, V_T, V_W)
    dh_end, w_end = dh[-10:].mean(), w[-10:].mean()
    assert dh_end < dh0 and w_end < w0        # faster torch: lower and narrower
    # 0.1 s after the step the width has covered less than half of its change ...
    assert abs(w[0] - w_end) > 0.5 * abs(w0 - w_end)
    # ... and it settles within seconds, as does the height
    assert abs(w[40] - w_end) < 0.02 * w_end
    assert abs(dh[40] - dh_end) < 0.02 * dh_end
    # the height transient (fast pool, slower spreading) is no jump to its final value
    assert np.max(np.abs(dh[:10] - dh_end)) > 0.03 * dh_end


# --- arc start and end ------------------------------------------------------------------
def test_arc_start_hump_and_arc_end_crater(quiet_build):
    _, res = quiet_build
    s = res.s_grid
    for i in (2, 3, 4):
        rec = res.layers[i]
        dh = res.layer_height_maps[i]
        steady = mid_mean(s, dh)
        d_start = s if rec.direction > 0 else s[-1] - s      # distance from arc on
        start_point = d_start < 0.0006
        hump = (d_start > 0.003) & (d_start < 0.010)
        end = (s > 0.109) if rec.direction > 0 else (s < 0.001)
        # the start deposit at the arc-on point, then the hot-start hump, then the crater
        assert 1.3 < dh[start_point].mean() / steady < 1.8, dh[start_point].mean() / steady
        assert 0.08 < dh[hump].max() / steady - 1.0 < 0.35, dh[hump].max() / steady
        assert dh[end].mean() < 0.7 * steady
        # the hump is over after a few seconds of arc time
        t = rec.t
        later = (t > 3.0) & (t < 5.0)
        assert abs(np.median(rec.dh[later]) / steady - 1.0) < 0.08
        early = t < 1.0
        assert rec.dh[early].max() > 1.1 * steady


def test_back_and_forth_at_constant_input_balances_the_wall_ends():
    # the paper: the large deposit at arc on and the sharp drop at arc off balance out
    # with back and forth printing; after 25 layers at u* the outermost millimetre at each
    # end stands within 2 mm of the wall's body (40 mm high), not a cliff below it
    plant = ThinWallPlant()
    res = run_open_loop_build(plant, SimRobot(), n_layers=25, seed=0)
    s, h = res.s_grid, res.height_maps[-1]
    body = float(np.median(h[(s > 0.020) & (s < 0.090)]))
    for tip in (s <= 0.001, s >= s[-1] - 0.001):
        assert abs(h[tip].mean() - body) < 0.002, (h[tip].mean(), body)
    # without the start deposit the ends fall well below the body
    plant = ThinWallPlant(dataclasses.replace(PlantParams(), start_deposit_m3=0.0))
    res = run_open_loop_build(plant, SimRobot(), n_layers=25, seed=0)
    h = res.height_maps[-1]
    assert h[s <= 0.001].mean() < body - 0.004


def test_the_bead_is_laid_along_the_whole_path_the_torch_travelled():
    # a caller whose torch got further than torch_speed * dt (accelerating, or a lagging
    # speed reading) leaves no cell without deposit, and the mass stays where it was
    maps = []
    for said in (8.0 * V_T, V_T):       # the true speed, then one 8 times too low
        plant = quiet_plant(start_deposit_m3=0.0)
        plant.start_layer(0, 1)
        s = 0.0
        while s < 0.030:
            plant.step(0.02, s, said, V_W, True)
            s += 8.0 * V_T * 0.02
        plant.end_layer()
        maps.append(plant.layer_height_maps()[0])
    x = plant.height_map()[0]
    passed = (x > 0.002) & (x < 0.028)
    assert np.all(maps[1][passed] > 0.0)
    np.testing.assert_allclose(maps[1][passed], maps[0][passed], rtol=0.1)
    # the first cell, a half cell at the wall end, holds as much bead as its neighbours
    plant = quiet_plant(start_deposit_m3=0.0)
    res = run_open_loop_build(plant, SimRobot(), n_layers=1)   # the robot accelerates
    dh = res.layer_height_maps[0]
    assert dh[0] > 0.9 * dh[1:4].mean(), (dh[0], dh[1:4])


# --- noise and determinism --------------------------------------------------------------
def _noisy_layers(seed, n=2):
    plant = ThinWallPlant()
    plant.reset(seed)
    for layer in range(n):
        run_layer(plant, layer, dwell=45.0)
    return plant


def test_same_seed_is_bit_identical_and_seeds_differ():
    a, b, c = _noisy_layers(7), _noisy_layers(7), _noisy_layers(8)
    assert np.array_equal(a.height_map()[1], b.height_map()[1])
    assert np.array_equal(a.width_map()[1], b.width_map()[1])
    pairs = zip(a.layer_height_maps(), b.layer_height_maps())
    assert all(np.array_equal(x, y) for x, y in pairs)
    assert not np.array_equal(a.height_map()[1], c.height_map()[1])
    assert a.temperature_proxy(0.05, 1) == b.temperature_proxy(0.05, 1)


def test_process_noise_is_smooth_and_a_few_percent():
    plant = _noisy_layers(11, n=1)
    quiet = quiet_plant()
    run_layer(quiet, 0)
    s, w = plant.width_map()
    rel = (w / quiet.width_map()[1] - 1.0)[(s > 0.01) & (s < 0.1)]
    assert 0.005 < rel.std() < 0.05
    lag = 2                                   # 1 mm
    corr = np.corrcoef(rel[:-lag], rel[lag:])[0, 1]
    assert corr > 0.5


# --- surface, maps and the camera -------------------------------------------------------
def test_surface_ahead_behind_and_beyond_the_torch():
    plant = quiet_plant()
    run_layer(plant, 0, dwell=45.0)
    s0, h0 = plant.height_map()
    w0 = plant.width_map()[1]
    s = run_layer(plant, 1, until=0.050)      # direction -1: from L down to 0.060
    assert s == pytest.approx(0.060, abs=2e-4)
    top, w, prev = plant.surface(0.030)       # not reached yet
    assert top == pytest.approx(np.interp(0.030, s0, h0))
    assert prev == pytest.approx(top)
    assert w == pytest.approx(w0[np.argmin(abs(s0 - 0.030))])
    top, w, prev = plant.surface(0.080)       # laid in this layer
    assert prev == pytest.approx(np.interp(0.080, s0, h0))
    assert top - prev == pytest.approx(0.0018, rel=0.1)
    assert w == pytest.approx(0.0052, rel=0.1)
    assert plant.surface(-0.01) == (0.0, 0.0, 0.0)
    assert plant.surface(0.2) == (0.0, 0.0, 0.0)
    # height_map holds finished layers only; after end_layer the surface still shows
    # the top before the finished layer as previous top (scanner run-out)
    assert np.array_equal(plant.height_map()[1], h0)
    while s > 0.0:
        plant.step(0.1, s, V_T, V_W, True)
        s = max(s - 0.1 * V_T, 0.0)
    plant.end_layer()
    top, w, prev = plant.surface(0.080)
    assert prev == pytest.approx(np.interp(0.080, s0, h0))
    assert top == pytest.approx(np.interp(0.080, *plant.height_map()))
    assert len(plant.layer_height_maps()) == 2 == len(plant.layer_width_maps())


def test_temperature_proxy_reads_the_spot_behind_the_torch():
    plant = quiet_plant()
    s = run_layer(plant, 0, until=0.060)
    x, T = plant.temperature_field()
    behind = plant.temperature_proxy(s, 1)
    assert behind == pytest.approx(np.interp(s - 0.008, x, T), rel=0.02)
    assert behind > np.interp(s + 0.008, x, T) + 300.0
    assert 800.0 < behind < 2000.0
    assert plant.temperature_proxy(0.0, 1) == pytest.approx(T[0], rel=0.01)


# --- bounds -----------------------------------------------------------------------------
def test_arc_off_lays_nothing_and_bad_calls_are_refused():
    plant = quiet_plant()
    plant.start_layer(0, 1)
    for k in range(100):
        plant.step(0.1, k * 0.00075, V_T, V_W, False)
    plant.end_layer()
    assert not plant.layer_height_maps()[0].any()
    assert not plant.height_map()[1].any()
    with pytest.raises(ValueError):
        plant.step(0.1, 0.0, float('nan'), V_W, False)
    with pytest.raises(ValueError):
        plant.start_layer(1, 0)
    fresh = quiet_plant()
    with pytest.raises(RuntimeError):
        fresh.step(0.1, 0.0, V_T, V_W, True)


def test_torch_at_rest_deposit_is_capped():
    plant = quiet_plant()
    plant.start_layer(0, 1)
    for _ in range(100):                      # 10 s with the torch at rest, arc on
        plant.step(0.1, 0.05, 0.0, 0.1058, True)
    top, _, _ = plant.surface(0.05)
    assert top == 0.0                         # the pool holds it: nothing frozen yet
    s = 0.05
    for _ in range(20):
        plant.step(0.1, s, V_T, V_W, True)
        s += 0.1 * V_T
    plant.end_layer()
    dh = plant.layer_height_maps()[0]
    cap = plant.params.max_area_m2 * plant.params.rectangle_fill / plant.params.min_width_m
    assert np.all(np.isfinite(dh)) and dh.max() <= cap
    assert plant.layer_volumes()[0]['overflow_m3'] > 0.0


@settings(max_examples=8, deadline=None)
@given(st.lists(st.tuples(st.floats(0.0, 0.02), st.floats(0.0, 0.12), st.booleans()),
                min_size=5, max_size=40), st.integers(0, 2 ** 31 - 1))
def test_random_inputs_never_give_nan_or_negative_maps(inputs, seed):
    plant = ThinWallPlant()
    plant.reset(seed)
    for layer in range(2):
        d = 1 if layer == 0 else -1
        plant.start_layer(layer, d)
        s = 0.0 if d > 0 else plant.length
        for v_t, v_w, arc in inputs:
            plant.step(0.1, s, v_t, v_w, arc)
            s = min(max(s + d * v_t * 0.1, 0.0), plant.length)
            top, w, prev = plant.surface(s - d * 0.001)
            assert math.isfinite(top) and top >= prev >= 0.0 and w >= 0.0
            assert math.isfinite(plant.temperature_proxy(s, d))
        plant.end_layer()
        plant.idle(45.0)
    _, h = plant.height_map()
    assert np.all(np.isfinite(h)) and np.all(h >= 0.0)
    assert all(np.all(dh >= 0.0) for dh in plant.layer_height_maps())
    _, T = plant.temperature_field()
    assert np.all(T <= plant.params.max_temperature_c + 1e-9)
    assert np.all(T >= plant.params.ambient_c - 1e-6)

"""The plant panel (`core.panel`): seed -> plant is reproducible, every family appears, every
drawn value lies in its documented range, every drawn plant follows the protocol and lays a
thin wall at u*; and the third family (`core.rosenthal_plant`) behaves as its docstring says."""
import math

import numpy as np
import pytest
from scipy.special import k0

from waam_sim_hw.core.build import run_open_loop_build
from waam_sim_hw.core.panel import (draw_plant, FAMILIES, HELD_OUT_SEEDS, parse_seeds, RANGES,
                                    TRAINING_SEEDS, viable)
from waam_sim_hw.core.protocol import check_plant, load_plant
from waam_sim_hw.core.robot import SimRobot
from waam_sim_hw.core.rosenthal_plant import (rosenthal_rise, RosenthalParams,
                                              RosenthalWallPlant)


def _build(plant, layers=3, seed=0):
    run_open_loop_build(plant, SimRobot(), n_layers=layers, dwell=45.0, seed=seed)
    return plant


@pytest.mark.parametrize('seed', [0, 1, 2, 5, 1000, 1001, 1002])
def test_a_drawn_plant_is_in_range_follows_the_protocol_and_lays_a_wall(seed):
    p = draw_plant(seed)
    assert p.family == FAMILIES[seed % 3]
    check_plant(p.plant)
    assert set(p.values) == set(RANGES[p.family])
    for k, v in p.values.items():
        lo, hi = RANGES[p.family][k]
        assert lo <= v <= hi, (k, v)
    assert viable(p.plant) == ''


def test_the_same_seed_is_the_same_plant_and_other_seeds_differ():
    a, b, c = draw_plant(4), draw_plant(4), draw_plant(7)
    assert a.values == b.values and a.family == c.family and a.values != c.values
    ha = _build(a.plant, 2, seed=3).height_map()[1]
    hb = _build(b.plant, 2, seed=3).height_map()[1]
    assert np.array_equal(ha, hb)
    assert not set(TRAINING_SEEDS) & set(HELD_OUT_SEEDS) and len(HELD_OUT_SEEDS) >= 20


def test_panel_plants_load_by_name_and_bad_seeds_are_refused():
    plant = load_plant('panel:2')
    check_plant(plant)
    assert isinstance(plant, RosenthalWallPlant)
    for bad in ('panel:x', 'panel:-1'):
        with pytest.raises(ValueError):
            load_plant(bad)
    with pytest.raises(ValueError, match='preset'):
        load_plant('panel:1', 'material_er316l')
    assert parse_seeds('held-out') == list(HELD_OUT_SEEDS)
    assert parse_seeds('1, 4-6,4') == [1, 4, 5, 6]
    for bad in ('', 'a', '5-2', '-3', '2147483648'):
        with pytest.raises(ValueError):
            parse_seeds(bad)


def test_rosenthal_rise_is_the_thin_plate_solution():
    p = RosenthalParams()
    a = p.diffusivity
    q, v = 1600.0, 0.0075
    for xi in (-0.01, -0.003, 0.003, 0.02):
        u = v * abs(xi) / (2 * a)
        want = q / (2 * math.pi * p.conductivity_w_mk * p.thickness_m) \
            * math.exp(-v * xi / (2 * a)) * k0(u)
        assert rosenthal_rise(q, v, xi, abs(xi), p) == pytest.approx(want, rel=1e-9)
    # behind the arc it is hot, ahead of it (high Peclet number) nearly cold
    assert rosenthal_rise(q, v, -0.003, 0.003, p) > 20 * rosenthal_rise(q, v, 0.003, 0.003, p)


def test_rosenthal_plant_heat_builds_up_the_crater_lays_less_and_it_is_seeded():
    plant = _build(RosenthalWallPlant(), layers=5)
    s = plant.x
    mid = (s > 0.02) & (s < 0.09)
    widths = [float(np.mean(w[mid])) for w in plant.layer_width_maps()]
    assert np.mean(widths[-2:]) > 1.02 * widths[0]            # heat accumulates: wider
    assert plant.T_ip > 100.0
    dh0 = plant.layer_height_maps()[0]                        # layer 0 ends at s = L
    assert np.mean(dh0[s > 0.108]) < 0.85 * np.mean(dh0[mid])
    a = _build(RosenthalWallPlant(), 2, seed=1).height_map()[1]
    b = _build(RosenthalWallPlant(), 2, seed=1).height_map()[1]
    c = _build(RosenthalWallPlant(), 2, seed=2).height_map()[1]
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    # nothing builds with the torch at rest; the dwell cools the wall
    p = RosenthalWallPlant()
    p.start_layer(0, 1)
    for _ in range(200):
        p.step(0.02, 0.0, 0.0, 0.0635, True)
    p.end_layer()
    assert np.all(p.height_map()[1] == 0.0) and p.T_ip > 30.0
    hot = p.T_ip
    p.idle(60.0)
    assert p.T_ip < hot


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_beyond_the_wall_ends_every_family_shows_no_wall(seed):
    """The plant protocol: surface(s) is (0, 0, 0) for s < 0 and s > L (the scanner looks
    past the end during the run-out; an end cell repeated there read as a tower)."""
    plant = draw_plant(seed).plant
    plant.reset(0)
    plant.start_layer(0, 1)
    for k in range(100):
        plant.step(0.02, k * 0.02 * 0.0075, 0.0075, 0.0635, True)
    plant.end_layer()
    for s in (-0.002, -1e-6, plant.length + 1e-6, plant.length + 0.018):
        assert plant.surface(s) == (0.0, 0.0, 0.0), (draw_plant(seed).family, s)
    assert plant.surface(0.0)[0] > 0.0 and plant.surface(0.005)[1] > 0.0


def test_a_plant_that_answers_the_inputs_against_the_process_is_turned_away():
    # a width that follows the pool's temperature rise steeply grows faster than the
    # cross-section: the layer falls with more wire
    bad = RosenthalWallPlant(RosenthalParams().replace(width_temperature_exponent=1.0))
    why = viable(bad)
    assert 'against the process' in why and 'd dh / d v_W <= 0' in why, why
    assert viable(RosenthalWallPlant()) == ''


def test_the_cap_top_rises_by_the_area_over_the_width_on_a_layer_as_wide():
    from waam_sim_hw.core.rosenthal_plant import cap_top_rise
    area, c = 9.2e-6, 0.25
    assert cap_top_rise(area, 0.005, 0.005, c) == pytest.approx(area / 0.005, rel=1e-12)
    # the section between the two profiles, integrated numerically, is the area
    for w, wb in ((0.006, 0.005), (0.0045, 0.0055)):
        dh = float(cap_top_rise(area, w, wb, c))
        y = np.linspace(-max(w, wb) / 2, max(w, wb) / 2, 200001)
        old = np.where(np.abs(y) <= wb / 2, c * wb * (1 - (2 * y / wb) ** 2), 0.0)
        new = np.where(np.abs(y) <= w / 2, dh - c * (w - wb) + c * w * (1 - (2 * y / w) ** 2),
                       0.0)
        section = np.where(np.abs(y) <= w / 2, new - old, 0.0)
        assert np.trapezoid(section, y) == pytest.approx(area, rel=1e-4)
    # a wider bead rises less, a narrower one more
    assert cap_top_rise(area, 0.006, 0.005, c) < area / 0.006
    assert cap_top_rise(area, 0.0045, 0.0055, c) > area / 0.0045

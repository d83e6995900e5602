"""The second plant (`core.fd_plant`): it follows the protocol, runs in the cell by name, is
seeded, and behaves as its docstring says: heat builds up over the layers and widens the
bead, the hot variant more; the arc start and the crater lay less; at rest nothing builds."""
import numpy as np
import pytest

from waam_sim_hw.core.build import run_open_loop_build
from waam_sim_hw.core.fd_plant import FdWallPlant, FdWallPlantHot
from waam_sim_hw.core.protocol import check_plant, load_plant, Plant
from waam_sim_hw.core.robot import SimRobot


def _build(plant, layers=4, seed=0):
    run_open_loop_build(plant, SimRobot(), n_layers=layers, dwell=45.0, seed=seed)
    return plant


def test_follows_the_protocol_and_loads_by_name():
    for name in ('FdWallPlant', 'FdWallPlantHot'):
        plant = load_plant('waam_sim_hw.core.fd_plant:%s' % name)
        check_plant(plant)
        assert isinstance(plant, Plant)
    with pytest.raises(ValueError, match='heat_retention'):
        FdWallPlant(heat_retention=0.0)


def test_heat_builds_up_and_widens_the_bead_hot_variant_more():
    plant = _build(FdWallPlant())
    s = plant.x
    mid = (s > 0.02) & (s < 0.09)
    widths = [float(np.mean(w[mid])) for w in plant.layer_width_maps()]
    dhs = [float(np.mean(h[mid])) for h in plant.layer_height_maps()]
    assert len(widths) == 4 and all(b > a for a, b in zip(widths, widths[1:]))
    # every point of every layer is laid (the torch waits at rest at each start)
    assert all(np.all(w > 0.0) and np.all(np.isfinite(w)) for w in plant.layer_width_maps())
    assert all(b < a for a, b in zip(dhs, dhs[1:]))       # the same area, wider: lower
    assert 0.0035 < widths[0] < 0.0055 and 0.0012 < dhs[-1] < 0.0025
    hot = _build(FdWallPlantHot())
    assert np.mean(hot.layer_width_maps()[-1][mid]) > widths[-1] + 0.0003


def test_the_crater_lays_less_and_a_moving_arc_start_lays_less_at_first():
    plant = _build(FdWallPlant(), layers=1)
    dh = plant.layer_height_maps()[0]
    s = plant.x
    middle = float(np.mean(dh[(s > 0.03) & (s < 0.08)]))
    assert np.mean(dh[(s > 0.1085)]) < 0.85 * middle                  # crater (s = L)
    # an arc struck on the move: the pool is not yet full over the first 0.3 s
    plant = FdWallPlant()
    plant.start_layer(0, 1)
    for k in range(100):
        plant.step(0.02, 0.0075 * 0.02 * k, 0.0075, 0.0635, True)
    plant.end_layer()
    area = plant.layer_area_maps()[0]          # the deposit (a cold start is also narrower)
    assert np.mean(area[s < 0.0015]) < 0.8 * np.mean(area[(s > 0.008) & (s < 0.014)])


def test_seeded_and_nothing_builds_at_rest():
    a = _build(FdWallPlant(), layers=2, seed=3).height_map()[1]
    b = _build(FdWallPlant(), layers=2, seed=3).height_map()[1]
    c = _build(FdWallPlant(), layers=2, seed=4).height_map()[1]
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    plant = FdWallPlant()
    plant.start_layer(0, 1)
    for _ in range(500):                              # 10 s of arc with the torch at rest
        plant.step(0.02, 0.0, 0.0, 0.0635, True)
    plant.end_layer()
    assert np.all(plant.height_map()[1] == 0.0)
    assert plant.temperature_proxy(0.0, 1) > 100.0    # it still heats the wall

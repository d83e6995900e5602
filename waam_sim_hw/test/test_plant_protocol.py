"""Any class that follows the plant protocol works, and one that does not is refused by name."""
import os
import sys

import numpy as np
import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

from waam_sim_hw.core.build import run_open_loop_build  # noqa: E402
from waam_sim_hw.core.protocol import check_plant, Plant  # noqa: E402
from waam_sim_hw.core.robot import SimRobot  # noqa: E402


def test_simple_plant_follows_the_protocol_and_builds():
    from simple_plant import SimplePlant
    plant = SimplePlant()
    check_plant(plant)
    assert isinstance(plant, Plant)
    result = run_open_loop_build(plant, SimRobot(), n_layers=3, dwell=1.0)
    s, h = plant.height_map()
    mid = (s > 0.01) & (s < 0.1)
    assert np.allclose(h[mid], 3 * 0.0018, rtol=0.05)
    stats = result.layer_stats()
    assert list(stats.layer) == [0, 1, 2]
    assert np.all(np.isfinite(stats.height_sd))


def test_broken_plant_is_refused_naming_the_member():
    from simple_plant import BrokenPlant
    with pytest.raises(TypeError, match='surface'):
        check_plant(BrokenPlant())


def test_cell_sim_loads_a_plant_by_module_and_class():
    pytest.importorskip('rclpy')
    from waam_common.params import ParameterError
    from waam_sim_hw.cell_sim import load_plant
    plant = load_plant('simple_plant:SimplePlant', '')
    assert type(plant).__name__ == 'SimplePlant'
    with pytest.raises(ParameterError, match="parameter 'plant'.*surface"):
        load_plant('simple_plant:BrokenPlant', '')
    with pytest.raises(ParameterError, match='module:Class'):
        load_plant('simple_plant', '')
    with pytest.raises(ParameterError, match='cannot load'):
        load_plant('no_such_module:Plant', '')

"""The rules of a layer plan that both sides of the graph apply, each in its own ROS-free
core (the cell is replaceable, so the simulator does not import the controller): the
controller side (`waam_controller.core.ends`, `.interpass`) and the cell side
(`waam_sim_hw.core.plans`, `.build`) must read a plan the same way; and the process's
sensitivity signs, which the panel's plants must show (`waam_sim_hw.core.panel`) and the
models are judged by (`waam_model.core.analysis`)."""
import math

import pytest

import numpy as np

from waam_controller.core import ends, interpass
from waam_model.core import analysis
from waam_sim_hw.core import build, panel, plans

FILLS = [(0.0, float('nan')), (0.0, 0.5), (1.5, 0.8), (10.0, 1.0), (10.0001, 0.5),
         (-0.1, 0.5), (1.0, -0.01), (1.0, 1.01), (1.0, float('nan')), (float('nan'), 0.5),
         (float('inf'), 0.5), (3.0, float('inf')), (1e-12, 0.0)]


@pytest.mark.parametrize('t_cf, ratio', FILLS)
def test_the_cell_and_the_controller_take_the_same_crater_fills(t_cf, ratio):
    cell = plans.crater_fill_problem(t_cf, ratio)
    controller = ends.check_crater_fill(t_cf, ratio)
    assert bool(cell) == bool(controller), (cell, controller)
    if cell:
        assert cell == controller


def test_the_limits_and_the_interpass_step_are_the_same_numbers():
    assert plans.MAX_CRATER_FILL_S == ends.MAX_CRATER_FILL_TIME
    assert plans.MAX_INTERPASS_TEMPERATURE == interpass.MAX_TEMPERATURE
    assert build.INTERPASS_STEP_S == interpass.STEP_S
    assert all(math.isfinite(v) and v > 0 for v in (plans.MAX_CRATER_FILL_S,
                                                    build.INTERPASS_STEP_S))


def test_the_panel_and_the_models_take_the_same_process_signs():
    assert np.array_equal(panel.PROCESS_SIGNS, analysis.PRIOR_SIGNS)
    assert tuple(panel._ENTRY_NAMES) == tuple(analysis.SENSITIVITY_NAMES)


def test_the_in_process_run_out_is_the_robot_programs():
    """The in-process build cools the wall over the run-out the robot program drives
    (robot_streaming.yaml: runout_length at runout_speed) before the dwell."""
    import yaml
    from pathlib import Path
    cfg = yaml.safe_load((Path(__file__).resolve().parents[1] / 'waam_sim_hw' / 'config'
                          / 'robot_streaming.yaml').read_text())
    p = next(iter(cfg.values()))['ros__parameters']
    assert build.RUNOUT_TIME_S == pytest.approx(p['runout_length'] / p['runout_speed'],
                                                rel=1e-12)


def test_the_run_out_cools_the_wall_before_the_next_layer():
    from waam_sim_hw.core.plant import ThinWallPlant
    from waam_sim_hw.core.robot import SimRobot
    runs = [build.run_open_loop_build(ThinWallPlant(), SimRobot(), n_layers=2, dwell=5.0,
                                      runout_time=t) for t in (0.0, build.RUNOUT_TIME_S)]
    assert runs[1].sim_time == pytest.approx(runs[0].sim_time + 2 * build.RUNOUT_TIME_S)
    # a cooler wall under layer 2: its bead differs, layer 1 is the same
    assert np.array_equal(runs[0].layer_height_maps[0], runs[1].layer_height_maps[0])
    assert not np.array_equal(runs[0].layer_height_maps[1], runs[1].layer_height_maps[1])
    with pytest.raises(ValueError, match='runout_time'):
        build.run_open_loop_build(ThinWallPlant(), SimRobot(), n_layers=1, runout_time=-1.0)

"""
ROS-free core of the simulated WAAM cell (SI units).

`plant` (ThinWallPlant, the process physics), `presets` (PlantParams, YAML presets),
`protocol` (the Plant protocol and check_plant), `robot` (SimRobot kinematics), `feeder`
(wire feeder limits) and `build` (in-process open-loop builds: import it directly, it is
also the `python -m waam_sim_hw.core.build` entry point).
"""
from waam_sim_hw.core.plant import ThinWallPlant
from waam_sim_hw.core.presets import load_preset, PlantParams
from waam_sim_hw.core.protocol import check_plant, Plant
from waam_sim_hw.core.robot import RobotParams, SimRobot

__all__ = [
    'check_plant', 'load_preset', 'Plant', 'PlantParams', 'RobotParams', 'SimRobot',
    'ThinWallPlant',
]

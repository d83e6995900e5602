"""Input programs of a data-collection campaign (the paper's Section IV.B), no ROS.

Thin walls at `n_levels` wire feed rates spread over the operating box; each wall is one
volume-per-distance group: its torch speed varies within every layer around
v_W / VPD_wall by steps and ramps that excite the bead dynamics. The paper keeps v_W
constant per wall; we add small v_W steps within some layers (`feed_step`), because a
model that never saw v_W move within a layer cannot know its dynamic response (its
Jacobian column for v_W is what the controller uses).

`run_in_process` runs the same programs on the plant in process (no ROS, no scanner):
seconds per wall instead of minutes, so a campaign of tall walls, whose later layers see
the heat that accumulates over a build, is affordable on a laptop.
"""
from dataclasses import dataclass
from typing import Callable, List, Optional

import numpy as np

from waam_controller.core.targets import layer_direction

VPD_NOMINAL = 0.0635 / 0.0075  # v_W / v_T at u*


@dataclass
class LayerProgram:
    layer: int
    fraction: np.ndarray       # 1, 0 .. 1 along the layer in the travel direction
    torch_speed: np.ndarray    # m/s
    wire_feed_rate: np.ndarray  # m/s


@dataclass
class WallProgram:
    wall: int
    wire_feed_rate: float      # m/s, the wall's level
    vpd: float                 # 1, the wall's volume-per-distance group centre
    layers: List[LayerProgram]

    @property
    def build_id(self) -> str:
        return 'wall%02d-vw%05.1f-vpd%04.1f' % (self.wall, self.wire_feed_rate * 1e3, self.vpd)

    def arrays(self):
        """Concatenated (layer, fraction, v_T, v_W) arrays as the BuildPart goal takes them."""
        return (np.concatenate([np.full(p.fraction.size, p.layer) for p in self.layers]),
                np.concatenate([p.fraction for p in self.layers]),
                np.concatenate([p.torch_speed for p in self.layers]),
                np.concatenate([p.wire_feed_rate for p in self.layers]))


def campaign(n_levels: int = 21, n_layers: int = 3, seed: int = 0, length: float = 0.110,
             v_t_range=(0.002, 0.015), v_w_range=(0.0212, 0.1058), vpd_spread: float = 0.6,
             step_spread: float = 0.45, segment=(0.008, 0.025),
             feed_step: float = 0.1) -> List[WallProgram]:
    """The walls of a campaign, seeded. Speeds in m/s, lengths in m."""
    rng = np.random.default_rng(seed)
    levels = np.linspace(v_w_range[0], v_w_range[1], n_levels)
    walls = []
    for j, v_w in enumerate(levels):
        vpd = VPD_NOMINAL * float(np.exp(rng.uniform(-vpd_spread, vpd_spread)))
        v_t0 = float(np.clip(v_w / vpd, *v_t_range))
        vpd = v_w / v_t0
        layers = []
        for i in range(n_layers):
            f, v_t, v_wl = [0.0], [v_t0], [v_w]
            while f[-1] < 1.0:
                f_next = min(1.0, f[-1] + rng.uniform(*segment) / length)
                level = float(np.clip(v_t0 * np.exp(rng.uniform(-step_spread, step_spread)),
                                      *v_t_range))
                feed = v_w
                if i % 2 == 1 and rng.random() < 0.5:
                    feed = float(np.clip(v_w * (1 + rng.uniform(-feed_step, feed_step)),
                                         *v_w_range))
                if rng.random() < 0.5:   # a step: jump, then hold
                    f += [f[-1], f_next]
                    v_t += [level, level]
                    v_wl += [feed, feed]
                else:                    # a ramp to the new level
                    f += [f_next]
                    v_t += [level]
                    v_wl += [feed]
            layers.append(LayerProgram(i, np.array(f), np.array(v_t), np.array(v_wl)))
        walls.append(WallProgram(j, float(v_w), float(vpd), layers))
    return walls


def program_input(program: LayerProgram, direction: int, length: float):
    """The input function of one layer: (v_T, v_W) at torch position s [m]."""
    def inputs(s: float):
        f = s / length if direction > 0 else (length - s) / length
        return (float(np.interp(f, program.fraction, program.torch_speed)),
                float(np.interp(f, program.fraction, program.wire_feed_rate)))
    return inputs


def run_in_process(walls: List[WallProgram], dwell: float = 45.0, seed: int = 0,
                   plant_factory: Optional[Callable] = None,
                   progress: Optional[Callable] = None) -> list:
    """Build every wall of a campaign on the in-process plant; its layers as sequences.

    Each wall starts on a fresh plant (reset with `seed` + the wall index) and is built
    back and forth with the wall's programs and `dwell` s between layers. A layer's
    sequence holds, for every control period, the torch position at its end, the inputs
    applied and the bead the plant laid there (its final dh(s), w(s) maps sampled at
    that position): the data a scanner records, without its noise, dropouts or
    trailing offset. Returns `waam_model.core.dataset.Sequence` objects, build id
    `WallProgram.build_id`. `progress(wall, sequences)` is called after each wall.

    Unlike the graph campaign (`ProgramStrategy` in the geometry controller), the inputs
    are applied as programmed, without the controller's rate limits, and read at the
    position where the period starts: in the 12-layer campaign of the shipped model 0.67 %
    of the periods step v_T by more than 2 mm/s (at most 8 mm/s) and 0.18 % step v_W by
    more than 4.23 mm/s.
    """
    from waam_model.core.dataset import Sequence
    from waam_sim_hw.core.build import run_open_loop_build
    from waam_sim_hw.core.plant import ThinWallPlant
    from waam_sim_hw.core.robot import RobotParams, SimRobot

    out = []
    for w in walls:
        plant = plant_factory() if plant_factory is not None else ThinWallPlant.from_preset(None)
        length = float(plant.length)
        fns = [program_input(p, layer_direction(i), length)
               for i, p in enumerate(w.layers)]
        res = run_open_loop_build(plant, SimRobot(RobotParams(length=length)),
                                  n_layers=len(w.layers), dwell=dwell, seed=seed + w.wall,
                                  input_fn=lambda layer, k, s: fns[layer](s))
        seqs = []
        for rec, dh_map, w_map in zip(res.layers, res.layer_height_maps,
                                      res.layer_width_maps):
            y = np.stack([np.interp(rec.s, res.s_grid, dh_map),
                          np.interp(rec.s, res.s_grid, w_map)], axis=1)
            seqs.append(Sequence(w.build_id, rec.layer, rec.direction, rec.s,
                                 np.stack([rec.v_T, rec.v_W], axis=1), y,
                                 {'temperature': rec.temperature}))
        out.extend(seqs)
        if progress is not None:
            progress(w, seqs)
    return out

"""Input programs of a data-collection campaign (the paper's Section IV.B), no ROS.

Thin walls at `n_levels` wire feed rates spread over the operating box; each wall is one
volume-per-distance group: its torch speed varies within every layer around
v_W / VPD_wall by steps and ramps that excite the bead dynamics. The paper keeps v_W
constant per wall; we add small v_W steps within some layers (`feed_step`), because a
model that never saw v_W move within a layer cannot know its dynamic response (its
Jacobian column for v_W is what the controller uses).
"""
from dataclasses import dataclass
from typing import List

import numpy as np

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

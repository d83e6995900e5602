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

"""A second thin-wall plant, with other physics than `plant.ThinWallPlant`, to check that
what the controller learns on one plant is not tuned to it.

`FdWallPlant` (`--plant waam_sim_hw.core.fd_plant:FdWallPlant`; `FdWallPlantHot` sheds heat
half as fast):

- **Heat:** an explicit 1-D finite-difference temperature of the wall top along the path
  (conduction along it, insulated at both ends, so the ends run hot), losing heat to a
  lumped base whose temperature rises with the build; the arc brings a gaussian heat flux
  with power proportional to v_W^1.3.
- **Bead:** the melted wire makes a cross-section A = 0.98 pi r^2 v_W / v_T; the width is
  5.2 mm sqrt(A / A*) times (1 + 0.45 (T - 700 degC) / 700 degC) at the local temperature,
  with a spatially correlated noise of 3 %, and dh = A / w.
- **Arc start and crater:** the pool reaches its full deposit in about 0.3 s after arc on
  (30 % at first; a torch that waits at rest for the arc starts with it full); within 4 mm
  of the path end the crater takes up to 30 % of the bead.
- **Flow:** the pool fills a low spot of the previous layer by 30 % of its depth below the
  mean within 5 mm.
- **At rest (crater fill):** with the torch slower than 0.5 mm/s (a step covers less than
  a grid point) no bead trails a moving pool, so the point-wise bead above does not
  apply, but the wire still melts at 0.98 pi r^2 v_W (times the fill) and freezes where
  the arc stands. After the first 0.1 s of the stop (the standing pool swells; that melt
  spills as before) it builds a mound on the bead laid behind the torch (`wall_maps`:
  weight (1 - d / l)^2, l = sqrt(3 V / 3 mm) for the volume V of the mound, at least the
  crater length, longer where a point would pass the 60 mm^2 cap), so a crater fill
  (torch held at the path end, arc on) raises and widens the wall end instead of
  spilling. Each point's cross-section A grows by its share, its width follows the width
  law above, w ~ A^0.5, at the temperature of the last step on the move (under a standing
  arc the wall top climbs to 1800 degC, beyond the law's range), dh = A / w plus the flow
  term laid with the bead (never below the bead's); the crater takes its share of the
  mound as of the bead. A torch that has laid nothing since arc on (the arc start) still
  lets the wire spill: the pool fills as above.
- **Ledger:** `layer_volumes()` closes each layer's balance melted + ignition - runoff -
  overflow = deposited over the cross-sections laid (`wall_maps.WallMaps.layer_volumes`).

SI units, degC; the plant protocol of `protocol.py`.
"""
from dataclasses import dataclass, fields
import math

import numpy as np

from waam_sim_hw.core.wall_maps import WallMaps

#: m, spacing of the temperature and height grids
DX = 0.0005
#: m^2/s, conduction along the wall top
DIFFUSIVITY = 8e-6
#: 1/s, loss of the wall top to the base
TOP_LOSS = 0.035
#: 1/s, heat the base takes from the top, and its loss to the table
BASE_GAIN, BASE_LOSS = 0.0045, 0.004
#: degC/s per W of arc power at the torch (peak of the gaussian, sigma 3 mm)
HEAT_PER_WATT = 0.35 / 1.1
AMBIENT_C = 25.0
MAX_C = 1800.0
#: m, wire radius; share of the wire melted into the bead
WIRE_RADIUS, MELT_SHARE = 0.0006, 0.98
#: m^2, the bead's reference cross-section A* and the cap of a point's cross-section
REF_AREA, MAX_AREA = 9.38e-6, 6e-5
#: m, clamps of the bead width
MIN_WIDTH, MAX_WIDTH = 0.002, 0.012


@dataclass(frozen=True)
class FdParams:
    """The constants of `FdWallPlant` (SI units, degC); the defaults are the module's."""

    diffusivity: float = DIFFUSIVITY          # m^2/s, conduction along the wall top
    top_loss: float = TOP_LOSS                # 1/s, wall top to the base
    base_gain: float = BASE_GAIN              # 1/s, heat the base takes from the top
    base_loss: float = BASE_LOSS              # 1/s, base to the table
    heat_per_watt: float = HEAT_PER_WATT      # degC/s per W at the torch (gaussian peak)
    power_ref_w: float = 2000.0               # W, arc power at v_W = 63.5 mm/s
    power_exponent: float = 1.3               # P ~ v_W ** exponent
    heat_sigma_m: float = 0.003               # m, SD of the gaussian heat flux
    fill_start: float = 0.3                   # share of the deposit at arc on
    fill_time_s: float = 0.3                  # s, time to the full deposit after arc on
    crater_length_m: float = 0.004            # m, crater before the path end
    crater_loss: float = 0.3                  # share of the bead the crater takes at the end
    ref_width_m: float = 0.0052               # m, width at A* = 9.38 mm^2 and 700 degC
    width_area_exponent: float = 0.5          # w ~ A ** exponent
    width_temperature_gain: float = 0.45      # relative width per 700 degC above 700 degC
    flow_fill: float = 0.3                    # share of a low spot's depth the pool fills
    noise_std: float = 0.03                   # relative SD of the width noise
    ambient_c: float = AMBIENT_C

    def replace(self, **changes) -> 'FdParams':
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        unknown = sorted(set(changes) - set(values))
        if unknown:
            raise ValueError('FdParams has no field %s' % ', '.join(unknown))
        values.update(changes)
        return FdParams(**values)


class FdWallPlant(WallMaps):
    """A thin wall on a finite-difference thermal field (module docstring)."""

    length = 0.110

    def __init__(self, heat_retention: float = 1.0, params: FdParams = None):
        if not (isinstance(heat_retention, (int, float)) and 0.2 <= heat_retention <= 5.0):
            raise ValueError('FdWallPlant heat_retention %r is invalid; allowed: [0.2, 5]'
                             % (heat_retention,))
        self.p = params if params is not None else FdParams()
        self.x = np.arange(0.0, self.length + 1e-12, DX)
        self.retention = float(heat_retention)
        self.reset()

    def reset(self, seed=None) -> None:
        self.rng = np.random.default_rng(seed)
        self.layer = 0
        self.direction = 1
        self.T = np.full(self.x.size, self.p.ambient_c)
        self.T_base = self.p.ambient_c
        self._reset_maps()
        self._noise = 0.0
        self._t_arc = 0.0
        self._local_moving = self.p.ambient_c

    # --- heat ---------------------------------------------------------------------------
    def _conduct(self, dt: float, q=None) -> None:
        p = self.p
        n = max(1, int(math.ceil(dt / (0.4 * DX ** 2 / p.diffusivity))))
        h = dt / n
        loss = p.top_loss / self.retention
        lap = np.empty_like(self.T)
        for _ in range(n):
            lap[1:-1] = self.T[2:] - 2.0 * self.T[1:-1] + self.T[:-2]
            lap[0] = self.T[1] - self.T[0]
            lap[-1] = self.T[-2] - self.T[-1]
            self.T += h * (p.diffusivity * lap / DX ** 2 - loss * (self.T - self.T_base))
            if q is not None:
                self.T += h * q
            gain = p.base_gain * self.retention * float(np.mean(self.T - self.T_base))
            self.T_base += h * (gain - p.base_loss / self.retention
                                * (self.T_base - p.ambient_c))
        np.minimum(self.T, MAX_C, out=self.T)

    # --- the protocol -------------------------------------------------------------------
    def start_layer(self, layer: int, direction: int) -> None:
        self.layer = int(layer)
        self.direction = 1 if direction >= 0 else -1
        self._open_maps()
        self._t_arc = 0.0

    def step(self, dt: float, s: float, torch_speed: float, wire_feed_rate: float,
             arc_on: bool) -> None:
        s = min(max(float(s), 0.0), self.length)
        if not arc_on or not self._open:
            self._conduct(dt)
            self._t_arc = 0.0
            self._last_s = None
            self._end_rest()
            return
        p = self.p
        feed = max(float(wire_feed_rate), 0.0)
        power = p.power_ref_w * (feed / 0.0635) ** p.power_exponent
        self._conduct(dt, p.heat_per_watt * power
                      * np.exp(-0.5 * ((self.x - s) / p.heat_sigma_m) ** 2))
        self._t_arc += dt
        self._ledger['wire'] += math.pi * WIRE_RADIUS ** 2 * feed * dt
        fill = 1.0 - (1.0 - p.fill_start) * math.exp(-self._t_arc / p.fill_time_s)
        i = int(round(s / DX))
        local = float(self.T[max(0, i - 6):i + 7].mean())
        if torch_speed < 5e-4:
            # at rest: a mound behind the torch (module docstring); the first step on the
            # move lays the point it starts from
            # the width law at the temperature of the last step on the move (under a
            # standing arc the wall top climbs to MAX_C, beyond the law's range)
            hot = self._local_moving
            coef = p.ref_width_m * (1.0 + p.width_temperature_gain * (hot - 700.0) / 700.0) \
                * (1.0 + self._noise) / REF_AREA ** p.width_area_exponent
            melt = MELT_SHARE * math.pi * WIRE_RADIUS ** 2 * feed * fill * dt
            self._rest_melt(s, dt, melt, coef, p.width_area_exponent, MIN_WIDTH, MAX_WIDTH,
                            p.crater_length_m, MAX_AREA)
            return
        melted = MELT_SHARE * math.pi * WIRE_RADIUS ** 2 * feed * fill / float(torch_speed)
        area = min(melted, MAX_AREA)
        capped = area
        to_end = (self.length - s) if self.direction > 0 else s
        if to_end < p.crater_length_m:
            area *= 1.0 - p.crater_loss + p.crater_loss * to_end / p.crater_length_m
        self._noise = 0.9 * self._noise + 0.1 * float(self.rng.normal(0.0, p.noise_std))
        ratio = area / REF_AREA
        grow = math.sqrt(ratio) if p.width_area_exponent == 0.5 else \
            ratio ** p.width_area_exponent
        w = p.ref_width_m * grow * (
            1.0 + p.width_temperature_gain * (local - 700.0) / 700.0)
        w = min(max(w * (1.0 + self._noise), MIN_WIDTH), MAX_WIDTH)
        self._local_moving = local
        j0, j1 = max(0, i - 10), min(self.x.size, i + 11)
        dh = area / w + p.flow_fill * max(0.0, float(self._prev[j0:j1].mean())
                                          - float(self._prev[i]))
        self._lay(s, i, dh, w, area, melted, overflow=melted - capped)

    def _crater_keep(self, x: np.ndarray) -> np.ndarray:
        """Share of the bead (and mound) the crater leaves at the points x [m]."""
        p = self.p
        to_end = (self.length - x) if self.direction > 0 else x
        return np.where(to_end < p.crater_length_m, 1.0 - p.crater_loss
                        + p.crater_loss * to_end / p.crater_length_m, 1.0)

    def _mound_dh(self, idx, area, w, area0, w0, dh0) -> np.ndarray:
        """dh = A / w with the flow term the bead was laid with, not below the bead's."""
        with np.errstate(divide='ignore', invalid='ignore'):
            dh = np.where(area0 > 0.0, dh0 + area / w - area0 / w0, area / w)
        return np.maximum(dh, np.nan_to_num(dh0))

    def idle(self, dt: float) -> None:
        t = 0.0
        while t < dt:
            h = min(1.0, dt - t)
            self._conduct(h)
            t += h

    def end_layer(self) -> None:
        self._close_maps()

    def temperature_proxy(self, s_torch: float, direction: int) -> float:
        s = min(max(float(s_torch) - (1 if direction >= 0 else -1) * 0.01, 0.0), self.length)
        return float(self.T[int(round(s / DX))])


class FdWallPlantHot(FdWallPlant):
    """`FdWallPlant` on a cell that sheds heat half as fast."""

    def __init__(self):
        super().__init__(heat_retention=2.0)

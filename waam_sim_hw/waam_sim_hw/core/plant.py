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

"""
Reduced-order process plant of a thin WAAM wall (single bead per layer, back and forth).

Public API in SI units (m, m/s, s, degC); the internals work in mm, s, J, W and degC.

Model (all constants in `PlantParams`):

* Thermal field. T(s) is the temperature of a lumped top band of the wall (depth
  `band_depth_m`, thickness `band_width_m`) on a grid along the path (`grid_spacing_m`,
  half cells at the ends, insulated ends). The arc heats it with a gaussian flux of power
  `arc_efficiency * P(v_W)`, P = `arc_power_ref_w` * (v_W / v_W,ref) ** `arc_power_exponent`
  (synergic line: power follows the wire feed). Heat conducts along s and leaves the band
  (a) down the wall, modelled as a fin of height H(s) + `base_length_m` whose faces lose
  heat with `side_htc_w_m2k`: the part reaching the substrate falls as 1 / sinh(m H) and
  the part lost on the faces saturates, so a taller wall sheds its heat more slowly and
  heat accumulates layer after layer; (b) by convection and radiation from the band.
  Near the free ends the wall loss is reduced by `end_loss_reduction` * exp(-d /
  `end_length_m`) (d: distance to the end), so the ends run hotter. The substrate is one
  lumped capacity that warms with the heat it receives and cools to ambient. During a
  layer the field is integrated explicitly (sub-steps <= `max_substep_s`); `idle()` uses
  exact exponential loss steps and an exact DCT solution of the conduction, a handful of
  steps for a 45 s wait.
* Pool. The molten pool is a reservoir of volume l_p * A_p (`pool_length_m`): the wire
  melts into it at Q = eta * pi d^2 / 4 * v_W (`deposition_efficiency`) and the trailing
  edge freezes A_p * v_T, so the deposited cross-section A_p follows Q / v_T with a lag of
  l_p in distance (l_p / v_T in time), conserving mass exactly. The pool temperature
  follows the band temperature at the torch with the lag `pool_time_constant_s`.
* Bead. w = `ref_width_m` * (A / A_ref) ** a * ((T_pool - T_amb) / (T_pool,ref - T_amb))
  ** b: a hotter pool spreads wider. The layer height follows from the thin-wall
  rectangle: dh * w = `rectangle_fill` * A. The deposit is laid cell by cell along the
  whole path the torch travels (each step starts where the last one ended).
* Arc start and end. At arc on the pool forms with `ignition_area_m2` and a temperature
  `ignition_superheat_c` above the wall, the wire melted at ignition (stick-out,
  `start_deposit_m3`) is laid at the start, falling as (1 - d / l) ** 2 over the first
  `start_deposit_length_m`, and the wire melts off faster for a while (`hot_start_gain`,
  `hot_start_time_s`: start program): about +50 % at the arc-on point and a hump of about
  +20 % over the first 1-2 s. At arc off the molten pool runs off, and over the last
  `crater_length_m` behind the arc-off point the height falls sharply (crater,
  `crater_depth` at the arc-off point). With back and forth layers at constant input
  the two balance at the wall ends, as the paper reports (its section
  'Model and Controller Characteristics').
* Noise. Smooth multiplicative AR(1) fluctuations along s of the width (volume conserved,
  so dh moves the other way) and of the melt rate, drawn from `numpy.random.Generator`
  seeded by `reset(seed)`.
* Torch at rest (crater fill). With the arc on and the torch slower than 0.5 mm/s (or
  standing at the path end for part of a step) after it has moved in this arc, the pool
  reservoir above no longer applies: nothing trails behind a moving pool. For the first
  0.1 s of the stop (`wall_maps.POOL_SWELL_S`) the pool swells as before (the standing
  pool is larger; it runs off at arc off, or lays out when the torch moves on); from then
  on the pool keeps its area and the wire melted, Q dt, freezes where the arc stands. It
  is laid as a mound on the cells around the torch, behind it at the path end
  (`wall_maps.mound_shares`): weight (1 - d / l) ** 2 over the distance d from the torch,
  l = sqrt(3 V / 3 mm) for the volume V of the mound but at least `pool_length_m`, and
  longer where a cell would pass `max_area_m2`: its peak stays about 3 mm times its
  length as it grows (a heap spreads as it rises). Each cell's cross-section A = V / ds
  grows, its width follows the width law above, w ~ A ** a, with the pool temperature of
  the moment the torch stopped (under a standing arc the lumped band climbs to
  `max_temperature_c`, far beyond the range the law is calibrated on), the cell's own
  width factor and the pool's blended by volume, clamped as below, and dh =
  `rectangle_fill` * A / w. The crater at arc off then takes its share of what is there.
  So a crater fill (torch held at the path end, arc on, for t_cf at v_W) puts Q (t_cf -
  0.1 s) into the last several mm of the layer, higher and wider there, and the ledger
  still closes. The 0.1 s also keeps the deposit of the in-process build driver exactly
  as it was: its torch waits at the path end with the arc on for the rest of the last
  control period (under 0.1 s). Where the torch moves the deposit is unchanged.
* Limits. No deposit with the arc off. At rest right after arc on (before the torch first
  moves: the arc start, kept as it was) the pool swells to `max_area_m2` and the excess
  spills (recorded as overflow); so does the pool on the move where Q / v_T passes
  `max_area_m2` (below about 1.5 mm/s, or 2 mm/s at the highest feed with the hot start).
  Every cell holds at most `max_area_m2` * ds, the excess spills (overflow), so the
  deposit stays bounded. Widths are clamped to [`min_width_m`, `max_width_m`], the band
  temperature to `max_temperature_c`.

Every layer keeps a volume ledger (`layer_volumes()`) that closes the mass balance.
"""
import math

import numpy as np
from scipy.fft import dct, idct

from waam_sim_hw.core.presets import load_preset, PlantParams
from waam_sim_hw.core.wall_maps import MOUND_SLOPE_M, mound_shares, POOL_SWELL_S

_MM = 1e3            # mm per m
_SIGMA_SB = 5.670374419e-14   # W / (mm^2 K^4)
_KELVIN = 273.15
_SUBPOS = 4          # heat-kernel positions per grid cell
_IDLE_FIRST_STEP = 0.25   # s, first step of idle()
_IDLE_GROWTH = 1.6        # growth of the idle() steps
_REST_SPEED = 0.5         # mm/s: a torch slower than this is at rest (lays the mound)


class ThinWallPlant:
    """Reduced-order thermal and geometric plant of a thin WAAM wall (see module doc)."""

    def __init__(self, params: PlantParams | None = None):
        """Build the plant from `params` (default: the ER316L preset values)."""
        self.params = params if params is not None else PlantParams()
        self.max_substep = self.params.max_substep_s
        self._setup()
        self.reset()

    @classmethod
    def from_preset(cls, preset: str | None = None) -> 'ThinWallPlant':
        """Build the plant from a YAML preset file or name (see `load_preset`)."""
        return cls(load_preset(preset))

    # --- static setup -------------------------------------------------------------------
    def _setup(self) -> None:
        p = self.params
        length = p.length_m * _MM
        n = max(3, int(round(length / (p.grid_spacing_m * _MM))) + 1)
        dx = length / (n - 1)
        self._L, self._n, self._dx = length, n, dx
        self._s = np.linspace(0.0, length, n)
        cell = np.full(n, dx)
        cell[0] = cell[-1] = 0.5 * dx
        self._cell = cell
        self._cell_list = cell.tolist()

        rho_c = p.density_kg_m3 * p.specific_heat_j_kgk * 1e-9          # J / (mm^3 K)
        k = p.conductivity_w_mk * 1e-3                                    # W / (mm K)
        wb, hb = p.band_width_m * _MM, p.band_depth_m * _MM
        self._cap = rho_c * wb * hb                                      # J / (mm K)
        self._alpha = k / rho_c                                          # mm^2 / s
        self._kw = k * wb                                                # W mm / K
        self._m_fin = max(math.sqrt(2.0 * p.side_htc_w_m2k * 1e-6 / (k * wb)), 1e-12)
        dist_end = np.minimum(self._s, length - self._s)
        self._end = 1.0 - p.end_loss_reduction * np.exp(-dist_end / (p.end_length_m * _MM))
        perimeter = wb + 2.0 * hb
        self._g_conv = p.band_htc_w_m2k * 1e-6 * perimeter / self._cap    # 1 / s
        self._c_rad = p.emissivity * _SIGMA_SB * perimeter / self._cap  # 1 / (s K^3)
        self._ta = p.ambient_c
        self._tak = p.ambient_c + _KELVIN
        self._h_stable = 0.45 * dx * dx / self._alpha
        lam = -4.0 * np.sin(0.5 * np.pi * np.arange(n) / (n - 1)) ** 2
        self._dct_rate = lam * self._alpha / (dx * dx)

        # Gaussian arc-heat kernels: temperature rise per joule, one row per sub-position.
        sigma = p.heat_source_sigma_m * _MM
        half = int(math.ceil(4.0 * sigma / dx))
        win = min(2 * half + 1, n)
        rows = (n - 1) * _SUBPOS + 1
        centres = np.arange(rows) * (dx / _SUBPOS)
        start = np.clip(np.rint(centres / dx).astype(int) - half, 0, n - win)
        idx = start[:, None] + np.arange(win)[None, :]
        ker = np.exp(-0.5 * ((self._s[idx] - centres[:, None]) / sigma) ** 2) * cell[idx]
        ker /= ker.sum(axis=1, keepdims=True)          # all heat enters the wall
        self._kernel = ker / (cell[idx] * self._cap)
        self._k_start = start.tolist()
        self._k_win = win

        self._q_per_vw = (p.deposition_efficiency * math.pi * 0.25
                          * (p.wire_diameter_m * _MM) ** 2)               # mm^3 / mm of wire
        self._a_ref = self._q_per_vw * p.ref_wire_feed_m_s / p.ref_torch_speed_m_s  # mm^2
        self._phi_ref = p.ref_pool_temperature_c - p.ambient_c
        self._lp = p.pool_length_m * _MM
        self._l_start = p.start_deposit_length_m * _MM                    # mm
        self._v_start = p.start_deposit_m3 * _MM ** 3                      # mm^3
        self._a_max = p.max_area_m2 * _MM ** 2

    # --- protocol -----------------------------------------------------------------------
    @property
    def length(self) -> float:
        """Path length L of a layer [m]."""
        return self.params.length_m

    def reset(self, seed: int | None = None) -> None:
        """Start over on a bare substrate at ambient temperature; seed the process noise."""
        n = self._n
        self._rng = np.random.default_rng(seed)
        self._normals = []
        self._normal_i = 0
        self._T = np.full(n, self._ta)
        self._t_sub = self._ta
        self._h = np.zeros(n)                 # total height of the finished layers [mm]
        self._w_top = np.zeros(n)             # width of the top finished layer [mm]
        self._layer_dh = []
        self._layer_w = []
        self._volumes = []
        self.layer = 0
        self._direction = 1
        self._open = False
        self._arc = False
        self._s_torch = 0.0
        self._clear_layer()
        self._update_wall_losses()
        self._since_refresh = 0.0
        self._loss_h = None
        self._conv_h = None
        self._theta_h = None

    def start_layer(self, layer: int, direction: int) -> None:
        """Open layer `layer`; direction +1: the torch runs s = 0 -> L, -1: L -> 0."""
        if direction not in (1, -1):
            raise ValueError('direction must be +1 or -1, got %r' % (direction,))
        if self._open:
            self.end_layer()
        self.layer = int(layer)
        self._direction = direction
        self._s_torch = 0.0 if direction > 0 else self._L
        self._clear_layer()
        self._ledger = dict.fromkeys(
            ('wire', 'melted', 'ignition', 'runoff', 'overflow', 'deposited'), 0.0)
        self._open = True

    def step(self, dt: float, s: float, torch_speed: float, wire_feed_rate: float,
             arc_on: bool) -> None:
        """
        Advance `dt` seconds with the torch at path position `s` [m] at the step's start.

        The torch moves at `torch_speed` [m/s, >= 0] along the layer direction, the wire is
        fed at `wire_feed_rate` [m/s]; with `arc_on` False nothing is deposited and the wall
        only cools. A step is split into sub-steps of at most `max_substep` seconds.

        While the arc burns the bead is laid along the whole path the torch travelled: a
        step starts where the previous one ended, so travel that `torch_speed` * dt did not
        cover (the torch accelerating within a step) is laid in the next step, and no cell
        is skipped. The step ends at `s` + `torch_speed` * dt.
        """
        if not (math.isfinite(dt) and math.isfinite(s) and math.isfinite(torch_speed)
                and math.isfinite(wire_feed_rate)):
            raise ValueError('non-finite input to step(): dt=%r s=%r v_T=%r v_W=%r'
                             % (dt, s, torch_speed, wire_feed_rate))
        if dt < 0.0:
            raise ValueError('dt must be >= 0, got %r' % dt)
        if arc_on and not self._open:
            raise RuntimeError('arc on outside a layer: call start_layer() first')
        x = min(max(s * _MM, 0.0), self._L)
        v = max(torch_speed, 0.0) * _MM
        if arc_on and not self._arc:
            self._ignite(x)
        elif self._arc and not arc_on:
            self._extinguish(x)
        elif arc_on and self._direction * (x - self._s_torch) > 0.0:
            # the torch got further than the last step laid: lay that travel now
            x_end = min(max(x + self._direction * v * dt, 0.0), self._L)
            x = self._s_torch
            if dt > 0.0:
                v = abs(x_end - x) / dt
        if dt == 0.0:
            return
        n = int(math.ceil(dt / min(self.max_substep, self._h_stable) - 1e-9))
        h = dt / n
        if arc_on:
            vw = max(wire_feed_rate, 0.0) * _MM
            p = self.params
            power = p.arc_power_ref_w * (vw / (p.ref_wire_feed_m_s * _MM)) ** p.arc_power_exponent
            heat = p.arc_efficiency * power * h
            melt = self._q_per_vw * vw
            self._ledger['wire'] += melt / p.deposition_efficiency * dt
        dx_step = self._direction * v * h
        for _ in range(n):
            if arc_on:
                x_next = x + dx_step
                x_next = 0.0 if x_next < 0.0 else (self._L if x_next > self._L else x_next)
                self._deposit_substep(h, x, x_next, v, melt)
                self._thermal_substep(h, x, heat)
                x = x_next
            else:
                self._thermal_substep(h, x, 0.0)
        self._s_torch = x

    def idle(self, dt: float) -> None:
        """Cool for `dt` seconds with the arc off (inter-layer wait); cheap for long waits."""
        if dt <= 0.0:
            return
        if self._arc:
            self._extinguish(self._s_torch)
        # steps grow geometrically from _IDLE_FIRST_STEP up to idle_step_s: the field
        # changes fastest right after the arc
        t, h = 0.0, _IDLE_FIRST_STEP
        while t < dt:
            h = min(h, self.params.idle_step_s, dt - t)
            if dt - t - h < 0.5 * h:
                h = dt - t
            self._refresh_losses(0.5 * h)
            T = self._T * self._decay + self._bias
            self._T = idct(dct(T, type=1) * np.exp(self._dct_rate * h), type=1)
            self._since_refresh += h
            self._advance_substrate()      # with the mid-step field
            self._T = self._T * self._decay + self._bias
            t += h
            h *= _IDLE_GROWTH
        self._loss_h = None

    def end_layer(self) -> None:
        """Extinguish the arc if it burns and add the layer's deposit to the height map."""
        if not self._open:
            return
        if self._arc:
            self._extinguish(self._s_torch)
        dh = np.array(self._dh)
        w = np.array(self._w)
        laid = np.array(self._V) > 0.0
        self._h = self._h_before + dh
        self._w_top = np.where(laid, w, self._w_before)
        self._layer_dh.append(dh)
        self._layer_w.append(np.where(laid, w, 0.0))
        self._ledger['deposited'] = sum(self._V)
        self._volumes.append({k + '_m3': float(v) * 1e-9 for k, v in self._ledger.items()})
        self._update_wall_losses()
        self._open = False

    def surface(self, s: float) -> tuple[float, float, float]:
        """
        Return (top height, top layer width, previous top height) [m] at `s` [m], now.

        Deposit of the current (or just finished) layer counts where it has been laid;
        elsewhere the previous layer's surface and width are returned. The previous top is
        the surface before the current layer. Beyond the wall ends (s < 0 or s > L) there
        is no wall: (0, 0, 0).
        """
        x = s * _MM
        if not (0.0 <= x <= self._L):
            return 0.0, 0.0, 0.0
        u = x / self._dx
        i = min(int(u), self._n - 2)
        f = u - i
        hb, dh = self._hb_list, self._dh
        below = hb[i] + f * (hb[i + 1] - hb[i])
        top = below + dh[i] + f * (dh[i + 1] - dh[i])
        j = i if f < 0.5 else i + 1
        width = self._w[j] if self._V[j] > 0.0 else self._wb_list[j]
        return top / _MM, width / _MM, below / _MM

    def height_map(self) -> tuple[np.ndarray, np.ndarray]:
        """Return (s grid [m], total wall height [m]) after the finished layers."""
        return self._s / _MM, self._h / _MM

    def width_map(self) -> tuple[np.ndarray, np.ndarray]:
        """Return (s grid [m], width [m] of the most recent layer deposited at each s)."""
        return self._s / _MM, self._w_top / _MM

    def layer_height_maps(self) -> list[np.ndarray]:
        """Return the height increment dh(s) [m] of every finished layer, on the s grid."""
        return [dh / _MM for dh in self._layer_dh]

    def layer_width_maps(self) -> list[np.ndarray]:
        """Return the width w(s) [m] of every finished layer (0 where it laid nothing)."""
        return [w / _MM for w in self._layer_w]

    def temperature_proxy(self, s_torch: float, direction: int) -> float:
        """
        Return the thermal-camera reading [degC] for the torch at `s_torch` [m].

        Mean band temperature over a spot of `camera_window_m` centred `camera_offset_m`
        behind the torch (clamped onto the wall).
        """
        p = self.params
        back = 1.0 if direction >= 0 else -1.0
        c = s_torch * _MM - back * p.camera_offset_m * _MM
        hw = 0.5 * p.camera_window_m * _MM
        a, b, d = (self._temp_at(c - hw), self._temp_at(c), self._temp_at(c + hw))
        return 0.25 * (a + 2.0 * b + d)

    # --- extras -------------------------------------------------------------------------
    def layer_volumes(self) -> list[dict]:
        """
        Return the volume ledger of every finished layer [m^3].

        Keys: `wire_m3` (wire fed while the arc burned), `melted_m3` (wire melted into the
        pool, after deposition efficiency, hot start and melt noise), `ignition_m3` (pool
        formed at arc on), `runoff_m3` (pool and crater lost at arc off), `overflow_m3`
        (spill of an overfull pool or cell) and `deposited_m3` (what the wall holds:
        melted + ignition - runoff - overflow; the height map holds rectangle_fill times
        it as integral of dh * w ds).
        """
        return [dict(v) for v in self._volumes]

    @property
    def substrate_temperature(self) -> float:
        """Temperature of the lumped substrate [degC]."""
        return self._t_sub

    def temperature_field(self) -> tuple[np.ndarray, np.ndarray]:
        """Return (s grid [m], band temperature [degC])."""
        return self._s / _MM, self._T.copy()

    # --- internals ----------------------------------------------------------------------
    def _clear_layer(self) -> None:
        n = self._n
        self._V = [0.0] * n        # volume laid in each cell this layer [mm^3]
        self._Wv = [0.0] * n       # volume-weighted width sum [mm^4]
        self._dh = [0.0] * n       # height increment [mm]
        self._w = [0.0] * n        # width [mm]
        self._rest = None          # the mound of the current stop
        self._h_before = self._h.copy()
        self._w_before = self._w_top.copy()
        self._hb_list = self._h_before.tolist()
        self._wb_list = self._w_before.tolist()

    def _update_wall_losses(self) -> None:
        """Set the loss rates [1 / s] of the wall below the band for the current heights."""
        x = self._m_fin * (self._h + self.params.base_length_m * _MM)
        scale = self._kw * self._m_fin * self._end / self._cap
        self._g_sub = scale / np.sinh(x)
        self._g_amb = scale * np.tanh(0.5 * x) + self._g_conv
        self._g_amb_ta = self._g_amb * self._ta
        self._sub_w_k = self._g_sub * self._cap * self._cell     # W / K per cell
        self._sub_w_k_total = float(self._sub_w_k.sum())
        self._loss_h = None

    def _advance_substrate(self) -> None:
        """Bring the lumped substrate up to date (explicit, over the time since last call)."""
        if self._since_refresh > 0.0:
            p = self.params
            q_in = float(self._sub_w_k @ self._T) - self._sub_w_k_total * self._t_sub
            q_out = p.substrate_loss_w_k * (self._t_sub - self._ta)
            self._t_sub += self._since_refresh * (q_in - q_out) / p.substrate_capacity_j_k
            self._since_refresh = 0.0

    def _refresh_losses(self, h: float) -> None:
        """Advance the substrate, re-linearise radiation and set the loss step for `h`."""
        self._advance_substrate()
        T = self._T
        tk = T + _KELVIN
        g_rad = self._c_rad * (tk * tk + self._tak ** 2) * (tk + self._tak)
        g = self._g_sub + self._g_amb + g_rad
        decay = np.exp(-h * g)
        self._decay = decay
        self._bias = (self._g_sub * self._t_sub + self._g_amb_ta + g_rad * self._ta) / g
        self._bias *= 1.0 - decay
        self._loss_h = h

    def _thermal_substep(self, h: float, x: float, heat: float) -> None:
        """Explicit step: arc heat `heat` [J] at `x` [mm], conduction, losses."""
        if self._loss_h != h or self._since_refresh >= self.params.loss_refresh_s:
            self._refresh_losses(h)
        if self._conv_h != h:
            r = self._alpha * h / (self._dx * self._dx)
            self._conv = np.array([r, 1.0 - 2.0 * r, r])
            self._conv_r = r
            self._conv_h = h
        T = self._T
        if heat > 0.0:
            row = int(x * (_SUBPOS / self._dx) + 0.5)
            a = self._k_start[row]
            T[a:a + self._k_win] += heat * self._kernel[row]
        Tn = np.correlate(T, self._conv, 'same')   # symmetric stencil
        Tn[0] += self._conv_r * T[1]
        Tn[-1] += self._conv_r * T[-2]
        Tn *= self._decay
        Tn += self._bias
        if heat > 0.0:
            np.minimum(Tn, self.params.max_temperature_c, out=Tn)
        self._T = Tn
        self._since_refresh += h

    def _temp_at(self, x: float) -> float:
        """Band temperature [degC] at `x` [mm] (clamped onto the wall)."""
        u = (x if x > 0.0 else 0.0) / self._dx
        i = int(u)
        if i > self._n - 2:
            i = self._n - 2
            u = u if u < i + 1.0 else i + 1.0
        a, b = self._T[i], self._T[i + 1]
        return float(a + (u - i) * (b - a))

    def _normal(self) -> float:
        if self._normal_i >= len(self._normals):
            self._normals = self._rng.standard_normal(4096).tolist()
            self._normal_i = 0
        self._normal_i += 1
        return self._normals[self._normal_i - 1]

    def _ignite(self, x: float) -> None:
        p = self.params
        self._arc = True
        self._t_on = 0.0
        self._d_on = 0.0
        self._ap = p.ignition_area_m2 * _MM ** 2
        self._moved = False
        self._rest = None
        self._t_rest = 0.0
        self._ledger['ignition'] += self._lp * self._ap
        self._theta = self._temp_at(x) + p.ignition_superheat_c
        self._theta_stop = self._theta
        self._n_w = p.width_noise_std * self._normal()
        self._n_q = p.melt_noise_std * self._normal()

    def _extinguish(self, x: float) -> None:
        """Arc off at `x` [mm]: the pool runs off and a crater forms behind `x`."""
        p = self.params
        self._arc = False
        self._rest = None
        lost = self._lp * self._ap
        self._ap = 0.0
        lc = p.crater_length_m * _MM
        if lc > 0.0 and p.crater_depth > 0.0:
            dx, back = self._dx, -self._direction
            i = min(max(int(x / dx + 0.5), 0), self._n - 1)
            while 0 <= i < self._n:
                d = max(back * (self._s[i] - x), 0.0)
                if d >= lc:
                    break
                if self._V[i] > 0.0:
                    keep = 1.0 - p.crater_depth * (1.0 - d / lc) ** 2
                    lost += self._V[i] * (1.0 - keep)
                    self._V[i] *= keep
                    self._Wv[i] *= keep
                    self._dh[i] *= keep
                i += back
        self._ledger['runoff'] += lost

    def _deposit_substep(self, h: float, x0: float, x1: float, v: float, melt: float) -> None:
        """Melt wire into the pool, freeze the trailing edge, lay the bead on [x0, x1]."""
        p = self.params
        self._t_on += h
        q = melt * (1.0 + p.hot_start_gain * math.exp(-self._t_on / p.hot_start_time_s))
        q = max(q * (1.0 + self._n_q), 0.0)
        self._ledger['melted'] += q * h
        lp, ap = self._lp, self._ap
        dist = abs(x1 - x0)
        # the start deposit: laid with the bead over the first start_deposit_length,
        # (1 - d / l) ** 2 along the distance d from the arc-on point
        blob = 0.0
        lb = self._l_start
        if self._d_on < lb and dist > 0.0 and self._v_start > 0.0:
            d1 = min(self._d_on + dist, lb)
            blob = self._v_start * ((1.0 - self._d_on / lb) ** 3 - (1.0 - d1 / lb) ** 3)
            self._ledger['ignition'] += blob
            self._d_on += dist
        # at rest: slower than _REST_SPEED, or standing at the path end (a step clipped)
        moving = v >= _REST_SPEED and dist > 0.0
        if moving:
            self._moved = True
            self._rest = None
            self._t_rest = 0.0
        elif self._moved:
            if self._t_rest == 0.0:
                self._theta_stop = self._theta    # the pool when the torch stopped
            self._t_rest += h
        mound = 0.0
        if not moving and self._moved and self._t_rest > POOL_SWELL_S + 1e-9:
            # at rest after the torch moved, once the pool has swollen: the pool keeps its
            # area, the melt (and any start deposit) freezes into the mound at the torch
            a_new = ap
            vol = 0.0
            mound = q * h + blob
        elif dist > 0.0:
            a_in = q * h / dist
            a_new = a_in + (ap - a_in) * math.exp(-dist / lp)
            vol = q * h - lp * (a_new - ap) + blob
        else:
            a_new = ap + q * h / lp
            vol = 0.0
        if a_new > self._a_max:
            self._ledger['overflow'] += (a_new - self._a_max) * lp
            a_new = self._a_max
        self._ap = a_new
        # pool temperature: lagged band temperature at the torch
        if self._theta_h != h:
            self._theta_gain = 1.0 - math.exp(-h / p.pool_time_constant_s)
            self._theta_h = h
        self._theta += (self._temp_at(x0) - self._theta) * self._theta_gain
        if vol > 0.0:
            phi = max(self._theta - self._ta, 1.0) / self._phi_ref
            width = (p.ref_width_m * _MM * (max(vol - blob, 1e-9) / dist / self._a_ref)
                     ** p.width_area_exponent
                     * phi ** p.width_temperature_exponent * (1.0 + self._n_w))
            width = min(max(width, p.min_width_m * _MM), p.max_width_m * _MM)
            self._lay(x0, x1, vol, width)
            # spatial AR(1) noise: correlation exp(-distance / length)
            rho = math.exp(-dist / (p.width_noise_length_m * _MM))
            self._n_w = (rho * self._n_w
                         + math.sqrt(1.0 - rho * rho) * p.width_noise_std * self._normal())
            rho = math.exp(-dist / (p.melt_noise_length_m * _MM))
            self._n_q = (rho * self._n_q
                         + math.sqrt(1.0 - rho * rho) * p.melt_noise_std * self._normal())
        if mound > 0.0:
            self._lay_mound(x1, mound)

    def _lay_mound(self, x: float, vol: float) -> None:
        """Add `vol` [mm^3] melted at rest at `x` [mm] to the mound of this stop and lay
        the whole mound anew on the cells as they were when the stop began."""
        p = self.params
        r = self._rest
        if r is None:
            r = self._rest = {'V': 0.0, 'V0': np.array(self._V), 'W0': np.array(self._Wv),
                              'w0': list(self._w), 'dh0': list(self._dh),
                              'idx': [], 'over': 0.0}
        r['V'] += vol
        cell = self._cell
        V0, W0 = r['V0'], r['W0']
        idx, dv, _ = mound_shares(self._s, cell, x, r['V'], V0 / cell,
                                  np.ones(self._n, dtype=bool), self._lp,
                                  MOUND_SLOPE_M * _MM, self._a_max)
        fill = p.rectangle_fill
        for i in r['idx']:                    # back to the wall at the start of the stop
            self._V[i] = float(V0[i])
            self._Wv[i] = float(W0[i])
            self._w[i] = r['w0'][i]
            self._dh[i] = r['dh0'][i]
        # the width law: w = c A ** a, c from the pool temperature when the torch stopped
        # (the lumped band climbs to its cap under a standing arc, far beyond the range
        # the law holds in) and the noise
        phi = max(self._theta_stop - self._ta, 1.0) / self._phi_ref
        a = p.width_area_exponent
        c_now = (p.ref_width_m * _MM * phi ** p.width_temperature_exponent
                 * (1.0 + self._n_w) / self._a_ref ** a)
        w_lo, w_hi = p.min_width_m * _MM, p.max_width_m * _MM
        over = 0.0
        for i, d in zip(idx.tolist(), dv.tolist()):
            v0 = float(V0[i])
            v = v0 + d
            cap = self._a_max * cell[i]
            if v > cap:
                over += v - cap
                d -= v - cap
                v = cap
            area = v / cell[i]
            # volume-weighted width factor: the cell's own (w0 / A0 ** a) and the pool's
            c = c_now if v0 <= 0.0 else (W0[i] / (v0 / cell[i]) ** a + c_now * d) / v
            w = min(max(c * area ** a, w_lo), w_hi)
            self._V[i] = v
            self._Wv[i] = w * v
            self._w[i] = w
            self._dh[i] = fill * area / w
        if not len(idx):
            over = r['V']
        self._ledger['overflow'] += over - r['over']
        r['over'], r['idx'] = over, idx.tolist()

    def _lay(self, x0: float, x1: float, vol: float, width: float) -> None:
        """Spread `vol` [mm^3] of bead of `width` [mm] over the cells under [x0, x1]."""
        lo, hi = (x0, x1) if x0 <= x1 else (x1, x0)
        span = hi - lo
        dx = self._dx
        last = self._n - 1
        i = min(int(lo / dx + 0.5), last)
        i_end = min(int(hi / dx + 0.5), last)
        V, Wv, cell = self._V, self._Wv, self._cell_list
        fill = self.params.rectangle_fill
        while i <= i_end:
            part = (min(hi, (i + 0.5) * dx) - max(lo, (i - 0.5) * dx)) / span
            if part > 0.0:
                dv = vol * part
                V[i] += dv
                Wv[i] += dv * width
                cap = self._a_max * cell[i]
                if V[i] > cap:
                    self._ledger['overflow'] += V[i] - cap
                    Wv[i] *= cap / V[i]
                    V[i] = cap
                self._w[i] = Wv[i] / V[i]
                self._dh[i] = fill * V[i] / (cell[i] * self._w[i])
            i += 1

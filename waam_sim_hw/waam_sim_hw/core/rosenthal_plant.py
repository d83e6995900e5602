"""A third thin-wall plant, written from published analytic models rather than a field
integration: `RosenthalWallPlant` (`--plant waam_sim_hw.core.rosenthal_plant:RosenthalWallPlant`).

- **Heat at the pool:** the quasi-steady temperature of a line source moving along the top
  edge of a thin plate (Rosenthal 1946, the 2-D thin-plate solution),
  T - T_ip = q / (2 pi k d) exp(-v xi / (2 a)) K0(v r / (2 a)), read at the rear of the
  pool, `pool_rear_m` behind the arc, with q = eta P(v_W); the wall ends are adiabatic
  edges, taken by image sources mirrored at each end (the classic method of images for
  Rosenthal's solution), so the pool runs hotter near the start end, whose heat cannot
  flow back. The field is built up at
  arc on over Rosenthal's establishment time 4 a / v^2.
- **Heat stored layer to layer:** the interpass temperature T_ip of the wall is one lumped
  value: the heat the arc brings over the wall's heated mass (`heated_depth_m` deep) raises
  it, and it relaxes to ambient with a time constant that grows with the wall height (a
  longer conduction path to the base), during the layer and the dwell.
- **Bead:** the melted wire gives A = eta_d pi r_w^2 v_W / v_T; the width grows with A and
  with the pool's temperature rise, w = w_ref (A / A_ref)^a ((T_pool - T_amb) /
  (T_ref - T_amb))^b; the section is a parabolic cap of height `cap_ratio` w on the layer
  below, itself such a cap (`cap_top_rise`: for a wider bead A = w e + 2/3 cap_ratio (w^2
  - w_prev^2) with the top e + cap_ratio (w - w_prev) above the old one), so a bead wider
  than the layer under it rises less, and the scanner reads the top.
- **Arc start and crater:** the wire melted at ignition is laid over the first
  `start_length_m`; at arc off the pool runs off and the crater takes `crater_loss` of the
  bead at the arc-off point, falling linearly over `crater_length_m`.
- **Noise:** AR(1) fluctuations of the width and of the melt rate along the path.
- **At rest (crater fill):** with the torch slower than 0.5 mm/s no bead trails a moving
  pool (and Rosenthal's quasi-steady solution does not hold), but the wire still melts at
  eta_d pi r_w^2 v_W and freezes where the arc stands. After the first 0.1 s of the stop
  (the standing pool swells; that melt runs off as before) it builds a mound on the bead
  laid behind the torch (`wall_maps`: weight (1 - d / l)^2, l = sqrt(3 V / 3 mm) for the
  volume V of the mound, at least `crater_length_m`, longer where a point would pass the
  60 mm^2 cap), so a crater fill (torch held at the path end, arc on) raises and widens
  the wall end instead of letting the wire run off. Each point's cross-section A grows by
  its share, its width follows the width law above, w ~ A^a, with the pool temperature of
  the last step on the move, and dh from the parabolic cap as above (never below the
  bead's); the crater takes its share of the mound as of the bead. A torch that has laid
  nothing since arc on (the arc start) still lets the wire run off.
- **Ledger:** `layer_volumes()` closes each layer's balance melted + ignition - runoff -
  overflow = deposited over the cross-sections A laid (`wall_maps.WallMaps.layer_volumes`;
  the dh clamp to [0, 6 mm] is not counted).

SI units, degC; the plant protocol of `protocol.py`.
"""
from dataclasses import dataclass, fields
import math

import numpy as np
from scipy.special import k0e

from waam_sim_hw.core.wall_maps import WallMaps

#: m, spacing of the height and width maps
DX = 0.0005
MAX_C = 2500.0
#: m^2, the reference cross-section of the width law and the cap of a point's
REF_AREA, MAX_AREA = 9.2e-6, 6e-5
#: m, clamps of the bead width
MIN_WIDTH, MAX_WIDTH = 0.002, 0.012
#: m/s, a torch slower than this is at rest
REST_SPEED = 5e-4


@dataclass(frozen=True)
class RosenthalParams:
    """Constants of `RosenthalWallPlant` (SI units, degC); defaults: ER316L, 1.2 mm wire."""

    conductivity_w_mk: float = 22.0        # k of 316L over 500-1300 degC (16-28)
    volumetric_heat_j_m3k: float = 4.3e6   # rho c (7900 kg/m3 x 550 J/kgK)
    thickness_m: float = 0.0055            # d, wall thickness seen by the heat
    arc_efficiency: float = 0.8            # eta
    power_ref_w: float = 2000.0            # P at v_W = 63.5 mm/s
    power_exponent: float = 1.25           # P ~ v_W ** exponent (synergic line)
    pool_rear_m: float = 0.003             # where the pool temperature is read, behind
    heated_depth_m: float = 0.03           # depth of the wall that stores the interpass heat
    cooling_time_s: float = 60.0           # interpass time constant of a low wall
    cooling_height_m: float = 0.05         # the time constant doubles over this height
    deposition_efficiency: float = 0.98
    wire_radius_m: float = 0.0006
    ref_width_m: float = 0.0052            # w at A_ref = 9.2 mm2 and T_ref
    ref_temperature_c: float = 2300.0      # pool temperature of the reference bead
    width_area_exponent: float = 0.35      # a
    width_temperature_exponent: float = 0.2   # b
    cap_ratio: float = 0.25                # cap height / bead width
    start_volume_m3: float = 3e-9          # wire melted at ignition
    start_length_m: float = 0.003
    crater_length_m: float = 0.005
    crater_loss: float = 0.4
    width_noise_std: float = 0.02
    melt_noise_std: float = 0.01
    noise_length_m: float = 0.005          # correlation length of both noises
    camera_offset_m: float = 0.01          # camera spot behind the torch
    ambient_c: float = 25.0

    @property
    def diffusivity(self) -> float:
        return self.conductivity_w_mk / self.volumetric_heat_j_m3k

    def replace(self, **changes) -> 'RosenthalParams':
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        unknown = sorted(set(changes) - set(values))
        if unknown:
            raise ValueError('RosenthalParams has no field %s' % ', '.join(unknown))
        values.update(changes)
        return RosenthalParams(**values)


def rosenthal_rise(q_w: float, v: float, xi: float, r: float, p: RosenthalParams) -> float:
    """Temperature rise [K] of Rosenthal's thin-plate line source q_w [W] moving at v
    [m/s], at xi [m] ahead of it (negative: behind) and r = |xi| [m] from it."""
    a = p.diffusivity
    u = max(v, 1e-6) * max(r, 1e-5) / (2.0 * a)
    # exp(-v xi / 2a) K0(u) = exp(-sign(xi) u) K0(u) = k0e(u) exp(-(1 + sign) u)
    scale = math.exp(-(u + math.copysign(u, xi))) * float(k0e(u))
    return q_w / (2.0 * math.pi * p.conductivity_w_mk * p.thickness_m) * scale


def _rise_wider(area, w, wb, c):
    return area / w + c * (w - wb) - 2.0 / 3.0 * c * (w ** 2 - wb ** 2) / w


def _rise_narrower(area, w, wb, c):
    return area / w + c * w / 3.0 * (1.0 - w / wb)


def cap_top_rise(area, w, w_below, cap_ratio):
    """Rise [m] of the top of a bead of section `area` [m^2] and width `w` [m], a parabolic
    cap of height cap_ratio w, laid on a layer of width `w_below` whose top is the same cap
    (its flanks vertical): the section between the two profiles is `area`.

    A wider bead (w >= w_below) covers the old cap and the flanks' tops: area = w e + 2/3
    c (w^2 - w_below^2), its top e + c (w - w_below) above the old one; a narrower bead sits
    inside the old cap: area = w dh - c w^2 / 3 (1 - w / w_below). Both give area / w at
    w = w_below, and join with one slope there. Floats in, a float out (the plant's step);
    arrays in, an array out."""
    if isinstance(area, float) and isinstance(w, float) and isinstance(w_below, float):
        return (_rise_wider if w >= w_below else _rise_narrower)(area, w, w_below, cap_ratio)
    area, w, wb = np.asarray(area, float), np.asarray(w, float), np.asarray(w_below, float)
    with np.errstate(divide='ignore', invalid='ignore'):
        return np.where(w >= wb, _rise_wider(area, w, wb, cap_ratio),
                        _rise_narrower(area, w, wb, cap_ratio))


class RosenthalWallPlant(WallMaps):
    """A thin wall on Rosenthal's moving-source solution (module docstring)."""

    length = 0.110

    def __init__(self, params: RosenthalParams = None):
        self.p = params if params is not None else RosenthalParams()
        self.x = np.arange(0.0, self.length + 1e-12, DX)
        self.reset()

    def reset(self, seed=None) -> None:
        self.rng = np.random.default_rng(seed)
        self.layer = 0
        self.direction = 1
        self.T_ip = self.p.ambient_c
        self._reset_maps()
        self._prev_w = np.full(self.x.size, np.nan)
        self._noise = np.zeros(2)
        self._t_arc = 0.0
        self._v = 0.0
        self._q = 0.0
        self._laid_start = 0.0
        self._rise = 1.0

    # --- heat ---------------------------------------------------------------------------
    def _time_constant(self) -> float:
        height = float(np.mean(self.h))
        return self.p.cooling_time_s * (1.0 + height / self.p.cooling_height_m)

    def _store(self, dt: float, heat_w: float) -> None:
        """The lumped interpass temperature over dt with heat_w [W] into the wall."""
        p = self.p
        capacity = p.volumetric_heat_j_m3k * p.thickness_m * p.heated_depth_m * self.length
        tau = self._time_constant()
        target = p.ambient_c + heat_w * tau / capacity
        self.T_ip = target + (self.T_ip - target) * math.exp(-dt / tau)

    def _field(self, s: float, ahead: float) -> float:
        """Rise [K] of the torch's field (and its images at the two ends) at `ahead` [m]
        in the travel direction from the torch at s (negative: behind it)."""
        p, v, q, d = self.p, self._v, self._q, self.direction
        if q <= 0.0:
            return 0.0
        ramp = 1.0 - math.exp(-self._t_arc * max(v, 1e-4) ** 2 / (4.0 * p.diffusivity))
        to_end = (self.length - s) if d > 0 else s       # the end ahead
        from_start = self.length - to_end                  # the end behind
        rise = rosenthal_rise(q, v, ahead, abs(ahead), p)
        # image of the end ahead: beyond it, moving towards the torch; the point lies
        # ahead of it at 2 to_end - ahead
        rise += rosenthal_rise(q, v, 2.0 * to_end - ahead, abs(2.0 * to_end - ahead), p)
        # image of the end behind: beyond it, moving away; the point is behind it
        back = 2.0 * from_start + ahead
        rise += rosenthal_rise(q, v, -back, back, p)
        return ramp * rise

    # --- the protocol -------------------------------------------------------------------
    def start_layer(self, layer: int, direction: int) -> None:
        self.layer = int(layer)
        self.direction = 1 if direction >= 0 else -1
        if self._layers_w:
            self._prev_w = self._layers_w[-1].copy()
        self._open_maps()
        self._t_arc = 0.0
        self._laid_start = 0.0

    def step(self, dt: float, s: float, torch_speed: float, wire_feed_rate: float,
             arc_on: bool) -> None:
        p = self.p
        s = min(max(float(s), 0.0), self.length)
        if not arc_on or not self._open:
            self._q = 0.0
            self._store(dt, 0.0)
            self._t_arc = 0.0
            self._last_s = None
            self._end_rest()
            return
        feed = max(float(wire_feed_rate), 0.0)
        self._v = max(float(torch_speed), 0.0)
        self._q = p.arc_efficiency * p.power_ref_w * (feed / 0.0635) ** p.power_exponent
        self._store(dt, self._q)
        self._t_arc += dt
        self._ledger['wire'] += math.pi * p.wire_radius_m ** 2 * feed * dt
        if self._v < REST_SPEED:
            # at rest: a mound behind the torch (module docstring); the first step on the
            # move lays the point it starts from
            coef = p.ref_width_m * self._rise ** p.width_temperature_exponent \
                * (1.0 + self._noise[0]) / REF_AREA ** p.width_area_exponent
            melt = p.deposition_efficiency * math.pi * p.wire_radius_m ** 2 * feed \
                * (1.0 + self._noise[1]) * dt
            self._rest_melt(s, dt, max(melt, 0.0), coef, p.width_area_exponent,
                            MIN_WIDTH, MAX_WIDTH, p.crater_length_m, MAX_AREA)
            return
        decay = math.exp(-self._v * dt / p.noise_length_m)
        self._noise = decay * self._noise + math.sqrt(1.0 - decay ** 2) * self.rng.normal(
            0.0, [p.width_noise_std, p.melt_noise_std])
        area = p.deposition_efficiency * math.pi * p.wire_radius_m ** 2 * feed / self._v
        melted = area * (1.0 + self._noise[1])
        area = min(melted, MAX_AREA)
        overflow = melted - area
        start = 0.0
        travelled = self._v * self._t_arc
        if travelled < p.start_length_m and self._laid_start < p.start_volume_m3:
            extra = min(p.start_volume_m3 - self._laid_start,
                        2.0 * p.start_volume_m3 * self._v * dt / p.start_length_m)
            self._laid_start += extra
            start = extra / max(self._v * dt, 1e-9)
            area += start
        to_end = (self.length - s) if self.direction > 0 else s
        if to_end < p.crater_length_m:
            area *= 1.0 - p.crater_loss * (1.0 - to_end / p.crater_length_m)
        t_pool = min(self.T_ip + self._field(s, -p.pool_rear_m), MAX_C)
        rise = max(t_pool - p.ambient_c, 1.0) / (p.ref_temperature_c - p.ambient_c)
        self._rise = rise
        w = p.ref_width_m * (area / REF_AREA) ** p.width_area_exponent \
            * rise ** p.width_temperature_exponent
        w = min(max(w * (1.0 + self._noise[0]), MIN_WIDTH), MAX_WIDTH)
        i = min(int(round(s / DX)), self.x.size - 1)
        w_below = self._prev_w[i] if np.isfinite(self._prev_w[i]) else w
        dh = min(max(cap_top_rise(area, w, w_below, p.cap_ratio), 0.0), 0.006)
        self._lay(s, i, dh, w, area, melted, start, overflow)

    def _crater_keep(self, x: np.ndarray) -> np.ndarray:
        """Share of the bead (and mound) the crater leaves at the points x [m]."""
        p = self.p
        to_end = (self.length - x) if self.direction > 0 else x
        return np.where(to_end < p.crater_length_m,
                        1.0 - p.crater_loss * (1.0 - to_end / p.crater_length_m), 1.0)

    def _mound_dh(self, idx, area, w, area0, w0, dh0) -> np.ndarray:
        """dh of the parabolic cap on the layer below, moved from the bead's as laid, not
        below the bead's."""
        c = self.p.cap_ratio
        below = self._prev_w[idx]
        known = np.isfinite(below)
        new = cap_top_rise(area, w, np.where(known, below, w), c)
        with np.errstate(divide='ignore', invalid='ignore'):
            old = cap_top_rise(area0, w0, np.where(known, below, w0), c)
        dh = np.where(area0 > 0.0, dh0 + new - old, new)
        # metal added does not lower the top (a wider cap on a wider layer below would)
        return np.clip(np.maximum(dh, np.nan_to_num(dh0)), 0.0, 0.006)

    def idle(self, dt: float) -> None:
        self._q = 0.0
        self._store(dt, 0.0)

    def end_layer(self) -> None:
        if self._close_maps():
            self._q = 0.0

    def temperature_proxy(self, s_torch: float, direction: int) -> float:
        """The camera spot `camera_offset_m` behind the torch: T_ip and the torch's trail."""
        off = self.p.camera_offset_m
        rise = self._field(min(max(float(s_torch), 0.0), self.length), -off) \
            if self._open else 0.0
        return float(min(self.T_ip + rise, MAX_C))

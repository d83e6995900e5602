"""The height and width maps of a thin wall on a grid along the path, shared by the plants
that lay their bead point by point (`fd_plant`, `rosenthal_plant`): the bead is laid on
every grid point the torch passed since the last step (the point an arc starts from with
the first step that passes a grid point: the torch leaves it at any speed), a point the
torch skipped takes what was laid beside it when the layer ends, and the protocol's map
and surface queries.

Also shared, by every plant (`plant` too): the mound a torch at rest lays
(`mound_shares`), and for the point-wise plants the mound itself (`WallMaps._rest_melt`)
and a volume ledger of every layer (`layer_volumes`).

**The mound at rest.** With the arc on and the torch at rest (a crater fill at the path
end, a stop), the wire still melts at q = eta pi d^2 / 4 v_W, but no bead trails behind a
moving pool: the metal freezes where the arc stands. Over the first `POOL_SWELL_S` (0.1 s)
of a stop the melt swells the standing pool (larger than the trailing pool of a moving
torch) and is handled as before (run off at arc off); this also keeps the open-loop
build driver's deposit exactly as it was (its torch waits at the path end with the arc on
for the rest of the last control period, under 0.1 s). From then on it is laid on the
wall around the torch, behind it where the wall is laid (at the path end the only wall
there is), with a weight (1 - d / l)^2 over the distance d from the torch: most under the
arc, none beyond l. The mound keeps its shape as it grows (a liquid heap spreads as it
gets higher): its peak cross-section stays `MOUND_SLOPE_M` (3 mm) times its length, so
l = sqrt(3 V / slope) for the volume V of the mound, at least the plant's pool or crater
length; where a grid point would pass the plant's per-point cap, l grows further. So a
2 s hold at 63.5 mm/s (about 135 mm^3 after the swell) lays a mound about 12 mm long,
35 mm^2 at the torch, and a 3 s hold at 105.8 mm/s (about 340 mm^3) one about 18 mm
long, 55 mm^2 at the torch: the cap (overflow) stays a last resort. The whole mound is
re-laid each step from the wall as it was when the stop began (its length grows with
the time at rest, so its earlier part spreads too); each point's cross-section A grows
by what it takes, its width follows from A by the plant's width law (w ~ A^a, the
point's own factor and the pool's blended by volume), and dh from A and w as for the
moving bead. The crater then takes its share of what is there.

A plant using `WallMaps` sets `self.x` (the grid, m) and `self.direction`, calls
`_reset_maps()` in `reset`, `_open_maps()` in `start_layer`, `_lay(s, i, dh, w, area,
melted)` for each step that lays, `_rest_melt(...)` for each step at rest with the arc
on, `_end_rest()` when the arc goes off, and `_close_maps()` in `end_layer`; it defines
`_crater_keep(x)` and `_mound_dh(idx, area, w, area0, w0, dh0)` for the mound.
"""
import math

import numpy as np

#: m, peak cross-section [m^2] of the mound laid at rest per m of its length
MOUND_SLOPE_M = 0.003
#: s, the first part of a stop in which the melt swells the pool (no mound yet)
POOL_SWELL_S = 0.1
_LEDGER = ('wire', 'melted', 'ignition', 'runoff', 'overflow', 'deposited')


def mound_shares(x, cell, centre, volume, base_area, allowed, l_min, slope, cap):
    """Split `volume` over the grid points `x` (cell lengths `cell`) as the mound at rest.

    The points that may take a share are `allowed` (a mask); a point at distance d from
    `centre` weighs (1 - d / l)^2 times its cell length, with l = max(`l_min`,
    sqrt(3 `volume` / `slope`)) grown by 25 % steps (up to twice the wall) while a point
    would pass the cross-section `cap` on top of its `base_area`. Any consistent units.

    Returns (idx, dv, l): the points, the volume each takes (sum `volume`) and l; idx is
    empty where no allowed point lies on the wall (the caller spills the volume).
    """
    span = float(x[-1] - x[0])
    l_max = 2.0 * span + l_min
    l = min(max(l_min, math.sqrt(3.0 * max(volume, 0.0) / slope)), l_max)
    d = np.abs(x - centre)
    while True:
        idx = np.nonzero(allowed & (d < l))[0]
        if idx.size:
            k = (1.0 - d[idx] / l) ** 2 * cell[idx]
            total = float(k.sum())
            if total > 0.0:
                dv = volume * (k / total)
                if l >= l_max or np.all(base_area[idx] + dv / cell[idx] <= cap):
                    return idx, dv, l
        elif l >= l_max:
            return idx, np.zeros(0), l
        l = min(1.25 * l, l_max)


class WallMaps:
    """Mixin: h(s), w(s) and the per-layer maps of a wall on the grid `self.x`."""

    def _reset_maps(self) -> None:
        self.h = np.zeros(self.x.size)
        self.w = np.zeros(self.x.size)
        self._prev = self.h.copy()
        self._layers_h, self._layers_w, self._layers_a = [], [], []
        self._volumes = []
        self._open = False
        self._last_s = None
        self._start_i = None
        self._rest = None
        self._t_rest = 0.0
        dx = float(self.x[1] - self.x[0])
        self._cell = np.full(self.x.size, dx)
        self._cell[0] = self._cell[-1] = 0.5 * dx

    def _open_maps(self) -> None:
        self._prev = self.h.copy()
        self._dh = np.full(self.x.size, np.nan)
        self._wl = np.full(self.x.size, np.nan)
        self._al = np.full(self.x.size, np.nan)     # bead cross-section laid [m^2]
        self._am = np.zeros(self.x.size)            # mound cross-section laid [m^2]
        self._ledger = dict.fromkeys(_LEDGER, 0.0)
        self._last_s = None
        self._start_i = None
        self._rest = None
        self._t_rest = 0.0
        self._open = True

    def _lay(self, s: float, i: int, dh: float, w: float, area: float, melted: float,
             ignition: float = 0.0, overflow: float = 0.0) -> None:
        """The bead (dh, w) along the path travelled since the last step, each grid point
        once; `i` is the grid index of s. For the ledger: `area` [m^2] is the bead's
        cross-section as laid, `melted` that of the wire melted into it, `ignition` that
        of the start deposit in it, `overflow` what a cap cut off; the rest of melted +
        ignition - overflow - area is the crater's (run-off)."""
        tol = 1e-9
        self._rest = None
        self._t_rest = 0.0
        if self._last_s is None:
            # The first step of an arc on the move: the torch only leaves its start point,
            # at any fraction of the travel speed (a robot accelerating from rest), and a
            # bead of cross-section melt / speed laid there from it would be a tower one
            # grid point wide (the area cap, twice the layer height, at every start end).
            # The start point is laid with the bead of the first step that passes a grid
            # point, as every other point is.
            self._start_i = min(i, self.x.size - 1)
            self._last_s = s
            return
        if s >= self._last_s:
            idx = np.nonzero((self.x > self._last_s + tol) & (self.x <= s + tol))[0]
        else:
            idx = np.nonzero((self.x < self._last_s - tol) & (self.x >= s - tol))[0]
        if idx.size and self._start_i is not None:
            idx = np.union1d(idx, [self._start_i])
            self._start_i = None
        if idx.size:
            c = self._cell[idx]
            led = self._ledger
            # a point laid again keeps the new bead: the old one counts as run off
            old = np.nan_to_num(self._al[idx]) + self._am[idx]
            length = float(c.sum())
            led['runoff'] += float(old @ c) + (melted + ignition - overflow - area) * length
            led['melted'] += melted * length
            led['ignition'] += ignition * length
            led['overflow'] += overflow * length
            self._al[idx] = area
            self._am[idx] = 0.0
        self._dh[idx] = dh
        self._wl[idx] = w
        self.h[idx] = self._prev[idx] + dh
        self.w[idx] = w
        self._last_s = s

    def _rest_melt(self, s: float, dt: float, volume: float, width_coef: float,
                   width_exp: float, w_min: float, w_max: float, l_min: float,
                   cap: float) -> None:
        """Lay `volume` [m^3], melted in this step of `dt` [s] with the torch at rest at s,
        into the mound (module docstring; over the first `POOL_SWELL_S` of the stop it
        swells the pool, which these plants do not keep: it runs off). The width of a
        point follows w = c A ** `width_exp` clamped to [`w_min`, `w_max`], with c the
        volume-weighted mean of its own (the bead's) and `width_coef` (the pool's now, for
        the mound's share); `cap` [m^2] bounds a point's cross-section (the excess
        overflows)."""
        led = self._ledger
        led['melted'] += volume
        self._t_rest += dt
        if self._last_s is None or self._t_rest <= POOL_SWELL_S + 1e-9:
            # nothing laid in this arc yet (the plant's arc start), or the pool swells
            led['runoff'] += volume
            return
        r = self._rest
        if r is None:
            total = np.nan_to_num(self._al) + self._am
            r = self._rest = {'V': 0.0, 'a0': total, 'am0': self._am.copy(),
                              'dh0': self._dh.copy(), 'w0': self._wl.copy(),
                              'h0': self.h.copy(), 'wm0': self.w.copy(),
                              'idx': np.zeros(0, dtype=int), 'runoff': 0.0, 'over': 0.0}
        r['V'] += volume
        a0 = r['a0']
        behind = (self.x - s) * self.direction <= 1e-9
        allowed = behind & ~np.isnan(self._dh)
        idx, dv, _ = mound_shares(self.x, self._cell, s, r['V'], a0, allowed, l_min,
                                  MOUND_SLOPE_M, cap)
        # back to the wall as it was at the start of the stop, then the mound on it
        old = r['idx']
        for a, b in ((self._dh, 'dh0'), (self._wl, 'w0'), (self.h, 'h0'),
                     (self.w, 'wm0'), (self._am, 'am0')):
            a[old] = r[b][old]
        c = self._cell[idx]
        keep = self._crater_keep(self.x[idx])
        add = dv * keep / c                              # cross-section the mound adds
        runoff = float(dv @ (1.0 - keep))
        base = a0[idx]
        area = base + add
        over = np.maximum(area - cap, 0.0)
        area -= over
        add -= over
        w0 = r['w0'][idx]
        with np.errstate(divide='ignore', invalid='ignore'):
            c0 = np.where(base > 0.0, w0 / base ** width_exp, width_coef)
        coef = np.where(area > 0.0, (c0 * base + width_coef * add) / np.maximum(area, 1e-30),
                        width_coef)
        w = np.clip(coef * area ** width_exp, w_min, w_max)
        dh = self._mound_dh(idx, area, w, base, w0, r['dh0'][idx])
        self._am[idx] = r['am0'][idx] + add
        self._dh[idx] = dh
        self._wl[idx] = w
        self.h[idx] = self._prev[idx] + dh
        self.w[idx] = w
        overflow = float(over @ c) + (0.0 if idx.size else r['V'])
        led['runoff'] += runoff - r['runoff']
        led['overflow'] += overflow - r['over']
        r['runoff'], r['over'], r['idx'] = runoff, overflow, idx

    def _end_rest(self) -> None:
        """The arc went off (or the torch moved on): the mound stays as it is."""
        self._rest = None
        self._t_rest = 0.0

    def _close_maps(self) -> bool:
        """Finish the layer's maps; False if no layer was open."""
        if not self._open:
            return False
        self._open = False
        self._rest = None
        missed = np.isnan(self._dh)
        laid = ~missed
        if missed.any() and laid.any():    # a point skipped: what was laid beside it
            total = np.nan_to_num(self._al) + self._am
            self._al[missed] = np.interp(self.x[missed], self.x[laid], total[laid])
            self._ledger['melted'] += float(self._al[missed] @ self._cell[missed])
            for a in (self._dh, self._wl):
                a[missed] = np.interp(self.x[missed], self.x[laid], a[laid])
            self.h[missed] = self._prev[missed] + self._dh[missed]
            self.w[missed] = self._wl[missed]
        elif missed.any():                 # no arc at all: the surface stays
            self._dh[missed] = 0.0
            self._wl[missed] = self.w[missed]
        self._ledger['deposited'] = float(
            (np.nan_to_num(self._al) + self._am) @ self._cell)
        self._volumes.append({k + '_m3': float(v) for k, v in self._ledger.items()})
        self._layers_h.append(self._dh.copy())
        self._layers_w.append(self._wl.copy())
        self._layers_a.append(np.nan_to_num(self._al) + self._am)
        return True

    def layer_volumes(self) -> list:
        """Return the volume ledger of every finished layer [m^3] (keys as
        `plant.ThinWallPlant.layer_volumes`): `wire_m3` (wire fed with the arc on),
        `melted_m3` (wire the bead model melts: per grid point the bead's cross-section
        over its cell, a skipped point's too, and at rest the melt rate times the time),
        `ignition_m3` (start deposit), `runoff_m3` (crater, a point laid again, wire
        melted at rest before anything was laid in the arc, the plant's arc start, or in
        the first `POOL_SWELL_S` of a stop), `overflow_m3` (cut by a cap) and
        `deposited_m3` (the cross-sections the layer holds, over their cells): melted +
        ignition - runoff - overflow = deposited."""
        return [dict(v) for v in self._volumes]

    def surface(self, s: float):
        """(top, width, previous top) [m] at s; beyond the wall ends (s < 0 or s > L)
        there is no wall: (0, 0, 0), as the plant protocol says (a scanner looking past
        the end during the run-out must see the substrate, not the end cell)."""
        s = float(s)
        if not (0.0 <= s <= self.length):
            return 0.0, 0.0, 0.0
        dx = float(self.x[1] - self.x[0])
        i = int(round(s / dx))
        prev = self._prev[i] if self._open else self.h[i]
        return float(self.h[i]), float(self.w[i]), float(prev)

    def height_map(self):
        return self.x.copy(), self.h.copy()

    def width_map(self):
        return self.x.copy(), self.w.copy()

    def layer_height_maps(self):
        return [a.copy() for a in self._layers_h]

    def layer_width_maps(self):
        return [a.copy() for a in self._layers_w]

    def layer_area_maps(self):
        """Return the cross-section A(s) [m^2] of every finished layer (bead and mound:
        what `layer_volumes` counts as deposited, over the cells)."""
        return [a.copy() for a in self._layers_a]

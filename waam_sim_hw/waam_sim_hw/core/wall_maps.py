"""The height and width maps of a thin wall on a grid along the path, shared by the plants
that lay their bead point by point (`fd_plant`, `rosenthal_plant`): the bead is laid on
every grid point the torch passed since the last step, a point the torch skipped takes
what was laid beside it when the layer ends, and the protocol's map and surface queries.

A plant using it sets `self.x` (the grid, m) and calls `_reset_maps()` in `reset`,
`_open_maps()` in `start_layer`, `_lay(s, i, dh, w)` for each step that lays, and
`_close_maps()` in `end_layer`.
"""
import numpy as np


class WallMaps:
    """Mixin: h(s), w(s) and the per-layer maps of a wall on the grid `self.x`."""

    def _reset_maps(self) -> None:
        self.h = np.zeros(self.x.size)
        self.w = np.zeros(self.x.size)
        self._prev = self.h.copy()
        self._layers_h, self._layers_w = [], []
        self._open = False
        self._last_s = None

    def _open_maps(self) -> None:
        self._prev = self.h.copy()
        self._dh = np.full(self.x.size, np.nan)
        self._wl = np.full(self.x.size, np.nan)
        self._last_s = None
        self._open = True

    def _lay(self, s: float, i: int, dh: float, w: float) -> None:
        """The bead (dh, w) along the path travelled since the last step, each grid point
        once; `i` is the grid index of s."""
        tol = 1e-9
        if self._last_s is None:
            idx = np.array([min(i, self.x.size - 1)])
        elif s >= self._last_s:
            idx = np.nonzero((self.x > self._last_s + tol) & (self.x <= s + tol))[0]
        else:
            idx = np.nonzero((self.x < self._last_s - tol) & (self.x >= s - tol))[0]
        self._dh[idx] = dh
        self._wl[idx] = w
        self.h[idx] = self._prev[idx] + dh
        self.w[idx] = w
        self._last_s = s

    def _close_maps(self) -> bool:
        """Finish the layer's maps; False if no layer was open."""
        if not self._open:
            return False
        self._open = False
        missed = np.isnan(self._dh)
        laid = ~missed
        if missed.any() and laid.any():    # a point skipped: what was laid beside it
            for a in (self._dh, self._wl):
                a[missed] = np.interp(self.x[missed], self.x[laid], a[laid])
            self.h[missed] = self._prev[missed] + self._dh[missed]
            self.w[missed] = self._wl[missed]
        elif missed.any():                 # no arc at all: the surface stays
            self._dh[missed] = 0.0
            self._wl[missed] = self.w[missed]
        self._layers_h.append(self._dh.copy())
        self._layers_w.append(self._wl.copy())
        return True

    def surface(self, s: float):
        dx = float(self.x[1] - self.x[0])
        i = int(round(min(max(float(s), 0.0), self.length) / dx))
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

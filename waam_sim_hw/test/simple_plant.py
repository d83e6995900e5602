"""A deliberately simple plant for the protocol test: a static power law, no heat, no noise.

dh = 1.8 mm (v_T / 7.5 mm/s)^-0.3 (v_W / 63.5 mm/s)^0.3 and w = 5.2 mm times the same
factors with exponents -0.6 and 0.6, deposited wherever the torch is while the arc burns.
"""
import numpy as np


class SimplePlant:
    length = 0.110

    def __init__(self):
        self.s = np.linspace(0.0, self.length, 221)
        self.reset()

    def reset(self, seed=None):
        self.layer = 0
        self.h = np.zeros_like(self.s)
        self.w = np.zeros_like(self.s)
        self._layers_h, self._layers_w = [], []
        self._dh = np.zeros_like(self.s)

    def start_layer(self, layer, direction):
        self.layer = int(layer)
        self._prev = self.h.copy()
        self._dh = np.zeros_like(self.s)

    def step(self, dt, s, torch_speed, wire_feed_rate, arc_on):
        if not arc_on or torch_speed <= 0.0:
            return
        f = (torch_speed / 0.0075), (wire_feed_rate / 0.0635)
        i = int(np.argmin(np.abs(self.s - s)))
        self._dh[i] = 0.0018 * f[0] ** -0.3 * f[1] ** 0.3
        self.w[i] = 0.0052 * f[0] ** -0.6 * f[1] ** 0.6
        self.h[i] = self._prev[i] + self._dh[i]

    def idle(self, dt):
        pass

    def end_layer(self):
        self._layers_h.append(self._dh.copy())
        self._layers_w.append(self.w.copy())

    def surface(self, s):
        i = int(np.argmin(np.abs(self.s - s)))
        return float(self.h[i]), float(self.w[i]), float(self._prev[i])

    def height_map(self):
        return self.s.copy(), self.h.copy()

    def width_map(self):
        return self.s.copy(), self.w.copy()

    def layer_height_maps(self):
        return list(self._layers_h)

    def layer_width_maps(self):
        return list(self._layers_w)

    def temperature_proxy(self, s_torch, direction):
        return 20.0


class BrokenPlant(SimplePlant):
    surface = None  # not callable: must be refused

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

"""Measurement feedback for the one-step controller: offset-free tracking of dh and w.

The model predicts the bead the torch lays; the line scanner measures it a known distance
behind the torch, seconds later.  Two corrections are added to the model's free response
ybar before the QP, so the controller tracks the measured geometry rather than the model's:

- **in-layer observer** (:class:`InLayerObserver`): an output-disturbance estimate d_obs,
  updated with every valid measurement by a first-order filter on the model's error *at
  the measured position* (the prediction made when the torch was there, matched by path
  position s, not by arrival time).  At steady state d_obs equals the model's error, so
  the QP drives ybar + d_obs to y* and the measured output with it (offset-free control).
  It starts every layer at zero.
- **path feed-forward** (:class:`PathFeedforward`, iterative learning control): a
  correction profile d_ff(s) per print direction, learned between layers from what the
  observer could not follow (the error that remained at each position, mostly at the arc
  start and end, which the scanner sees only after the torch has passed).  After layer i
  in direction r, d_ff,r(s) += gamma * e_i(s), e_i being the measured minus the corrected
  prediction, binned along s.

The corrected prediction is ybar + d_ff(s_{k+1}) + d_obs; J is the model's, unchanged.
Both corrections are clipped to ``max_correction``; invalid or non-finite measurements are
ignored.  Units are SI (m, m/s).  Nothing here imports ROS.
"""

from dataclasses import dataclass
import math
from typing import Any, Mapping, Optional, Tuple

import numpy as np

__all__ = ['FEEDBACK_PARAMS', 'FeedbackConfig', 'InLayerObserver', 'PathFeedforward',
           'LayerFeedback']

#: geometry_controller parameter name -> FeedbackConfig field.
FEEDBACK_PARAMS = {
    'observer_gain': 'observer_gain', 'max_correction': 'max_correction',
    'feedforward_gain': 'feedforward_gain', 'feedforward_resolution': 'feedforward_resolution',
    'scanner_offset': 'scanner_offset', 'feedforward_zone': 'feedforward_zone',
}


@dataclass
class FeedbackConfig:
    """Feedback settings, SI units.  All gains 0: the paper's controller (no feedback).

    Attributes:
        observer_gain: (g_dh, g_w), weight of each new measurement in the in-layer
            disturbance estimate, in [0, 1]; 0 turns that channel's observer off.
        max_correction: (dh, w) bound on each correction, m, > 0.
        feedforward_gain: gamma of the path feed-forward update, in [0, 1]; 0 turns it
            off (the ``rnn_adaptive`` strategy learns it; ``rnn`` does not).
        feedforward_resolution: bin width of the feed-forward profile along s, m, > 0.
        scanner_offset: distance the measurement trails the torch, m, >= 0 (in-process
            builds sample the plant there; the graph takes the measured s).
        feedforward_zone: the profile is learned only within this distance of either wall
            end, m (0: along the whole path); the arc start and end repeat from layer to
            layer, the rest of the path less so.
    """

    observer_gain: Tuple[float, float] = (0.0, 0.0)
    max_correction: Tuple[float, float] = (0.0015, 0.002)
    feedforward_gain: float = 0.0
    feedforward_resolution: float = 0.002
    scanner_offset: float = 0.015
    feedforward_zone: float = 0.0

    def __post_init__(self):
        self.observer_gain = tuple(float(v) for v in np.asarray(
            self.observer_gain, dtype=float).reshape(-1))
        self.max_correction = tuple(float(v) for v in np.asarray(
            self.max_correction, dtype=float).reshape(-1))

    @classmethod
    def from_node_params(cls, params: Mapping[str, Any]) -> 'FeedbackConfig':
        """Build from geometry_controller parameters (other keys are ignored)."""
        return cls(**{f: params[n] for n, f in FEEDBACK_PARAMS.items() if n in params})

    @property
    def active(self) -> bool:
        """True when any correction is on."""
        return max(self.observer_gain) > 0.0 or self.feedforward_gain > 0.0

    def validate(self) -> 'FeedbackConfig':
        """Check every field; raise ValueError naming it and the allowed range."""
        def fail(name, value, allowed):
            raise ValueError(f'FeedbackConfig.{name} = {value!r} is invalid; allowed: {allowed}')

        for name in ('observer_gain', 'max_correction'):
            v = getattr(self, name)
            if len(v) != 2 or not all(math.isfinite(x) for x in v):
                fail(name, v, 'two finite numbers')
        if not all(0.0 <= g <= 1.0 for g in self.observer_gain):
            fail('observer_gain', self.observer_gain, 'each in [0, 1]')
        if not all(m > 0.0 for m in self.max_correction):
            fail('max_correction', self.max_correction, 'each > 0 (m)')
        g = self.feedforward_gain
        if not (isinstance(g, (int, float)) and math.isfinite(g) and 0.0 <= g <= 1.0):
            fail('feedforward_gain', g, '[0, 1]')
        r = self.feedforward_resolution
        if not (isinstance(r, (int, float)) and math.isfinite(r) and r > 0.0):
            fail('feedforward_resolution', r, '> 0 (m)')
        for name in ('scanner_offset', 'feedforward_zone'):
            o = getattr(self, name)
            if not (isinstance(o, (int, float)) and math.isfinite(o) and o >= 0.0):
                fail(name, o, '>= 0 (m)')
        return self


def _valid_y(y) -> Optional[np.ndarray]:
    try:
        a = np.asarray(y, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        return None
    if a.shape != (2,) or not np.all(np.isfinite(a)):
        return None
    return a


class InLayerObserver:
    """Output-disturbance estimate from measurements that trail the torch (m)."""

    def __init__(self, gain, max_correction, capacity: int = 4096):
        self.gain = np.asarray(gain, dtype=float)
        self.bound = np.asarray(max_correction, dtype=float)
        self._s = np.empty(capacity)
        self._y = np.empty((capacity, 2))
        self._n = 0
        self.direction = 1
        self.d = np.zeros(2)
        self.updates = 0

    def reset_layer(self, direction: int) -> None:
        """Start a layer printed in `direction` (+1: s increasing): no estimate yet."""
        self.direction = 1 if direction >= 0 else -1
        self._n = 0
        self.d[:] = 0.0
        self.updates = 0

    def record(self, s: float, y_model) -> None:
        """The model's prediction (m) of the bead laid at path position s (m)."""
        y = _valid_y(y_model)
        if y is None or not math.isfinite(s) or self._n >= self._s.size:
            return
        if self._n and self.direction * (s - self._s[self._n - 1]) < 0.0:
            return  # not monotone along the travel direction: ignore
        self._s[self._n] = s
        self._y[self._n] = y
        self._n += 1

    def predicted_at(self, s: float) -> Optional[np.ndarray]:
        """The recorded prediction at s (interpolated), or None outside the printed span."""
        n = self._n
        if n == 0 or not math.isfinite(s):
            return None
        xs = self._s[:n] if self.direction > 0 else self._s[n - 1::-1]
        ys = self._y[:n] if self.direction > 0 else self._y[n - 1::-1]
        if s < xs[0] - 1e-9 or s > xs[-1] + 1e-9:
            return None
        return np.array([np.interp(s, xs, ys[:, 0]), np.interp(s, xs, ys[:, 1])])

    def measure(self, s: float, y_measured, offset=None) -> bool:
        """Update the estimate with a measurement at s; `offset` (m, or None) is the
        feed-forward correction that applied there.  Returns True when it was used."""
        y = _valid_y(y_measured)
        if y is None or not np.any(self.gain > 0.0):
            return False
        pred = self.predicted_at(s)
        if pred is None:
            return False
        if offset is not None:
            pred = pred + offset
        err = y - pred
        self.d += self.gain * (err - self.d)
        np.clip(self.d, -self.bound, self.bound, out=self.d)
        self.updates += 1
        return True


class PathFeedforward:
    """Correction profile d_ff(s) per print direction, learned layer to layer (m)."""

    def __init__(self, length: float, resolution: float, gain: float, max_correction,
                 zone: float = 0.0):
        if not (math.isfinite(length) and length > 0.0):
            raise ValueError(f'PathFeedforward.length = {length!r} is invalid; allowed: > 0 (m)')
        n = max(2, int(math.ceil(length / resolution)) + 1)
        self.grid = np.linspace(0.0, float(length), n)
        self.gain = float(gain)
        self.bound = np.asarray(max_correction, dtype=float)
        self.profile = {1: np.zeros((n, 2)), -1: np.zeros((n, 2))}
        end = np.minimum(self.grid, float(length) - self.grid)
        self.learned = end <= zone if zone > 0.0 else np.ones(n, dtype=bool)
        self.layers = {1: 0, -1: 0}

    def at(self, direction: int, s: float) -> np.ndarray:
        """d_ff at path position s (m) for a layer printed in `direction`."""
        p = self.profile[1 if direction >= 0 else -1]
        if not math.isfinite(s):
            return np.zeros(2)
        return np.array([np.interp(s, self.grid, p[:, 0]), np.interp(s, self.grid, p[:, 1])])

    def residual_profile(self, s, error) -> Tuple[np.ndarray, np.ndarray]:
        """Bin the errors (m) at positions s (m) onto the grid: (mean error [n, 2], mask)."""
        s = np.asarray(s, dtype=float).reshape(-1)
        e = np.asarray(error, dtype=float).reshape(-1, 2)
        ok = np.isfinite(s) & np.all(np.isfinite(e), axis=1)
        s, e = s[ok], e[ok]
        n = self.grid.size
        h = self.grid[1] - self.grid[0]
        idx = np.clip(np.rint(s / h).astype(int), 0, n - 1)
        total = np.zeros((n, 2))
        count = np.zeros(n)
        np.add.at(total, idx, e)
        np.add.at(count, idx, 1.0)
        have = count > 0
        mean = np.zeros((n, 2))
        mean[have] = total[have] / count[have, None]
        if have.sum() >= 2:  # fill empty bins inside the measured span by interpolation
            gi = np.nonzero(have)[0]
            inside = (np.arange(n) > gi[0]) & (np.arange(n) < gi[-1]) & ~have
            for c in range(2):
                mean[inside, c] = np.interp(self.grid[inside], self.grid[have], mean[have, c])
            have = have | inside
        return mean, have

    def update(self, direction: int, s, error) -> np.ndarray:
        """One learning step from a finished layer's errors e(s) (measured minus the
        corrected prediction, m); returns the new profile of that direction."""
        r = 1 if direction >= 0 else -1
        mean, have = self.residual_profile(s, error)
        have = have & self.learned
        p = self.profile[r]
        p[have] += self.gain * mean[have]
        np.clip(p, -self.bound, self.bound, out=p)
        self.layers[r] += 1
        return p.copy()


class LayerFeedback:
    """The two corrections together, as the controller uses them in one layer.

    Per layer: ``start_layer(direction, learn)`` (learn: the feed-forward is applied and
    learned, the ``rnn_adaptive`` strategy), then every period ``correction(s_next)``
    before the QP and ``record(s_next, y_model, correction)`` after it, ``measure(s, y)``
    for every measurement, and ``finish_layer()`` once the layer's measurements are in.
    """

    def __init__(self, config: FeedbackConfig, length: float):
        self.config = config.validate()
        self.length = float(length)
        self.observer = InLayerObserver(config.observer_gain, config.max_correction)
        self.feedforward = PathFeedforward(length, config.feedforward_resolution,
                                           config.feedforward_gain, config.max_correction,
                                           config.feedforward_zone)
        self.learn = False
        self.direction = 1
        self._rec = []       # (s, y_model, correction) per period
        self._meas = []      # (s, y_measured)
        self.history = []    # per finished layer: see finish_layer
        self._previous = {}  # direction -> profile before its last update

    def start_layer(self, direction: int, learn: bool) -> None:
        self.direction = 1 if direction >= 0 else -1
        self.learn = bool(learn) and self.config.feedforward_gain > 0.0
        self.observer.reset_layer(self.direction)
        self._rec, self._meas = [], []

    def correction(self, s_next: float) -> np.ndarray:
        """d_ff(s_next) + d_obs, m, to add to the model's free response."""
        c = self.observer.d.copy()
        if self.learn:
            c += self.feedforward.at(self.direction, s_next)
        return np.clip(c, -2.0 * self.observer.bound, 2.0 * self.observer.bound)

    def record(self, s_next: float, y_model, correction) -> None:
        """The raw model prediction (without correction) for the bead laid at s_next."""
        self.observer.record(s_next, y_model)
        y, c = _valid_y(y_model), _valid_y(correction)
        if y is not None and c is not None and math.isfinite(s_next):
            self._rec.append((float(s_next), y, c))

    def measure(self, s: float, y_measured) -> bool:
        """A measurement of the current layer at path position s (m)."""
        y = _valid_y(y_measured)
        if y is None or not math.isfinite(s):
            return False
        self._meas.append((float(s), y))
        ff = self.feedforward.at(self.direction, s) if self.learn else None
        return self.observer.measure(s, y, ff)

    def finish_layer(self) -> Optional[dict]:
        """Learn the feed-forward from the layer's measurements (when learning).

        Returns the layer's figures, or None when nothing was learned: the mean |error|
        (m, per channel) of the prediction on this layer's measurements without any
        feed-forward (``none``), with the profile it used (``used``) and with the profile
        before the last update of this direction (``previous``; absent on the first), so
        ``used < previous`` says that the last update lowered this layer's error.
        """
        if not self.learn or len(self._rec) < 2 or not self._meas:
            return None
        rs = np.array([r[0] for r in self._rec])
        ry = np.array([r[1] for r in self._rec])
        rc = np.array([r[2] for r in self._rec])
        ms = np.array([m[0] for m in self._meas])
        my = np.array([m[1] for m in self._meas])
        order = np.argsort(rs)
        keep = (ms >= rs[order[0]]) & (ms <= rs[order[-1]])
        if not np.any(keep):
            return None
        ms, my = ms[keep], my[keep]

        def along(values):
            return np.stack([np.interp(ms, rs[order], values[order, c]) for c in range(2)],
                            axis=1)

        r = self.direction
        ff = self.feedforward
        used = np.stack([ff.at(r, x) for x in ms])
        # error of the model plus the observer alone, at the measured positions
        base = my - along(ry) - (along(rc) - used)
        out = {'direction': r, 'samples': int(ms.size),
               'none': np.mean(np.abs(base), axis=0).tolist(),
               'used': np.mean(np.abs(base - used), axis=0).tolist()}
        prev = self._previous.get(r)
        if prev is not None:
            prof = np.stack([np.interp(ms, ff.grid, prev[:, c]) for c in range(2)], axis=1)
            out['previous'] = np.mean(np.abs(base - prof), axis=0).tolist()
        self._previous[r] = ff.profile[r].copy()
        ff.update(r, ms, base - used)
        self.history.append(out)
        return out

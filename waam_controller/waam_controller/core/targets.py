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

"""Slicing, previous-layer height maps and per-tick targets (paper Sections II.B and II.E).

Everything is indexed by the absolute path position s along the wall, in m, from 0 to
the wall length L, whatever the direction of the current layer: back-and-forth printing
runs s from 0 to L on even layers (direction +1) and from L to 0 on odd ones
(direction -1), so a height map recorded in one direction is used unchanged (no flipping
of arrays) in the other.  Heights are in m.
"""

import math
from typing import Callable, Optional, Sequence, Union

import numpy as np

__all__ = [
    'DH_MAX_TARGET',
    'increment_target',
    'LayerPlanner',
    'LayerRecorder',
    'PreviousLayer',
    'check_plan',
    'layer_direction',
    'check_reference_gain',
    'layer_target',
    'reference_offset',
    'scanner_position',
    'target_position',
]

#: Default cap on the per-layer height target dh*, m (about twice the nominal 1.8 mm).
DH_MAX_TARGET = 0.004

Profile = Union[Callable[[np.ndarray], np.ndarray], Sequence[float], np.ndarray]


_F64 = np.dtype(float)


def _scalar(x) -> Optional[float]:
    """x as a Python float when it is one real number (float, int, np.float64, a float64
    0-d array), else None."""
    t = type(x)
    if t is float:
        return x
    if t is np.float64 or t is int:
        return float(x)
    if t is np.ndarray and x.ndim == 0 and x.dtype == _F64:
        return float(x)
    return None


def layer_direction(i: int) -> int:
    """Travel direction of layer i under back-and-forth printing: +1 (even), -1 (odd)."""
    return 1 if int(i) % 2 == 0 else -1


class LayerPlanner:
    """Slice a thin wall into layers and give the cumulative target height h^(i)*(s).

    Args:
        length: wall length L, m (> 0).
        width: target bead width w*, m (> 0).
        total_height: final wall height H, m (> 0), for the default rectangular wall.
        layer_height: nominal layer height, m (> 0).
        profile: None for a rectangle of height total_height, or the final height
            profile h_final*(s) in m, given as a callable of s (m, array in, array out),
            as a pair (s_samples, h_samples), or as a 1-D array of heights sampled evenly
            on [0, L].  With a profile, ``total_height`` is replaced by its maximum H.

    Layer i (0-based) targets h^(i)*(s) = h_final*(s) * min((i + 1) layer_height, H) / H,
    which for the rectangle is min((i + 1) layer_height, H): full layers, then a thinner
    last one.  A non-rectangular profile is thus built with layers that are thinner where
    the final part is lower, rather than with layers that stop (a single bead cannot
    deposit nothing at one point of a pass).
    """

    def __init__(self, length: float = 0.110, width: float = 0.0052,
                 total_height: float = 0.050, layer_height: float = 0.0018,
                 profile: Optional[Profile] = None, n_profile_samples: int = 2001):
        for name, v in (('length', length), ('width', width), ('layer_height', layer_height)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f'LayerPlanner.{name} = {v!r} is invalid; allowed: > 0 (m)')
        self.length = float(length)
        self.width = float(width)
        self.layer_height = float(layer_height)
        self._profile = None
        if profile is None:
            if not (math.isfinite(total_height) and total_height > 0):
                raise ValueError(
                    f'LayerPlanner.total_height = {total_height!r} is invalid; allowed: > 0 (m)')
            self.total_height = float(total_height)
        else:
            self._profile = self._make_profile(profile)
            grid = np.linspace(0.0, self.length, int(n_profile_samples))
            h = self._profile(grid)
            if h.shape != grid.shape or not np.all(np.isfinite(h)) or np.any(h < 0) or \
                    np.max(h) <= 0:
                raise ValueError('LayerPlanner.profile is invalid; allowed: finite heights '
                                 '>= 0 (m) over [0, length], not all zero')
            self.total_height = float(np.max(h))
        self.n_layers = int(math.ceil(self.total_height / self.layer_height - 1e-9))

    def _make_profile(self, profile: Profile) -> Callable[[np.ndarray], np.ndarray]:
        if callable(profile):
            def f(s):
                s = np.asarray(s, dtype=float)
                try:
                    out = np.asarray(profile(s), dtype=float)
                    if out.shape == s.shape:
                        return out
                except (TypeError, ValueError):
                    pass
                return np.vectorize(lambda x: float(profile(x)), otypes=[float])(s)
            return f
        if isinstance(profile, (tuple, list)) and len(profile) == 2 and \
                np.ndim(profile[0]) == 1 and np.ndim(profile[1]) == 1:
            s_p = np.asarray(profile[0], dtype=float)
            h_p = np.asarray(profile[1], dtype=float)
        else:
            h_p = np.asarray(profile, dtype=float).reshape(-1)
            s_p = np.linspace(0.0, self.length, h_p.size)
        if s_p.shape != h_p.shape or s_p.size < 2 or not np.all(np.isfinite(s_p)):
            raise ValueError('LayerPlanner.profile is invalid; allowed: a callable, (s, h) '
                             'arrays of equal length >= 2, or >= 2 evenly spaced heights')
        order = np.argsort(s_p, kind='stable')
        s_p, h_p = s_p[order], h_p[order]
        return lambda s: np.interp(np.asarray(s, dtype=float), s_p, h_p)

    def final_height(self, s) -> np.ndarray:
        """Final target height h_final*(s), m; s in m is clipped to [0, L]."""
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        if self._profile is None:
            h = np.full_like(s, self.total_height)
        else:
            h = self._profile(s)
        return np.where(np.isnan(s), np.nan, h)

    def target_height(self, i: int, s) -> np.ndarray:
        """Cumulative target height h^(i)*(s) after layer i (0-based), m.

        i < 0 gives 0 (the substrate); i >= n_layers gives the final height.  Scalar s
        gives a 0-d array (use float()); NaN s gives NaN.
        """
        level = min(max(int(i) + 1, 0) * self.layer_height, self.total_height)
        return self.final_height(s) * (level / self.total_height)

    def direction(self, i: int) -> int:
        """Travel direction of layer i: +1 from s = 0 to L, -1 from L to 0."""
        return layer_direction(i)

    def start_position(self, i: int) -> float:
        """Path position where layer i starts, m."""
        return 0.0 if layer_direction(i) > 0 else self.length


class PreviousLayer:
    """Measured total heights h^(i-1)(s) of the previous layer, m, at absolute s, m.

    Samples may come in any order (a layer printed in direction -1 records s decreasing);
    non-finite samples are dropped and samples at the same s are averaged.  An empty map
    (no valid sample) reports ``empty`` and evaluates to NaN; ``substrate()`` is the map
    of the bare build plate, 0 everywhere, used before layer 0.
    """

    def __init__(self, s_meas: Sequence[float] = (), h_meas: Sequence[float] = (),
                 substrate: bool = False):
        s = np.asarray(s_meas, dtype=float).reshape(-1)
        h = np.asarray(h_meas, dtype=float).reshape(-1)
        if s.shape != h.shape:
            raise ValueError(f'PreviousLayer: s_meas ({s.size}) and h_meas ({h.size}) '
                             'must have the same length')
        keep = np.isfinite(s) & np.isfinite(h)
        s, h = s[keep], h[keep]
        if s.size:
            s_u, inv, counts = np.unique(s, return_inverse=True, return_counts=True)
            h_u = np.bincount(inv, weights=h) / counts
        else:
            s_u, h_u = s, h
        self.s = s_u
        self.h = h_u
        self.is_substrate = bool(substrate)

    @classmethod
    def substrate(cls) -> 'PreviousLayer':
        """The build plate: h = 0 at every s."""
        return cls(substrate=True)

    @property
    def empty(self) -> bool:
        """True when there is no valid sample (and this is not the substrate)."""
        return not self.is_substrate and self.s.size == 0

    def at(self, s) -> np.ndarray:
        """Height at path position(s) s, m: linear interpolation, end values held outside."""
        x = _scalar(s)
        if x is not None:  # one position (the per-tick case): a 0-d array, as below
            if x != x:
                return np.array(np.nan)
            if self.is_substrate:
                return np.array(0.0)
            if self.s.size == 0:
                return np.array(np.nan)
            return np.array(np.interp(x, self.s, self.h))
        s = np.asarray(s, dtype=float)
        if self.is_substrate:
            return np.where(np.isnan(s), np.nan, 0.0)
        if self.s.size == 0:
            return np.full_like(s, np.nan)
        out = np.interp(s, self.s, self.h)
        return np.where(np.isnan(s), np.nan, out)


class LayerRecorder:
    """Accumulate (s, h) measurements during a layer, then freeze them as a PreviousLayer."""

    def __init__(self):
        self._s = []
        self._h = []

    def add(self, s, h) -> None:
        """Record total height(s) h, m, measured at absolute path position(s) s, m."""
        self._s.extend(np.atleast_1d(np.asarray(s, dtype=float)).tolist())
        self._h.extend(np.atleast_1d(np.asarray(h, dtype=float)).tolist())

    def __len__(self) -> int:
        return len(self._s)

    def finish(self) -> PreviousLayer:
        """The recorded map; the recorder is emptied for the next layer."""
        prev = PreviousLayer(self._s, self._h)
        self._s, self._h = [], []
        return prev


def increment_target(h_star, h_prev, dh_max_target: float = DH_MAX_TARGET) -> np.ndarray:
    """dh* = h^(i)*(s) - h^(i-1)(s) clipped to [0, dh_max_target], m (see layer_target)."""
    a, b = _scalar(h_star), _scalar(h_prev)
    if a is not None and b is not None:
        cap = float(dh_max_target)
        if math.isfinite(cap) and cap >= 0.0:
            # np.clip on one value (NaN kept, as np.clip does), as an np.float64 like it.
            d = a - b
            d = d if (d != d or not d < 0.0) else 0.0
            return np.float64(d if (d != d or not d > cap) else cap)
    return np.clip(np.asarray(h_star, dtype=float) - np.asarray(h_prev, dtype=float), 0.0,
                   float(dh_max_target))


def check_reference_gain(gain, name: str = 'layer reference gain') -> float:
    """`gain` as a float when it is a number in [0, 1], else ValueError naming `name`."""
    if isinstance(gain, bool) or not isinstance(gain, (int, float)) or \
            not (math.isfinite(gain) and 0.0 <= gain <= 1.0):
        raise ValueError('%s %r is invalid; allowed: [0, 1]' % (name, gain))
    return float(gain)


def reference_offset(planner: LayerPlanner, i: int, prev: Optional[PreviousLayer],
                     gain: float = 0.0, previous_offset: float = 0.0) -> float:
    """How far layer i's target height lies below the plan's h^(i)*(s), m.

    The wall's lag behind the plan after layer i - 1 is the median over its measured map of
    h^(i-1)*(s) - h^(i-1)(s) (negative when it leads).  The offset follows that lag with
    ``gain`` in [0, 1]: o_i = o_{i-1} + gain (lag - o_{i-1}), from ``previous_offset``
    (o_{i-1}).  gain 0 keeps the plan (the paper): a wall that lags or leads it everywhere
    asks for its whole deficit (clipped to [0, dh_max_target]) or surplus at every point,
    and a plant that cannot close it sits at a corner of the box along the whole path,
    where no point is levelled against another.  gain 1 lays each layer one layer height
    on top of the wall as laid.  In between, a lag the controller closes fades from the
    offset, and one it cannot close moves the reference to the wall within a few layers.
    Either way the target still raises the points below the wall's level (the wall ends)
    and lowers those above it.  A plan that is met leaves the offset where it is; layer
    0, the substrate and an empty map give ``previous_offset``.
    """
    g = check_reference_gain(gain)
    o = float(previous_offset)
    if not math.isfinite(o):
        raise ValueError('previous reference offset %r is invalid; allowed: finite (m)'
                         % (previous_offset,))
    if g == 0.0 or int(i) <= 0 or prev is None or prev.empty or prev.is_substrate:
        return o
    lag = float(np.median(planner.target_height(int(i) - 1, prev.s) - prev.h))
    return lag if g == 1.0 else o + g * (lag - o)


def layer_target(planner: LayerPlanner, i: int, prev: Optional[PreviousLayer], s,
                 dh_max_target: float = DH_MAX_TARGET,
                 width: Optional[float] = None, offset: float = 0.0) -> np.ndarray:
    """Per-tick target y* = [h^(i)*(s) - h^(i-1)(s), w*] in m (paper Section II.E).

    Args:
        planner: the slicing plan.
        i: current layer index (0-based).
        prev: measured map of layer i - 1; for i == 0 the substrate is used whatever is
            given.  None or an empty map (scanner data lost for a whole layer) falls back
            to the plan h^(i-1)*(s), i.e. assumes the previous layer met its target.
        s: absolute path position(s), m (scalar or array).
        dh_max_target: upper cap on dh*, m.
        width: w*, m; default planner.width.
        offset: m taken off the plan's h^(i)*(s) (`reference_offset`; 0: the plan).

    Returns:
        shape (2,) for scalar s, (N, 2) for N positions.  dh* is clipped to
        [0, dh_max_target]: material cannot be removed, so an overshoot of the plan asks
        for the least deposition rather than a negative one, and a large deficit (a deep
        spot, or a scanner dropout reading low) is made up over several layers instead of
        driving the inputs to their bounds and overheating the wall in one pass.  NaN s
        gives a NaN target, which the supervisor rejects.
    """
    s_arr = np.asarray(s, dtype=float)
    if int(i) <= 0:
        h_prev = PreviousLayer.substrate().at(s_arr)
    elif prev is None or prev.empty:
        h_prev = planner.target_height(int(i) - 1, s_arr)
        h_prev = np.where(np.isnan(s_arr), np.nan, h_prev)
    else:
        h_prev = prev.at(s_arr)
    h_star = planner.target_height(int(i), s_arr)
    if offset:
        h_star = h_star - float(offset)
    dh = increment_target(h_star, h_prev, dh_max_target)
    w = planner.width if width is None else float(width)
    return np.stack([dh, np.full_like(dh, w)], axis=-1)


def target_position(s_now: float, v_T: float, period: float, direction: int,
                    length: float) -> float:
    """Where the torch will be at the end of the coming period, m, clamped to [0, L].

    s_{k+1} = s_k + direction v_T t_s (paper Section II.A).  v_T (m/s) is the speed known
    at decision time, i.e. that of u_{k-1}; negative speeds count as 0.  Non-finite
    inputs give NaN.
    """
    if direction not in (1, -1):
        raise ValueError(f'target_position: direction = {direction!r}; allowed: +1 or -1')
    if not all(math.isfinite(x) for x in (s_now, v_T, period, length)):
        return float('nan')
    s_next = s_now + direction * max(v_T, 0.0) * period
    return float(min(max(s_next, 0.0), length))


def scanner_position(s_torch, offset: float, direction: int):
    """Absolute path position the trailing scanner sees, m: s_torch - direction offset.

    offset (m) is the scanner's distance behind the torch.  Not clamped: a position
    outside [0, L] means the scanner is off the wall (at the start of a layer) and its
    reading should be dropped by the caller.
    """
    if direction not in (1, -1):
        raise ValueError(f'scanner_position: direction = {direction!r}; allowed: +1 or -1')
    return np.asarray(s_torch, dtype=float) - direction * float(offset)


#: Longest layer path a plan may give, m.
MAX_PATH_LENGTH = 10.0


def check_plan(path_length, direction, s, target_height, previous_height,
               target_width) -> Optional[str]:
    """Why a layer plan cannot be used (a sentence), or None when it can.

    SI units: a finite path length in (0, MAX_PATH_LENGTH] m, direction +1 or -1, the
    grid ``s`` non-empty, finite, non-decreasing and within [0, L], the two height arrays
    of the same length and finite, a finite target width >= 0 (0: the nominal one).
    """
    try:
        length = float(path_length)
        s = np.asarray(s, dtype=float).reshape(-1)
        th = np.asarray(target_height, dtype=float).reshape(-1)
        ph = np.asarray(previous_height, dtype=float).reshape(-1)
        width = float(target_width)
    except (TypeError, ValueError) as err:
        return 'unreadable plan (%s)' % err
    if not (math.isfinite(length) and 0.0 < length <= MAX_PATH_LENGTH):
        return 'path_length %r m is outside (0, %g] m' % (length, MAX_PATH_LENGTH)
    if int(direction) not in (1, -1):
        return 'direction %r is not +1 or -1' % direction
    if s.size == 0:
        return 'the grid s is empty'
    if th.shape != s.shape or ph.shape != s.shape:
        return ('s, target_height and previous_height differ in length (%d, %d, %d)'
                % (s.size, th.size, ph.size))
    if not (np.all(np.isfinite(s)) and np.all(np.isfinite(th)) and np.all(np.isfinite(ph))):
        return 's, target_height or previous_height is not finite'
    if np.any(np.diff(s) < 0) or s[0] < -1e-9 or s[-1] > length + 1e-9:
        return 'the grid s is not sorted within [0, path_length]'
    if not (math.isfinite(width) and width >= 0.0):
        return 'target_width %r m is not finite and >= 0' % width
    return None

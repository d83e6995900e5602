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

"""End programs: the arc-on and arc-off transients of every layer, squared layer to layer.

The one-step controller acts on the model's sensitivity along the path; at the wall ends
the arc-on and arc-off transients decide the bead, and the travel speed alone cannot
square them (at arc off the torch is at rest a moment later, and the crater forms behind
it).  Power sources and robots have programs for exactly this (start programs: hot start,
a wire-feed ramp, a faster start travel; crater-fill programs: the arc held at the path
end at a final wire feed for a crater-fill time).  Two bounded decisions per wall end:

- **start program** (arc on at this end): the commanded torch speed is multiplied by
  m(d) = 1 + (m_s - 1) (1 - d / l_s) over the first ``start_length`` l_s of travel (d:
  distance from the arc-on point), m_s in ``start_factor_range``; m_s > 1 lays less at the
  start (the melt at ignition and the cold start lay a hump), m_s < 1 lays more.  The
  result is held in the input box and within the rate limit of the command before it.
- **crater fill** (arc off at this end): at the path end the torch is held with the arc
  on for t_cf in [0, ``crater_fill_time_max``] at v_W,cf = max(v_W,min,
  ``crater_fill_feed_ratio`` * v_W of the last period), then the arc goes off.

Directions alternate, so each physical end (index 0 at s = 0, 1 at s = L) is in turn a
start and a stop; each end keeps its own m_s and t_cf.  :class:`EndLearner` updates them
between layers from the measurement alone (iterative learning control, one trial per
two layers for each parameter): after a layer the measured total height h(s) before and
after it gives, for each end j, the layer's end increment relative to the middle,
Delta_j = mean(dh over the ``zone`` at j) - mean(dh over the middle), and the height the
end already lacked, E_j = mean(h before, zone) - mean(h before, middle).  The error of the
end's decision is e_j = Delta_j + ``level_gain`` * E_j (zero when the layer removes that
share of the step), and the parameter used at j moves by -gain * e_j / sensitivity, with
physical, model-free sensitivities:

- crater fill: the wire volume of one second, pi d^2 / 4 * v_W,cf, spread over the zone
  length times the end's measured width (deposition efficiency 1: at most the real one,
  so a step never overshoots on that account);
- start factor: -dh_mid times the mean of (1 - d / l_s) over the zone (deposit per length
  goes as 1 / v_T).

Each change is limited per layer (``max_change``); a parameter whose error changed sign on
each of its last two updates has its gain halved (down to 1/8: a convergence guard); a
layer whose end zone or middle holds less than ``min_valid`` valid readings leaves the
parameters as they were (freeze).  Units are SI (m, m/s, s).  Nothing here imports ROS.
"""

from dataclasses import dataclass, field
import math
from typing import Any, Dict, List, Mapping, Optional, Tuple

import numpy as np

__all__ = ['END_MODES', 'END_PARAMS', 'EndProgramConfig', 'LayerEnds', 'EndLearner',
           'start_multiplier', 'apply_start_program', 'crater_fill_feed',
           'check_start_program', 'plan_start_program']

#: bounds of a start program carried by a layer plan (the config's own are inside them)
START_FACTOR_LIMITS = (0.25, 4.0)
MAX_START_LENGTH = 0.05
MAX_CRATER_FILL_TIME = 10.0     # s, the longest arc-on time at rest a plan may ask for

END_MODES = ('off', 'fixed', 'learned')

#: parameter name (build_sequencer / waam offline) -> EndProgramConfig field.
END_PARAMS = {
    'end_program': 'mode', 'crater_fill_time': 'crater_fill_time',
    'crater_fill_time_max': 'crater_fill_time_max',
    'crater_fill_feed_ratio': 'crater_fill_feed_ratio',
    'start_factor': 'start_factor', 'start_factor_range': 'start_factor_range',
    'start_length': 'start_length', 'end_zone': 'zone', 'end_learning_gain': 'gain',
    'end_level_gain': 'level_gain', 'end_max_change': 'max_change',
    'wire_diameter': 'wire_diameter',
}


@dataclass
class EndProgramConfig:
    """End program settings, SI units.

    Attributes:
        mode: 'off' (no end program: the paper's layers), 'fixed' (``crater_fill_time``
            and ``start_factor`` at both ends, every layer) or 'learned' (those as the
            first layer's, then learned layer to layer by :class:`EndLearner`).
        crater_fill_time: t_cf at arc off, s, in [0, crater_fill_time_max].
        crater_fill_time_max: longest crater fill, s, in [0, 10] (the arc-on time at rest).
        crater_fill_feed_ratio: v_W,cf over the last period's v_W, in [0, 1] (held at
            v_W,min or above).
        start_factor: m_s, the start travel multiplier at arc on, in start_factor_range.
        start_factor_range: (min, max) of m_s, within [0.25, 4].
        start_length: l_s, the travel over which the multiplier returns to 1, m, in
            (0, 0.05].
        zone: length at each end the learner measures, m, in (0, 0.02].
        gain: learning gain, in (0, 1].
        level_gain: share of an end's height step removed per layer, in [0, 1].
        max_change: (s, 1): the largest change of t_cf and of m_s from one layer to the
            next, each > 0.
        wire_diameter: m, in (0, 0.005], for the crater fill's sensitivity.
        min_valid: share of valid readings an end zone and the middle need, in (0, 1].
    """

    mode: str = 'off'
    crater_fill_time: float = 0.0
    crater_fill_time_max: float = 3.0
    crater_fill_feed_ratio: float = 1.0
    start_factor: float = 1.0
    start_factor_range: Tuple[float, float] = (0.5, 2.0)
    start_length: float = 0.008
    zone: float = 0.005
    gain: float = 0.5
    level_gain: float = 0.5
    max_change: Tuple[float, float] = (0.5, 0.15)
    wire_diameter: float = 0.0012
    min_valid: float = 0.6

    def __post_init__(self):
        for name in ('start_factor_range', 'max_change'):
            value = getattr(self, name)
            try:
                setattr(self, name, tuple(float(v) for v in np.asarray(
                    value, dtype=float).reshape(-1)))
            except (TypeError, ValueError):
                pass  # validate() names it

    @classmethod
    def from_params(cls, params: Mapping[str, Any]) -> 'EndProgramConfig':
        """Build from parameters named as in END_PARAMS (other keys are ignored)."""
        return cls(**{f: params[n] for n, f in END_PARAMS.items() if n in params})

    @property
    def active(self) -> bool:
        return self.mode != 'off'

    def validate(self) -> 'EndProgramConfig':
        """Check every field; raise ValueError naming it and the allowed range."""
        def fail(name, value, allowed):
            err = ValueError(f'EndProgramConfig.{name} = {value!r} is invalid; '
                             f'allowed: {allowed}')
            err.field, err.value, err.allowed = name, value, allowed
            raise err

        def number(name, lo, hi, lo_open=False):
            v = getattr(self, name)
            ok = (isinstance(v, (int, float)) and not isinstance(v, bool)
                  and math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi)
            if not ok:
                fail(name, v, '%s%g, %g]' % ('(' if lo_open else '[', lo, hi))

        if self.mode not in END_MODES:
            fail('mode', self.mode, ', '.join(END_MODES))
        number('crater_fill_time_max', 0.0, MAX_CRATER_FILL_TIME)
        number('crater_fill_time', 0.0, self.crater_fill_time_max)
        number('crater_fill_feed_ratio', 0.0, 1.0)
        r = self.start_factor_range
        lo, hi = START_FACTOR_LIMITS
        if not (isinstance(r, tuple) and len(r) == 2 and all(math.isfinite(v) for v in r)
                and lo <= r[0] <= 1.0 <= r[1] <= hi):
            fail('start_factor_range', r, 'two numbers, %g <= min <= 1 <= max <= %g'
                 % (lo, hi))
        number('start_factor', r[0], r[1])
        number('start_length', 0.0, MAX_START_LENGTH, lo_open=True)
        number('zone', 0.0, 0.02, lo_open=True)
        number('gain', 0.0, 1.0, lo_open=True)
        number('level_gain', 0.0, 1.0)
        m = self.max_change
        if not (isinstance(m, tuple) and len(m) == 2
                and all(math.isfinite(v) and v > 0.0 for v in m)):
            fail('max_change', m, 'two numbers > 0 (s, 1)')
        number('wire_diameter', 0.0, 0.005, lo_open=True)
        number('min_valid', 0.0, 1.0, lo_open=True)
        return self


@dataclass
class LayerEnds:
    """The end programs of one layer (SI units)."""

    start_end: int               # 0: the layer starts at s = 0, 1: at s = L
    stop_end: int
    start_factor: float          # m_s
    start_length: float          # m, l_s
    crater_fill_time: float      # s, t_cf
    crater_fill_feed_ratio: float


#: build_sequencer parameter -> EndProgramConfig field of the end program it sets
SEQUENCER_END_PARAMS = {
    'end_program': 'mode', 'start_factor': 'start_factor',
    'start_factor_range': 'start_factor_range', 'start_length': 'start_length',
    'end_zone': 'zone', 'end_learning_gain': 'gain', 'end_level_gain': 'level_gain',
    'start_factor_max_change': 'max_change', 'crater_fill_time': 'crater_fill_time',
    'crater_fill_time_max': 'crater_fill_time_max',
    'crater_fill_feed_ratio': 'crater_fill_feed_ratio',
}


def sequencer_end_config(p: Mapping[str, Any]) -> EndProgramConfig:
    """The end programs of build_sequencer's parameters, checked by
    :meth:`EndProgramConfig.validate`; ValueError naming the bad parameter, its value and
    what is allowed."""
    cfg = EndProgramConfig(mode=p['end_program'], crater_fill_time=p['crater_fill_time'],
                           crater_fill_time_max=p['crater_fill_time_max'],
                           crater_fill_feed_ratio=p['crater_fill_feed_ratio'],
                           start_factor=p['start_factor'],
                           start_factor_range=p['start_factor_range'],
                           start_length=p['start_length'], zone=p['end_zone'],
                           gain=p['end_learning_gain'], level_gain=p['end_level_gain'],
                           max_change=(p['crater_fill_max_change'],
                                       p['start_factor_max_change']))
    try:
        return cfg.validate()
    except ValueError as err:
        field = getattr(err, 'field', None)
        name = {f: n for n, f in SEQUENCER_END_PARAMS.items()}.get(field)
        if name is None:
            raise
        raise ValueError("parameter '%s': value %r is not allowed; allowed: %s"
                         % (name, p[name], err.allowed)) from None


def learn_end_programs(learner: 'EndLearner', layer: int, direction: int, s, before,
                       after, width, crater_feed: Optional[float] = None) -> str:
    """One update of `learner` from a layer record: the measured wall top `before` the
    layer (0 on the substrate; NaN where unread: a previous layer without any reading
    leaves the programs as they are) and `after` it at the record's positions `s`, its
    width, and the wire feed of its crater fill [m/s] (None: the crater fill is not
    learned). Returns what it did, as a sentence for the log."""
    rec = learner.update(layer, direction, np.asarray(s, dtype=float),
                         np.asarray(before, dtype=float), np.asarray(after, dtype=float),
                         np.asarray(width, dtype=float), crater_feed=crater_feed)
    if rec is None:
        return ''
    if rec.get('frozen'):
        return 'end programs kept (%s)' % rec.get('reason', 'frozen')
    start, stop = (0, 1) if direction > 0 else (1, 0)
    name = ('s = 0', 's = L')
    return ('start program at the %s end %.3f (its end %+.2f mm from the middle); crater '
            'fill at the %s end %.2f s (its end %+.2f mm)'
            % (name[start], learner.start[start].value,
               1e3 * rec['end%d' % start]['step_m'], name[stop],
               learner.crater[stop].value, 1e3 * rec['end%d' % stop]['step_m']))


def check_start_program(start_factor, start_length) -> Optional[str]:
    """Why a layer plan's start program cannot be used (a sentence), or None: the
    start length l_s finite in [0, 0.05] m (0: no start program) and, with l_s > 0, the
    factor m_s finite in [0.25, 4]."""
    try:
        m, ls = float(start_factor), float(start_length)
    except (TypeError, ValueError) as err:
        return 'unreadable start program (%s)' % err
    if not (math.isfinite(ls) and 0.0 <= ls <= MAX_START_LENGTH):
        return 'start_length %r m is outside [0, %g] m' % (ls, MAX_START_LENGTH)
    lo, hi = START_FACTOR_LIMITS
    if ls > 0.0 and not (math.isfinite(m) and lo <= m <= hi):
        return 'start_factor %r is outside [%g, %g]' % (m, lo, hi)
    return None


def plan_start_program(direction: int, start_factor: float,
                       start_length: float) -> Optional[LayerEnds]:
    """The start program a layer plan carries (checked by :func:`check_start_program`)
    as the layer's ends, None when it carries none (start_length 0 or m_s 1)."""
    if float(start_length) <= 0.0 or float(start_factor) == 1.0:
        return None
    start, stop = (0, 1) if int(direction) >= 0 else (1, 0)
    return LayerEnds(start, stop, float(start_factor), float(start_length), 0.0, 1.0)


def start_multiplier(distance: float, start_factor: float, start_length: float) -> float:
    """m(d) of the start program at `distance` [m] from the arc-on point."""
    if not (math.isfinite(distance) and start_length > 0.0):
        return 1.0
    f = max(0.0, 1.0 - max(distance, 0.0) / start_length)
    return 1.0 + (start_factor - 1.0) * f


def apply_start_program(u, distance: float, ends: Optional[LayerEnds], u_min, u_max,
                        u_before=None, max_increment=None) -> np.ndarray:
    """The command with the start program applied: v_T times m(d), held in [u_min, u_max]
    and, where `u_before` (the command sent the period before; at arc on the layer's start
    input) and `max_increment` are given, within that rate limit of it, also past the
    program's length, where the command returns to u at that rate.  v_W is left as it
    is."""
    u = np.array(u, dtype=float)
    if ends is None or ends.start_factor == 1.0:
        return u
    past = not distance < ends.start_length
    if past and (u_before is None or max_increment is None):
        return u
    v = u[0] * (1.0 if past else start_multiplier(distance, ends.start_factor,
                                                   ends.start_length))
    if u_before is not None and max_increment is not None:
        d = float(max_increment[0])
        v = min(max(v, float(u_before[0]) - d), float(u_before[0]) + d)
    u[0] = min(max(v, float(u_min[0])), float(u_max[0]))
    return u


def crater_fill_feed(ends: LayerEnds, last_wire_feed: float, wire_feed_min: float) -> float:
    """v_W,cf [m/s] of `ends`' crater fill (:func:`fill_feed`)."""
    return fill_feed(ends.crater_fill_feed_ratio, last_wire_feed, wire_feed_min)


def fill_feed(ratio: float, last_wire_feed: float, wire_feed_min: float) -> float:
    """v_W,cf [m/s]: `ratio` of the last period's v_W, at least v_W,min, at most that
    v_W (a crater fill never feeds faster than the layer ended); a last v_W that is not a
    number gives v_W,min."""
    last = float(last_wire_feed) if math.isfinite(last_wire_feed) else wire_feed_min
    ratio = float(ratio) if math.isfinite(ratio) else 0.0
    return min(max(ratio * last, wire_feed_min), max(last, wire_feed_min))


def check_crater_fill(crater_fill_time, crater_fill_feed_ratio) -> Optional[str]:
    """Why a layer plan's crater fill cannot be used (a sentence), or None: t_cf finite in
    [0, MAX_CRATER_FILL_TIME] s (0: none) and, with t_cf > 0, the feed ratio in [0, 1]."""
    try:
        t, r = float(crater_fill_time), float(crater_fill_feed_ratio)
    except (TypeError, ValueError) as err:
        return 'unreadable crater fill (%s)' % err
    if not (math.isfinite(t) and 0.0 <= t <= MAX_CRATER_FILL_TIME):
        return 'crater_fill_time %r s is outside [0, %g] s' % (t, MAX_CRATER_FILL_TIME)
    if t > 0.0 and not (math.isfinite(r) and 0.0 <= r <= 1.0):
        return 'crater_fill_feed_ratio %r is outside [0, 1]' % (r,)
    return None


@dataclass
class _Param:
    value: float
    gain_scale: float = 1.0
    errors: List[float] = field(default_factory=list)


class EndLearner:
    """The end programs of a build: chosen per layer, learned from the measured heights."""

    def __init__(self, config: EndProgramConfig, length: float):
        self.config = config.validate()
        self.length = float(length)
        if not (math.isfinite(self.length) and self.length > 4.0 * config.zone):
            raise ValueError('EndLearner: path length %r m is too short for an end zone of '
                             '%g m' % (length, config.zone))
        self.crater = [_Param(config.crater_fill_time), _Param(config.crater_fill_time)]
        self.start = [_Param(config.start_factor), _Param(config.start_factor)]
        self.log: List[Dict[str, Any]] = []
        self.frozen = 0

    def for_layer(self, direction: int) -> Optional[LayerEnds]:
        """The programs of the next layer in `direction` (+1: s = 0 -> L); None when off."""
        if not self.config.active:
            return None
        start, stop = (0, 1) if direction >= 0 else (1, 0)
        return LayerEnds(start, stop, self.start[start].value, self.config.start_length,
                         self.crater[stop].value, self.config.crater_fill_feed_ratio)

    def _zones(self, s):
        z = self.config.zone
        margin = min(0.015, 0.25 * self.length)
        mid = (s >= margin) & (s <= self.length - margin)
        return [s <= z, s >= self.length - z], mid

    def update(self, layer: int, direction: int, s, h_before, h_after, width=None,
               crater_feed: Optional[float] = None) -> Optional[Dict[str, Any]]:
        """Learn from layer `layer` (laid in `direction` with the programs of
        ``for_layer(direction)``): total heights h(s) [m] before and after it at the
        positions `s` [m] (NaN: no valid reading; `h_before` all zero for the first layer
        on the substrate), the layer's width [m] at s, and the wire feed of its crater fill
        [m/s].  Returns the record of the update (also appended to ``log``), None when the
        mode is not 'learned'."""
        cfg = self.config
        if cfg.mode != 'learned':
            return None
        ends = self.for_layer(direction)
        s = np.asarray(s, dtype=float).reshape(-1)
        hb = np.asarray(h_before, dtype=float).reshape(-1)
        ha = np.asarray(h_after, dtype=float).reshape(-1)
        w = (np.full_like(s, np.nan) if width is None
             else np.asarray(width, dtype=float).reshape(-1))
        record: Dict[str, Any] = {'layer': int(layer), 'direction': int(direction),
                                  'frozen': False}
        if not (s.shape == hb.shape == ha.shape == w.shape) or s.size == 0:
            record.update(frozen=True, reason='s, heights and width differ in length')
            return self._frozen(record)
        dh = ha - hb
        good = np.isfinite(s) & np.isfinite(dh) & np.isfinite(hb)
        zones, mid = self._zones(np.where(np.isfinite(s), s, -1.0))
        for name, m in (('middle', mid), ('end 0', zones[0]), ('end 1', zones[1])):
            if m.sum() == 0 or good[m].mean() < cfg.min_valid:
                record.update(frozen=True, reason='too few valid readings in the %s' % name)
                return self._frozen(record)
        dh_mid = float(np.mean(dh[mid & good]))
        hb_mid = float(np.mean(hb[mid & good]))
        if not dh_mid > 0.0:
            record.update(frozen=True, reason='no deposit in the middle (dh %.2e m)' % dh_mid)
            return self._frozen(record)
        for j in (0, 1):
            zone = zones[j] & good
            delta = float(np.mean(dh[zone])) - dh_mid
            step = float(np.mean(hb[zone])) - hb_mid
            err = delta + cfg.level_gain * step
            record['end%d' % j] = {'increment_m': delta, 'step_m': step, 'error_m': err}
            if j == ends.stop_end:
                wz = w[zones[j] & np.isfinite(w) & (w > 0.0)]
                width = float(np.mean(wz)) if wz.size else None
                feed = crater_feed if crater_feed is not None else float('nan')
                if width is None or not (math.isfinite(feed) and feed > 0.0):
                    record['end%d' % j]['crater_fill_time_s'] = self.crater[j].value
                    continue
                sens = (math.pi * cfg.wire_diameter ** 2 / 4.0 * feed) / (cfg.zone * width)
                self._learn(self.crater[j], err, sens, cfg.max_change[0],
                            0.0, cfg.crater_fill_time_max)
                record['end%d' % j]['crater_fill_time_s'] = self.crater[j].value
            else:
                x = np.linspace(0.0, cfg.zone, 21)
                share = float(np.mean(np.clip(1.0 - x / cfg.start_length, 0.0, 1.0)))
                sens = -dh_mid * share
                lo, hi = cfg.start_factor_range
                self._learn(self.start[j], err, sens, cfg.max_change[1], lo, hi)
                record['end%d' % j]['start_factor'] = self.start[j].value
        self.log.append(record)
        return record

    def _frozen(self, record):
        self.frozen += 1
        self.log.append(record)
        return record

    def _learn(self, p: _Param, err: float, sens: float, max_change: float,
               lo: float, hi: float) -> None:
        if not (math.isfinite(err) and math.isfinite(sens) and sens != 0.0):
            return
        p.errors.append(err)
        e = p.errors[-3:]
        if len(e) == 3 and e[0] * e[1] < 0.0 and e[1] * e[2] < 0.0:
            p.gain_scale = max(p.gain_scale * 0.5, 0.125)   # oscillating: slow down
        step = -self.config.gain * p.gain_scale * err / sens
        step = min(max(step, -max_change), max_change)
        p.value = min(max(p.value + step, lo), hi)

"""Model inputs beyond (v_T, v_W): the process context a cell already has.

A model declares its inputs by name (metadata ``inputs``); the first two are always the
controlled inputs ``v_T`` and ``v_W`` (m/s), the others are any of :data:`CONTEXT_NAMES`:

============== ====== ============================================================
name           unit   meaning (at the path position s of the sample)
============== ====== ============================================================
temperature    degC   temperature proxy behind the torch (thermal camera spot)
prev_dh        m      the previous layer's measured dh at the same s (same build)
prev2_dh       m      the measured dh of the layer before that, at the same s
prev_v_T       m/s    the previous layer's torch speed at the same s
dist_start     m      distance along the path from the arc-on end
dist_end       m      distance along the path to the arc-off end
direction      1      print direction, +1 or -1
layer          1      layer index within the build
============== ====== ============================================================

The controller's Jacobian J stays the sensitivity to (v_T, v_W): the context is measured
or known, not commanded.  A context value that is missing (NaN: no previous layer, no
thermal reading) enters the network at its training mean, i.e. as "typical".

Training data carry ``temperature`` (and optionally ``prev_dh``) as columns; the others are
derived from ``build``, ``layer``, ``direction`` and ``s`` by :func:`derive_context`.
Online, :class:`ContextTracker` builds the same vector from what the cell publishes.
Nothing here imports ROS or torch.
"""

import math
from typing import Dict, Iterable, List, Optional, Sequence as Seq, Tuple

import numpy as np

PAPER_INPUTS = ('v_T', 'v_W')
CONTEXT_NAMES = ('temperature', 'prev_dh', 'prev2_dh', 'prev_v_T', 'dist_start', 'dist_end',
                 'direction', 'layer')
INPUT_NAMES = PAPER_INPUTS + CONTEXT_NAMES
#: Context columns a data source may carry (the rest are derived).
MEASURED_CONTEXT = ('temperature', 'prev_dh')
#: Context derived from the layer layout alone.
DERIVED_CONTEXT = ('dist_start', 'dist_end', 'direction', 'layer')


def check_inputs(inputs: Iterable[str]) -> Tuple[str, ...]:
    """Validate a model's input names: v_T, v_W first, then distinct context names."""
    names = tuple(str(n) for n in inputs)
    if names[:2] != PAPER_INPUTS:
        raise ValueError(f'model inputs must start with v_T, v_W; got {list(names)}')
    extra = names[2:]
    bad = [n for n in extra if n not in CONTEXT_NAMES]
    if bad:
        raise ValueError(f'unknown model input(s) {bad}; allowed: {", ".join(INPUT_NAMES)}')
    if len(set(extra)) != len(extra):
        raise ValueError(f'model inputs repeat a name: {list(names)}')
    return names


def layer_geometry(s: np.ndarray, direction: int, length: float) -> Tuple[np.ndarray, np.ndarray]:
    """(dist_start, dist_end) in m for positions s (m) on a path of `length` m."""
    s = np.asarray(s, dtype=float)
    d0 = s if direction >= 0 else length - s
    d0 = np.clip(d0, 0.0, length)
    return d0, length - d0


def _profile(s, values) -> Optional[Tuple[np.ndarray, np.ndarray]]:
    """(s sorted, values) of the finite samples, or None (fewer than 2)."""
    s = np.asarray(s, dtype=float).reshape(-1)
    v = np.asarray(values, dtype=float).reshape(-1)
    if s.shape != v.shape:
        return None
    ok = np.isfinite(v) & np.isfinite(s)
    if ok.sum() < 2:
        return None
    order = np.argsort(s[ok], kind='stable')
    return s[ok][order], v[ok][order]


def _at(s, prof) -> np.ndarray:
    s = np.asarray(s, dtype=float)
    return np.interp(s, *prof) if prof is not None else np.full(s.shape, math.nan)


def derive_context(seqs: List, path_length: Optional[float] = None) -> None:
    """Fill each sequence's derived context in place (see the module table).

    ``prev_dh`` (``prev2_dh``, ``prev_v_T``) is the measured dh of layer - 1 (dh of layer - 2,
    torch speed of layer - 1) of the same build at the same s, interpolated over its finite
    samples; a sequence that already carries ``prev_dh`` keeps it.  The path length of a
    build is ``path_length`` or the largest s it reaches.
    """
    by_build: Dict[str, Dict[int, object]] = {}
    for q in seqs:
        by_build.setdefault(q.build, {})[q.layer] = q
    for build, layers in by_build.items():
        if path_length is not None:
            length = float(path_length)
        else:
            length = max((float(np.nanmax(q.s)) for q in layers.values() if len(q)), default=0.0)
        for layer, q in layers.items():
            t = len(q)
            ctx = q.context
            d0, d1 = layer_geometry(q.s, q.direction, length)
            ctx['dist_start'], ctx['dist_end'] = d0, d1
            ctx['direction'] = np.full(t, float(q.direction))
            ctx['layer'] = np.full(t, float(q.layer))
            p1, p2 = layers.get(layer - 1), layers.get(layer - 2)
            if 'prev_dh' not in ctx or not np.any(np.isfinite(ctx['prev_dh'])):
                ctx['prev_dh'] = _at(q.s, _profile(p1.s, p1.y[:, 0]) if p1 else None)
            ctx['prev2_dh'] = _at(q.s, _profile(p2.s, p2.y[:, 0]) if p2 else None)
            ctx['prev_v_T'] = _at(q.s, _profile(p1.s, p1.u[:, 0]) if p1 else None)


def input_matrix(q, inputs: Seq[str]) -> np.ndarray:
    """The model input ``[T, len(inputs)]`` of one sequence (NaN where context is missing)."""
    t = len(q)
    out = np.empty((t, len(inputs)))
    out[:, :2] = q.u
    for j, name in enumerate(inputs[2:], start=2):
        col = q.context.get(name)
        out[:, j] = math.nan if col is None else col
    return out


def available(seqs: Iterable, names: Seq[str] = CONTEXT_NAMES) -> List[str]:
    """The context names with at least one finite sample in ``seqs``."""
    seqs = list(seqs)
    return [n for n in names
            if any(n in q.context and np.any(np.isfinite(q.context[n])) for q in seqs)]


class ContextTracker:
    """The context vector of a model online, from what the cell publishes.

    Call ``start_layer`` at arc on (layer, direction, path length, and the previous layers'
    records (s, dh, v_T) if known), ``set_temperature`` with each thermal reading, then
    ``vector(s)`` for the context at path position s (m).  Values are in the units of the
    module table; unknown ones are NaN (the model uses its training mean).
    """

    def __init__(self, inputs: Seq[str]):
        self.names = check_inputs(inputs)[2:]
        self._buf = np.full(len(self.names), math.nan)
        self.layer, self.direction, self.length = 0, 1, 0.0
        self.temperature = math.nan
        self._prof = {}

    @property
    def empty(self) -> bool:
        return not self.names

    def start_layer(self, layer: int, direction: int, length: float,
                    previous=None, before_previous=None) -> None:
        """A new layer; `previous` and `before_previous` are (s, dh, v_T) of the records of
        layers - 1 and - 2 (m, m, m/s), or None."""
        self.layer = int(layer)
        self.direction = 1 if direction >= 0 else -1
        self.length = float(length) if math.isfinite(length) and length > 0 else 0.0
        p = {}
        if previous is not None:
            p['prev_dh'] = _profile(previous[0], previous[1])
            p['prev_v_T'] = _profile(previous[0], previous[2])
        if before_previous is not None:
            p['prev2_dh'] = _profile(before_previous[0], before_previous[1])
        self._prof = p

    def set_temperature(self, value: float) -> None:
        """Latest temperature proxy, degC (non-finite: unknown)."""
        self.temperature = float(value) if math.isfinite(value) else math.nan

    def vector(self, s: float) -> np.ndarray:
        """Context at path position s (m), in the model's order (a reused buffer)."""
        out = self._buf
        for j, name in enumerate(self.names):
            if name == 'temperature':
                v = self.temperature
            elif name in ('prev_dh', 'prev2_dh', 'prev_v_T'):
                prof = self._prof.get(name)
                v = (float(np.interp(s, *prof)) if prof is not None and math.isfinite(s)
                     else math.nan)
            elif name in ('dist_start', 'dist_end'):
                if not (math.isfinite(s) and self.length > 0):
                    v = math.nan
                else:
                    d0 = s if self.direction > 0 else self.length - s
                    d0 = min(max(d0, 0.0), self.length)
                    v = d0 if name == 'dist_start' else self.length - d0
            elif name == 'direction':
                v = float(self.direction)
            else:
                v = float(self.layer)
            out[j] = v
        return out

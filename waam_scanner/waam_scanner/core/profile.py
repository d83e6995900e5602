"""Synthetic laser-line profiles of a thin WAAM wall and robust geometry extraction.

A line scanner mounted behind the torch looks down on the freshly deposited
bead of a thin wall.  One scan is a *profile*: ``n_points`` samples of the
height ``z`` (m) at lateral positions ``y`` (m) across the wall, ``y`` running
from ``-half_span`` to ``+half_span``.  This module

* renders such profiles for a known bead (:func:`render_profile`), including
  the sensor artefacts the extractor has to survive (gaussian point noise,
  dropouts reported as NaN, occasional spikes), and
* reads the bead top height, width and lateral centre back out of a profile
  (:func:`extract_geometry`), marking any profile it cannot read as invalid
  with a reason instead of guessing a number.

Everything is plain numpy (no ROS) and in SI units (metres).  Both functions
are vectorised: a 160-point profile renders in a few tens of microseconds and
is extracted in roughly 100 us, which is enough for a 250 Hz Python node.

Rendered bead model (cross section of the top of a thin wall)::

            top_height  _.-'''-._            <- elliptical cap, height h_cap
                      .'         '.
    flank height z_f |             |         <- vertical flanks (hidden from
                     |             |            a scanner looking down)
    substrate_z  ____|             |____     <- plate far below the wall top
                     <-- width --->

* The cap is half an ellipse of semi-axes ``width / 2`` and ``h_cap`` on top
  of the flank height ``z_f = top_height - h_cap``.
* ``h_cap = cap_fraction * (top_height - prev_top_height)`` (default 0.5:
  the flanks of the new bead sit half a layer above the previous top, which
  is what a bead wetting the rounded previous layer looks like), limited to
  ``max_cap_aspect * width / 2`` so a tall first layer is not drawn as a
  needle.
* Outside ``|y - offset| > width / 2`` the scanner sees the plate at
  ``substrate_z``; the wall edges are vertical steps.
* With ``edge_mixing`` (default) a sample whose footprint (one sample pitch
  wide) straddles an edge returns the footprint-weighted mean of the two
  heights, the *mixed pixel* a real triangulation sensor reports at a depth
  discontinuity.  This carries the sub-sample edge position.  Without it the
  edge is only known to within one sample pitch (0.15 mm by default), and so
  is the width.
"""

from dataclasses import dataclass
import math
from typing import NamedTuple, Optional, Sequence, Tuple

import numpy as np

__all__ = [
    'ScannerParams',
    'Geometry',
    'INVALID_REASONS',
    'lateral_grid',
    'render_profile',
    'extract_geometry',
    'WindowMeasurement',
    'window_geometry',
]


@dataclass(frozen=True)
class ScannerParams:
    """Line-scanner model parameters (SI units).

    Attributes
    ----------
    n_points:
        Number of samples across the laser line.
    half_span:
        Half the lateral field of view (m); samples run from ``-half_span``
        to ``+half_span``.
    point_noise_std:
        Standard deviation of the gaussian height noise per sample (m).
    dropout_prob:
        Probability that a sample is missing (reported as NaN).
    outlier_prob:
        Probability that a sample is a spike (reflection artefact).
    substrate_z:
        Height of the plate seen beside the wall (m).
    outlier_amplitude:
        Spikes add a uniform offset in ``[-a, +a]`` with ``a`` this value (m).
    cap_fraction:
        Cap height as a fraction of the layer increment
        ``top_height - prev_top_height`` (-).
    max_cap_aspect:
        Upper bound on ``cap height / (width / 2)`` (-); 1.0 is a semicircle.
    edge_mixing:
        Model mixed pixels at the wall edges (see module docstring).
    """

    n_points: int = 160
    half_span: float = 0.012
    point_noise_std: float = 2e-5
    dropout_prob: float = 0.01
    outlier_prob: float = 0.002
    substrate_z: float = 0.0
    outlier_amplitude: float = 5e-3
    cap_fraction: float = 0.5
    max_cap_aspect: float = 1.0
    edge_mixing: bool = True

    def __post_init__(self) -> None:
        if int(self.n_points) != self.n_points or self.n_points < 1:
            raise ValueError('n_points must be a positive integer')
        for name in ('half_span', 'point_noise_std', 'outlier_amplitude', 'cap_fraction',
                     'max_cap_aspect', 'substrate_z'):
            if not math.isfinite(getattr(self, name)):
                raise ValueError('%s must be finite' % name)
        if not self.half_span > 0.0:
            raise ValueError('half_span must be > 0 (m)')
        if self.point_noise_std < 0.0 or self.outlier_amplitude < 0.0:
            raise ValueError('noise amplitudes must be >= 0 (m)')
        for name in ('dropout_prob', 'outlier_prob'):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError('%s must be in [0, 1]' % name)

    @property
    def pitch(self) -> float:
        """Lateral sample spacing (m)."""
        return 2.0 * self.half_span / max(self.n_points - 1, 1)


#: Every ``Geometry.reason`` :func:`extract_geometry` can return for an
#: invalid profile.  A valid profile has reason ``'ok'``.
INVALID_REASONS = (
    'bad_input',        # not convertible to a 1-D float array
    'length_mismatch',  # len(y) != len(z)
    'empty',            # no samples at all
    'oversized',        # more than max_points samples
    'all_nan',          # no sample with finite y and z
    'too_few_points',   # fewer than min_points usable samples
    'no_wall',          # flat profile: height step below min_step
    'no_edges',         # wall fills the whole span, neither edge visible
    'one_sided',        # only one edge visible within the span
    'edge_gap',         # an edge falls into a data gap wider than max_edge_gap
    'unclear_edge',     # no clean fall from wall top to floor at an edge
    'too_narrow',       # fewer than min_wall_points samples on the wall
    'out_of_range',     # top height outside [-max_abs_top, max_abs_top]
    'bad_result',       # numerically unusable result (defensive)
)


@dataclass(frozen=True)
class Geometry:
    """Bead geometry read from one profile.

    Attributes
    ----------
    valid:
        True when the profile could be read; then every field is finite and
        ``width > 0``.  When False, ``top_height``, ``width`` and ``center``
        are NaN.
    top_height:
        Height of the bead crown (m), same frame as the profile ``z``.
    width:
        Distance between the left and right wall edge (m).
    center:
        Lateral position of the wall centre (m), same frame as ``y``.
    n_points:
        Number of usable samples: finite, in range and not spikes (for the
        early input checks that cannot count them, 0).
    reason:
        ``'ok'`` when valid, else one of :data:`INVALID_REASONS`.
    """

    valid: bool
    top_height: float
    width: float
    center: float
    n_points: int
    reason: str

    @classmethod
    def invalid(cls, reason: str, n_points: int = 0) -> 'Geometry':
        """Build an invalid result (NaN geometry) with ``reason``."""
        nan = float('nan')
        return cls(False, nan, nan, nan, int(n_points), reason)


# --------------------------------------------------------------------------
# Rendering
# --------------------------------------------------------------------------

_GRID_CACHE = {}
_GRID_CACHE_SIZE = 16


def lateral_grid(params: ScannerParams) -> np.ndarray:
    """Return the (read-only, cached) lateral sample positions ``y`` (m)."""
    key = (int(params.n_points), float(params.half_span))
    grid = _GRID_CACHE.get(key)
    if grid is None:
        if len(_GRID_CACHE) >= _GRID_CACHE_SIZE:
            _GRID_CACHE.clear()
        grid = np.linspace(-key[1], key[1], key[0])
        grid.flags.writeable = False
        _GRID_CACHE[key] = grid
    return grid


def render_profile(top_height: float,
                   width: float,
                   prev_top_height: float,
                   params: Optional[ScannerParams] = None,
                   rng: Optional[np.random.Generator] = None,
                   lateral_offset: float = 0.0) -> Tuple[np.ndarray, np.ndarray]:
    """Render one synthetic laser-line profile across a thin wall.

    Parameters
    ----------
    top_height:
        Height of the bead crown (m).
    width:
        Bead (wall) width (m).  ``width <= 0`` renders a flat substrate.
    prev_top_height:
        Crown height of the previous layer (m); sets the flank height, see
        the module docstring.  Use ``params.substrate_z`` for the first layer.
    params:
        Scanner model; defaults to ``ScannerParams()``.
    rng:
        Random generator for noise, dropouts and spikes; a fresh
        ``np.random.default_rng()`` when None.
    lateral_offset:
        Lateral position of the wall centre in the scanner frame (m).

    Returns
    -------
    (y, z):
        Two new float64 arrays of length ``params.n_points``: lateral
        positions (m, ascending) and heights (m, NaN where dropped out).
    """
    p = params if params is not None else ScannerParams()
    if rng is None:
        rng = np.random.default_rng()
    y = lateral_grid(p)
    n = y.size
    sub = float(p.substrate_z)
    half_w = 0.5 * float(width)
    top = float(top_height)
    with np.errstate(all='ignore'):
        if half_w > 0.0 and math.isfinite(half_w) and math.isfinite(top):
            h_cap = p.cap_fraction * max(top - float(prev_top_height), 0.0)
            h_cap = min(h_cap, p.max_cap_aspect * half_w)
            z_flank = top - h_cap
            c = float(lateral_offset)
            left, right = c - half_w, c + half_w
            if p.edge_mixing and n > 1:
                # Footprint of each sample is one pitch wide; frac is the part of
                # the footprint on the wall, ye the centre of that part.
                half_pitch = 0.5 * p.pitch
                lo = np.maximum(y - half_pitch, left)
                hi = np.minimum(y + half_pitch, right)
                frac = np.clip((hi - lo) / (2.0 * half_pitch), 0.0, 1.0)
                ye = 0.5 * (lo + hi)
            else:
                frac = (np.abs(y - c) <= half_w).astype(np.float64)
                ye = y
            u = (ye - c) / half_w
            cap = z_flank + h_cap * np.sqrt(np.clip(1.0 - u * u, 0.0, 1.0))
            z = sub + frac * (cap - sub)
        else:
            z = np.full(n, sub)
    if p.point_noise_std > 0.0:
        z += rng.normal(0.0, p.point_noise_std, n)
    if p.outlier_prob > 0.0 or p.dropout_prob > 0.0:
        u01 = rng.random((3, n))
        if p.outlier_prob > 0.0:
            spikes = u01[0] < p.outlier_prob
            z[spikes] += (2.0 * u01[1, spikes] - 1.0) * p.outlier_amplitude
        if p.dropout_prob > 0.0:
            z[u01[2] < p.dropout_prob] = np.nan
    return y.copy(), z


# --------------------------------------------------------------------------
# Extraction
# --------------------------------------------------------------------------

def _median5(z: np.ndarray) -> np.ndarray:
    """Running median over 5 samples (edge-padded); ``z.size >= 1``."""
    n = z.size
    zp = np.empty(n + 4)
    zp[2:n + 2] = z
    zp[:2] = z[0]
    zp[n + 2:] = z[-1]
    stack = np.stack((zp[0:n], zp[1:n + 1], zp[2:n + 2], zp[3:n + 3], zp[4:n + 4]))
    stack.sort(axis=0)
    return stack[2]


def _spikes(z: np.ndarray, threshold: float, width: int) -> np.ndarray:
    """Mask of spikes ``width`` (1 or 2) samples wide.

    A sample (``width=1``) or a pair of adjacent samples (``width=2``) is a
    spike when it lies more than ``threshold`` above both bracketing
    neighbours, or more than ``threshold`` below both.  Monotone steps, i.e.
    the wall edges and any mixed pixel on them, are never flagged.
    """
    mask = np.zeros(z.size, dtype=bool)
    if z.size < width + 2:
        return mask
    a = z[:-1 - width]
    d = z[1 + width:]
    if width == 1:
        b_lo = b_hi = z[1:-1]
    else:
        b_lo = np.minimum(z[1:-2], z[2:-1])
        b_hi = np.maximum(z[1:-2], z[2:-1])
    flag = ((b_lo - np.maximum(a, d) > threshold)
            | (np.minimum(a, d) - b_hi > threshold))
    for k in range(width):
        mask[1 + k:z.size - width + k] |= flag
    return mask


_MAX_WALK = 8  # samples an edge crossing may lie beyond its start
_EDGE_REFINE_ITERS = 2  # wall-top extrapolation passes per edge


def _crossing(y: np.ndarray, z: np.ndarray, j: int, step: int,
              level: float) -> Tuple[float, int]:
    """Interpolated position where ``z`` falls through ``level``.

    Walks from index ``j`` in direction ``step`` (+1 right, -1 left) to the
    first sample below ``level`` (at most ``_MAX_WALK`` samples) and linearly
    interpolates between it and the sample before it.  Returns the position
    (m; NaN when no crossing is found) and the index of the last sample at or
    above ``level``.
    """
    n = z.size
    k = j
    if not z[k] >= level:
        return float(y[k]), k
    for _ in range(_MAX_WALK):
        k2 = k + step
        if not 0 <= k2 < n:
            return float('nan'), k
        if z[k2] < level:
            dz = z[k] - z[k2]
            t = (z[k] - level) / dz
            return float(y[k] + t * (y[k2] - y[k])), k
        k = k2
    return float('nan'), k


def _edge(y: np.ndarray, z: np.ndarray, i0: int, i1: int, step: int,
          floor: float) -> Tuple[float, float]:
    """Sub-sample position (m) of the left (``step=-1``) or right (+1) edge.

    The edge is where the profile falls through the level half way between
    the local floor and the wall top *at the edge*, linearly interpolated
    between the two bracketing samples.  The wall sample of the bracket may
    be a mixed pixel, so the wall top at the edge is taken from the two
    samples inward of it: first the nearer one's height, then (refined
    twice) their linear extrapolation to the edge, so that the rounded cap of
    a low wall does not pull the edge inward.  Returns the edge position
    (m, NaN if not found) and the wall top at the edge (m).
    """
    inner = i0 + 1 if step < 0 else i1 - 1
    if i1 == i0:
        inner = i0
    wall = float(z[inner])
    edge, k = _crossing(y, z, inner, step, 0.5 * (wall + floor))
    for _ in range(_EDGE_REFINE_ITERS):
        j1 = k - step
        j2 = j1 - step
        if not (i0 <= j1 <= i1 and i0 <= j2 <= i1):
            break
        z1 = float(z[j1])
        dy = y[j1] - y[j2]
        wall = z1
        if dy != 0.0:
            wall = z1 + (z1 - float(z[j2])) / dy * (edge - y[j1])
        wall = min(max(wall, 0.5 * (z1 + floor)), z1)
        edge, k = _crossing(y, z, j1, step, 0.5 * (wall + floor))
    return edge, wall



def _small_median(a: np.ndarray) -> float:
    """Median of a small non-empty array (cheaper than ``np.median``)."""
    s = np.sort(a)
    m = s.size // 2
    if s.size % 2:
        return float(s[m])
    return 0.5 * float(s[m - 1] + s[m])


def _quantile(a: np.ndarray, q: float) -> float:
    """Linearly interpolated ``q`` quantile (0..1) of a non-empty array."""
    s = np.sort(a)
    pos = q * (s.size - 1)
    i = int(pos)
    if i + 1 >= s.size:
        return float(s[-1])
    return float(s[i] + (pos - i) * (s[i + 1] - s[i]))


def _top_height(y: np.ndarray, z: np.ndarray, i0: int, i1: int, pk: int,
                pitch: float) -> float:
    """Crown height (m) from the wall samples ``z[i0:i1 + 1]``.

    The vertex of a least-squares parabola through the samples within 50 %
    of the wall half width (at least 2.5 pitches) around the highest
    median-filtered sample ``pk``, excluding the two outermost wall samples
    (possible mixed pixels).  A parabola fits the crown of an elliptical or
    parabolic cap to well under the noise (the vertex averages the noise of
    all fitted samples instead of picking the upper tail like a plain high
    percentile would).  When the crown is flat, the vertex falls outside the
    fitted samples or the fit is ill-posed, the 90th percentile of the wall
    interior is used instead.  The vertex is clamped to the range of the
    fitted samples.
    """
    radius = max(0.25 * (y[i1] - y[i0]), 2.5 * pitch)
    a = max(i0 + 1, int(np.searchsorted(y, y[pk] - radius, 'left')))
    b = min(i1, int(np.searchsorted(y, y[pk] + radius, 'right')))
    if b - a >= 5:
        yw = y[a:b] - y[pk]
        zw = z[a:b]
        scale = float(np.max(np.abs(yw)))
        if scale > 0.0:
            x = yw / scale
            z0 = float(zw.mean())
            dz = zw - z0
            x2 = x * x
            s1, s2, s3, s4 = float(x.sum()), float(x2.sum()), float(x2 @ x), float(x2 @ x2)
            t0, t1, t2 = float(dz.sum()), float(x @ dz), float(x2 @ dz)
            s0 = float(x.size)
            # Normal equations [s0 s1 s2; s1 s2 s3; s2 s3 s4] c = t (Cramer).
            m00 = s2 * s4 - s3 * s3
            m01 = s1 * s4 - s3 * s2
            m02 = s1 * s3 - s2 * s2
            det = s0 * m00 - s1 * m01 + s2 * m02
            if abs(det) > 1e-9 * s0 * s0 * s0:
                c0 = (t0 * m00 - s1 * (t1 * s4 - s3 * t2) + s2 * (t1 * s3 - s2 * t2)) / det
                c1 = (s0 * (t1 * s4 - s3 * t2) - t0 * m01 + s2 * (s1 * t2 - t1 * s2)) / det
                c2 = (s0 * (s2 * t2 - s3 * t1) - s1 * (s1 * t2 - t1 * s2)
                      + t0 * m02) / det
                if c2 < 0.0:
                    xv = -c1 / (2.0 * c2)
                    if -1.0 <= xv <= 1.0:
                        vertex = z0 + c0 + c1 * xv + c2 * xv * xv
                        lo = float(zw.min())
                        hi = float(zw.max())
                        return min(max(vertex, lo), hi)
    interior = z[i0 + 1:i1] if i1 - i0 >= 4 else z[i0:i1 + 1]
    return _quantile(interior, 0.9)


def extract_geometry(y,
                     z,
                     params: Optional[ScannerParams] = None,
                     min_points: int = 20,
                     max_points: int = 4096,
                     min_step: float = 2e-4,
                     min_wall_points: int = 3,
                     min_floor_points: int = 2,
                     max_edge_gap: float = 6e-4,
                     edge_contrast: float = 0.3,
                     spike_threshold: float = 2e-4,
                     max_abs_coord: float = 10.0,
                     max_abs_top: float = 1.0) -> Geometry:
    """Read bead top height, width and centre from one laser-line profile.

    Never raises for bad data: a profile that cannot be read is returned as
    ``Geometry(valid=False, ...)`` with NaN geometry and a ``reason`` from
    :data:`INVALID_REASONS`.

    Algorithm
    ---------
    1. Samples with non-finite ``y`` or ``z`` (dropouts) or with a coordinate
       beyond ``max_abs_coord`` are discarded.  Unsorted ``y`` is sorted
       (stable argsort) rather than rejected: the samples are still
       individually meaningful, and scanners that report right-to-left are
       then read the same as left-to-right ones.
    2. Spikes: samples standing out by more than ``spike_threshold`` above or
       below both neighbours (single samples, then adjacent pairs) are
       dropped like dropouts.  This never touches a monotone step, so wall
       edges and their mixed pixels survive; a running median would not
       preserve an edge next to a spike.
    3. Levels, from the 5-sample running median ``zm``: crown ``max(zm)``,
       floor the 10th percentile of ``zm``.  A step below ``min_step`` is a
       flat profile (``'no_wall'``).
    4. The wall is the run of ``zm`` above the mid level containing the
       highest sample.  A run without ``min_floor_points`` samples beyond it
       on a side is ``'one_sided'`` (``'no_edges'`` when on both sides).
    5. Each edge is where the profile falls through the level half way
       between the local floor (median of the samples just outside) and the
       wall top at the edge (extrapolated from the two wall samples inside
       the bracketing pair), linearly interpolated between the bracketing
       samples.  With mixed pixels this locates the edge to ~0.01 mm; with
       pure point sampling it is the midpoint of the bracketing samples
       (error up to half a pitch).
    6. Top height: vertex of a least-squares parabola through the crown,
       with the 90th percentile of the wall samples as fallback (see
       ``_top_height``).

    Parameters
    ----------
    y, z:
        Lateral positions (m) and heights (m) of the samples, 1-D, equal
        length.  NaN/inf samples are treated as dropouts.
    params:
        Scanner model; only used for the nominal sample pitch (m) that sizes
        the crown fit.  Defaults to the median sample spacing of the data.
    min_points:
        Minimum number of usable samples.
    max_points:
        Maximum accepted profile length (raw samples).
    min_step:
        Minimum wall-top-to-floor height step (m) to count as a wall.
    min_wall_points:
        Minimum number of samples on the wall.
    min_floor_points:
        Minimum number of floor samples beyond each edge.
    max_edge_gap:
        Largest lateral gap (m) between the two samples bracketing an edge.
    edge_contrast:
        Minimum fall across an edge, from the wall top at the edge to the
        floor just outside, as a fraction of the whole profile's height
        step (-).  Gentler falls are not edges.
    spike_threshold:
        Height (m) by which a sample (or pair) must stand out from both
        neighbours to be dropped as a spike.
    max_abs_coord:
        Samples with ``|y|`` or ``|z|`` above this (m) are discarded.
    max_abs_top:
        Sanity bound (m) on the absolute top height.

    Returns
    -------
    Geometry
        ``valid=True`` with finite ``top_height``, ``width > 0`` and
        ``center``, or ``valid=False`` with NaN geometry and a reason.
    """
    try:
        ya = np.asarray(y, dtype=np.float64)
        za = np.asarray(z, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        return Geometry.invalid('bad_input')
    if ya.ndim != 1 or za.ndim != 1:
        return Geometry.invalid('bad_input')
    if ya.size != za.size:
        return Geometry.invalid('length_mismatch')
    if ya.size == 0:
        return Geometry.invalid('empty')
    if ya.size > max_points:
        return Geometry.invalid('oversized')
    with np.errstate(all='ignore'):
        return _extract(ya, za, params, min_points, min_step, min_wall_points,
                        min_floor_points, max_edge_gap, edge_contrast,
                        spike_threshold, max_abs_coord, max_abs_top)


def _extract(ya, za, params, min_points, min_step, min_wall_points,
             min_floor_points, max_edge_gap, edge_contrast, spike_threshold,
             max_abs_coord, max_abs_top) -> Geometry:
    ok = (np.abs(ya) <= max_abs_coord) & (np.abs(za) <= max_abs_coord)
    n = int(np.count_nonzero(ok))
    if n == 0:
        return Geometry.invalid('all_nan')
    if n < max(min_points, 5):
        return Geometry.invalid('too_few_points', n)
    if n == ya.size:
        yv, zv = ya, za
    else:
        yv, zv = ya[ok], za[ok]
    if np.any(yv[1:] < yv[:-1]):
        order = np.argsort(yv, kind='stable')
        yv, zv = yv[order], zv[order]

    # Spike removal: single, paired, then again single spikes (the remainder
    # of a pair whose other half was taken as a single) are dropped.
    for spike_width in (1, 2, 1):
        spikes = _spikes(zv, spike_threshold, spike_width)
        if spikes.any():
            keep = ~spikes
            yv, zv = yv[keep], zv[keep]
    n = yv.size
    if n < max(min_points, 5):
        return Geometry.invalid('too_few_points', n)
    zm = _median5(zv)
    zc = zv

    # Levels.
    pk = int(np.argmax(zm))
    z_hi = float(zm[pk])
    z_lo = float(np.partition(zm, (n - 1) // 10)[(n - 1) // 10])
    if not z_hi - z_lo >= min_step:
        return Geometry.invalid('no_wall', n)
    mid = 0.5 * (z_lo + z_hi)

    # Wall run containing the crown.
    below = np.flatnonzero(zm < mid)
    k = int(np.searchsorted(below, pk))
    i0 = int(below[k - 1]) + 1 if k > 0 else 0
    i1 = int(below[k]) - 1 if k < below.size else n - 1
    n_floor = max(int(min_floor_points), 2)
    lost_left = i0 < n_floor
    lost_right = i1 > n - 1 - n_floor
    if lost_left and lost_right:
        return Geometry.invalid('no_edges', n)
    if lost_left or lost_right:
        return Geometry.invalid('one_sided', n)
    if i1 - i0 + 1 < min_wall_points:
        return Geometry.invalid('too_narrow', n)
    if yv[i0] - yv[i0 - 1] > max_edge_gap or yv[i1 + 1] - yv[i1] > max_edge_gap:
        return Geometry.invalid('edge_gap', n)

    if params is not None:
        pitch = params.pitch
    else:
        pitch = _small_median(np.diff(yv[max(i0 - 2, 0):i1 + 3]))

    # Edges: half way between local wall top and local floor.
    m = n_floor + 3
    floor_l = _small_median(zc[max(i0 - m, 0):i0 - 1])
    floor_r = _small_median(zc[i1 + 2:i1 + 2 + m])
    left, wall_l = _edge(yv, zc, i0, i1, -1, floor_l)
    right, wall_r = _edge(yv, zc, i0, i1, +1, floor_r)
    if not (math.isfinite(left) and math.isfinite(right)):
        return Geometry.invalid('unclear_edge', n)
    # A visible edge is a steep fall: the wall top at the edge stands well
    # above the floor right outside it.  A rounded crown filling the span
    # falls through the mid level too, but gently.
    contrast = edge_contrast * (z_hi - z_lo)
    steep_l = wall_l - floor_l >= contrast
    steep_r = wall_r - floor_r >= contrast
    if not (steep_l or steep_r):
        return Geometry.invalid('no_edges', n)
    if not (steep_l and steep_r):
        return Geometry.invalid('one_sided', n)

    top = _top_height(yv, zc, i0, i1, pk, pitch)
    if not top - max(floor_l, floor_r) >= 0.5 * min_step:
        return Geometry.invalid('no_wall', n)

    width = right - left
    center = 0.5 * (left + right)
    if not (math.isfinite(top) and math.isfinite(width) and math.isfinite(center)):
        return Geometry.invalid('bad_result', n)
    if not width > 0.0:
        return Geometry.invalid('too_narrow', n)
    if abs(top) > max_abs_top:
        return Geometry.invalid('out_of_range', n)
    return Geometry(True, top, width, center, n, 'ok')


# --------------------------------------------------------------------------
# Aggregation over one control period
# --------------------------------------------------------------------------

class WindowMeasurement(NamedTuple):
    """One control-period measurement aggregated from several profiles.

    Unpacks as ``(valid, top_height, width, s)``.  When ``valid`` is False,
    ``top_height``, ``width`` and ``s`` are NaN.

    Attributes
    ----------
    valid:
        True when at least ``min_valid`` profiles of the window were valid.
    top_height:
        Median crown height of the valid profiles (m).
    width:
        Median width of the valid profiles (m).
    s:
        Median path position of the valid profiles (m).
    """

    valid: bool
    top_height: float
    width: float
    s: float


def window_geometry(geoms: Sequence[Geometry],
                    s_values,
                    min_valid: int = 5) -> WindowMeasurement:
    """Aggregate the profiles of one control period into one measurement.

    Parameters
    ----------
    geoms:
        Per-profile results of :func:`extract_geometry` (typically ~25 at
        250 Hz for a 10 Hz control period).
    s_values:
        Path position (m) at which each profile was taken, same length as
        ``geoms``.  Profiles with a non-finite position are ignored.
    min_valid:
        Minimum number of usable (valid, finite position) profiles; fewer
        gives an invalid measurement.  Values below 1 count as 1.

    Returns
    -------
    WindowMeasurement
        Medians of top height, width and path position over the usable
        profiles, or ``(False, nan, nan, nan)``.

    Raises
    ------
    ValueError
        If ``s_values`` does not have one entry per geometry (a programming
        error, not a measurement problem).
    """
    s_arr = np.asarray(s_values, dtype=np.float64).reshape(-1)
    if s_arr.size != len(geoms):
        raise ValueError('window_geometry: %d geometries but %d path positions'
                         % (len(geoms), s_arr.size))
    tops = []
    widths = []
    ss = []
    for g, s in zip(geoms, s_arr.tolist()):
        if g.valid and math.isfinite(s):
            tops.append(g.top_height)
            widths.append(g.width)
            ss.append(s)
    if not tops or len(tops) < max(int(min_valid), 1):
        nan = float('nan')
        return WindowMeasurement(False, nan, nan, nan)
    return WindowMeasurement(True, _small_median(np.asarray(tops)),
                             _small_median(np.asarray(widths)),
                             _small_median(np.asarray(ss)))

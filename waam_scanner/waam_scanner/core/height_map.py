"""Layer-by-layer map of measured wall top heights along the path.

The scanner trails the torch, so the layer height increment at path
position ``s`` is measured as ``dh(s) = h_i(s) - h_{i-1}(s)``: the crown height
just measured on the current layer minus the crown height the previous layer
left at the same place (``h^{(i)}(s) = h^{(i-1)}(s) + dh^{(i)}(s)`` in the
paper).  :class:`LayerHeightMap` keeps both layers, binned along the absolute
path coordinate ``s`` (m along the wall, independent of the print
direction), so back-and-forth printing needs no special handling: a layer
printed from the far end lines up with the previous one by ``s``.

Pure numpy, SI units (m), no ROS.
"""

import math
from typing import Dict, List, Tuple

import numpy as np

__all__ = ['LayerHeightMap']

_MAX_ABS_S = 1e6  # m; positions beyond this are rejected (bin index overflow)


def _median(values: List[float]) -> float:
    """Median of a non-empty list of floats."""
    s = sorted(values)
    m = len(s) // 2
    if len(s) % 2:
        return s[m]
    return 0.5 * (s[m - 1] + s[m])


class LayerHeightMap:
    """Measured top heights of the current and the previous layer along ``s``.

    Measurements are collected in bins of ``bin_width`` along ``s``; each bin
    is summarised by the median of its positions and the median of its
    heights, so single bad measurements do not leak into the next layer's
    ``dh``.

    Parameters
    ----------
    bin_width:
        Bin size along the path (m), default 0.5 mm.
    extrapolate:
        How far (m) beyond the first/last measured bin of the previous layer
        :meth:`previous` still answers, holding the end value; further out
        it returns NaN.
    substrate_z:
        Height of the plate (m): the "previous layer" of layer 0.

    Notes
    -----
    The map starts in layer 0.  Call :meth:`start_layer` at the start of
    every layer (calling it for layer 0 is harmless): the current layer's
    measurements become the previous layer and the current layer is cleared.
    For ``layer == 0`` the previous layer is the flat substrate.
    """

    def __init__(self, bin_width: float = 5e-4, extrapolate: float = 1e-3,
                 substrate_z: float = 0.0) -> None:
        if not (math.isfinite(bin_width) and bin_width > 0.0):
            raise ValueError('bin_width must be a positive finite length (m)')
        if not (math.isfinite(extrapolate) and extrapolate >= 0.0):
            raise ValueError('extrapolate must be a finite length >= 0 (m)')
        if not math.isfinite(substrate_z):
            raise ValueError('substrate_z must be finite (m)')
        self._bin_width = float(bin_width)
        self._extrapolate = float(extrapolate)
        self._substrate_z = float(substrate_z)
        self._layer = 0
        self._bins: Dict[int, Tuple[List[float], List[float]]] = {}
        self._prev_s = np.empty(0)
        self._prev_h = np.empty(0)

    # -- properties -------------------------------------------------------

    @property
    def layer(self) -> int:
        """Index of the current layer."""
        return self._layer

    @property
    def bin_width(self) -> float:
        """Bin size along the path (m)."""
        return self._bin_width

    @property
    def substrate_z(self) -> float:
        """Plate height (m), the reference of layer 0."""
        return self._substrate_z

    # -- layer handling ---------------------------------------------------

    def start_layer(self, layer: int) -> None:
        """Begin ``layer``: the current layer becomes the previous one.

        The current layer's binned measurements become the reference for
        :meth:`previous`; for ``layer == 0`` the reference is the substrate.
        """
        layer = int(layer)
        if layer < 0:
            raise ValueError('layer must be >= 0')
        self._prev_s, self._prev_h = self.current_arrays()
        self._bins = {}
        self._layer = layer

    def add(self, s: float, top_height: float) -> bool:
        """Record a crown height ``top_height`` (m) measured at path position ``s`` (m).

        Returns False (and records nothing) when either value is not finite
        or ``s`` is absurdly large.
        """
        try:
            s = float(s)
            h = float(top_height)
        except (TypeError, ValueError, OverflowError):
            return False
        if not (math.isfinite(s) and math.isfinite(h)) or abs(s) > _MAX_ABS_S:
            return False
        key = math.floor(s / self._bin_width)
        entry = self._bins.get(key)
        if entry is None:
            self._bins[key] = ([s], [h])
        else:
            entry[0].append(s)
            entry[1].append(h)
        return True

    # -- queries ----------------------------------------------------------

    def current_arrays(self) -> Tuple[np.ndarray, np.ndarray]:
        """Binned current layer: ``(s, top_height)`` (m), sorted by ``s``.

        One entry per non-empty bin: the median position and the median
        height of the measurements in it.
        """
        keys = sorted(self._bins)
        s = np.fromiter((_median(self._bins[k][0]) for k in keys), np.float64, len(keys))
        h = np.fromiter((_median(self._bins[k][1]) for k in keys), np.float64, len(keys))
        return s, h

    def previous_arrays(self) -> Tuple[np.ndarray, np.ndarray]:
        """Binned previous layer ``(s, top_height)`` (m), sorted by ``s``.

        Empty for layer 0 (the reference is then the flat substrate).
        """
        if self._layer == 0:
            return np.empty(0), np.empty(0)
        return self._prev_s.copy(), self._prev_h.copy()

    def previous(self, s):
        """Previous-layer crown height (m) at path position ``s`` (m).

        Linear interpolation between the previous layer's bins; within
        ``extrapolate`` beyond its measured range the end value is held,
        further out (or with no previous data, or non-finite ``s``) NaN.
        For layer 0 it is ``substrate_z`` everywhere.

        ``s`` may be a scalar (returns ``float``) or array-like (returns an
        array of the same shape).
        """
        scalar = np.ndim(s) == 0
        sa = np.asarray(s, dtype=np.float64)
        if self._layer == 0:
            out = np.where(np.isfinite(sa), self._substrate_z, np.nan)
        elif self._prev_s.size == 0:
            out = np.full(sa.shape, np.nan)
        else:
            ps, ph = self._prev_s, self._prev_h
            out = np.interp(sa, ps, ph)
            inside = ((sa >= ps[0] - self._extrapolate)
                      & (sa <= ps[-1] + self._extrapolate))
            out = np.where(inside, out, np.nan)
        if scalar:
            return float(out)
        return out

    def dh(self, s, top_height):
        """Layer height increment ``top_height - previous(s)`` (m); NaN when unknown."""
        prev = self.previous(s)
        if np.ndim(prev) == 0 and np.ndim(top_height) == 0:
            return float(top_height) - prev
        return np.asarray(top_height, dtype=np.float64) - prev

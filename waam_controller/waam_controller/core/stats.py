"""Per-layer statistics of a build (the paper's height and width SD, Section IV.C)."""
from dataclasses import asdict, dataclass
import math

import numpy as np


@dataclass
class LayerStatistics:
    """SDs over the path of one layer, SI units (m, degC); NaN where there was no data."""

    layer: int
    direction: int
    height_sd: float
    width_sd: float
    height_sd_ex: float
    width_sd_ex: float
    edge_exclusion: float
    mean_layer_height: float
    mean_width: float
    dh_prediction_mae: float
    w_prediction_mae: float
    temperature_sd: float
    fallback_count: int
    dwell: float = math.nan                 # s, from the previous layer's end to arc on
    start_temperature: float = math.nan     # degC, interpass reading at the layer start

    def as_dict(self) -> dict:
        return asdict(self)


#: m, the longest stretch of path one sample stands for on either side: a longer stretch
#: without a valid sample is a hole in the measurement, not a reading of it
PATH_GAP = 0.005


def path_weights(s) -> np.ndarray:
    """The length of path each sample at positions `s` (m) stands for: half the distance
    to each neighbour (each capped at `PATH_GAP`), an end sample counting its nearest
    distance to another position twice, so that samples on a uniform grid weigh the same.

    Statistics along the wall weigh samples by these lengths, not by their number: the
    scanner samples once per control period, and where the torch moves faster (the run-out
    after arc off, which carries the scanner over the last millimetres of the path) a
    millimetre of wall has fewer samples than one laid at the layer's travel speed. Samples
    at one position (the torch at rest) share its length.
    """
    s = np.asarray(s, dtype=float)
    if s.size < 2:
        return np.ones(s.size)
    order = np.argsort(s, kind='stable')
    d = np.minimum(np.diff(s[order]), PATH_GAP)
    pos = d[d > 1e-9]                  # another position: more than a nanometre away
    pad = (pos[:1], pos[-1:]) if pos.size else (d[:1], d[-1:])
    w_sorted = 0.5 * (np.concatenate((pad[0], d)) + np.concatenate((d, pad[1])))
    w = np.empty(s.size)
    w[order] = w_sorted
    return w if w.sum() > 0.0 else np.ones(s.size)


def _finite(x: np.ndarray, s=None):
    """The finite samples of x and their weights: `path_weights` of their positions `s`,
    or equal weights without positions."""
    ok = np.isfinite(x)
    if s is None:
        return x[ok], None
    ok &= np.isfinite(s)
    return x[ok], path_weights(s[ok])


def _sd(x: np.ndarray, s=None) -> float:
    """SD of the finite samples of x, along the path when their positions `s` are given."""
    x, w = _finite(x, s)
    if x.size < 2:
        return math.nan
    return float(np.sqrt(np.average((x - np.average(x, weights=w)) ** 2, weights=w)))


def _mean(x: np.ndarray, s=None) -> float:
    """Mean of the finite samples of x, along the path when their positions `s` are given."""
    x, w = _finite(x, s)
    return float(np.average(x, weights=w)) if x.size else math.nan


def layer_statistics(layer: int, direction: int, length: float, s, total_height, width,
                     layer_height=(), predicted_dh=(), predicted_w=(), temperature=(),
                     fallback_count: int = 0, edge_exclusion: float = 0.005,
                     period_width=None) -> LayerStatistics:
    """SD of the wall height h(s) and of the width w(s) over one layer.

    `s` (m) is the absolute path position of each sample. The SDs and the mean width are
    taken along the path: each sample weighs the length of wall it stands for
    (`path_weights`), however densely the scanner sampled there. The `*_ex` values leave out
    `edge_exclusion` metres at each arc on/off end (the paper excludes 5 mm). Prediction
    errors compare `predicted_*` with the measured `layer_height` and `width` sample by
    sample (`period_width`, when given, is the width sampled like the predictions, for
    when `width` holds the geometry samples of the SDs). Non-finite samples are ignored.
    """
    s = np.asarray(s, dtype=float)
    h = np.asarray(total_height, dtype=float)
    w = np.asarray(width, dtype=float)
    inner = (s >= edge_exclusion) & (s <= length - edge_exclusion)
    dh = np.asarray(layer_height, dtype=float)
    pdh = np.asarray(predicted_dh, dtype=float)
    pw = np.asarray(predicted_w, dtype=float)
    dh_mae = _mean(np.abs(pdh - dh)) if pdh.size == dh.size and dh.size else math.nan
    wp = w if period_width is None else np.asarray(period_width, dtype=float)
    w_mae = _mean(np.abs(pw - wp)) if pw.size == wp.size and wp.size else math.nan
    return LayerStatistics(
        layer=int(layer), direction=int(direction),
        height_sd=_sd(h, s), width_sd=_sd(w, s), height_sd_ex=_sd(h[inner], s[inner]),
        width_sd_ex=_sd(w[inner], s[inner]), edge_exclusion=float(edge_exclusion),
        mean_layer_height=_mean(dh), mean_width=_mean(w, s), dh_prediction_mae=dh_mae,
        w_prediction_mae=w_mae, temperature_sd=_sd(np.asarray(temperature, dtype=float)),
        fallback_count=int(fallback_count))


def build_summary(layers) -> dict:
    """Layer-averaged SDs (the paper's Table of height and width SD), m.

    Also the mean width over the layers and the last layer's (`mean_width`, `last_width`): a
    wall built uniformly too wide has a small width SD.
    """
    keys = ('height_sd', 'width_sd', 'height_sd_ex', 'width_sd_ex', 'temperature_sd')
    out = {}
    for key in keys:
        vals = np.array([getattr(x, key) for x in layers], dtype=float)
        out['mean_' + key] = _mean(vals)
    widths = np.array([x.mean_width for x in layers], dtype=float)
    out['mean_width'] = _mean(widths)      # the level the SDs do not show
    out['last_width'] = float(widths[-1]) if widths.size else math.nan
    out['layers'] = len(layers)
    return out


def wall_end_steps(s, h, zone: float = 0.005, margin: float = 0.01) -> tuple:
    """(first, last) [m]: a wall's mean height h over the first and over the last `zone`
    of its path s minus its mean height `margin` and more from either end; NaN where a
    zone or the middle has no finite reading."""
    s, h = np.asarray(s, dtype=float), np.asarray(h, dtype=float)
    ok = np.isfinite(s) & np.isfinite(h)
    s, h = s[ok], h[ok]
    if s.size == 0:
        return (math.nan, math.nan)
    lo, hi = float(s.min()), float(s.max())
    mid = (s >= lo + margin) & (s <= hi - margin)
    if not mid.any():
        return (math.nan, math.nan)
    ref = _mean(h[mid], s[mid])
    return tuple(_mean(h[m], s[m]) - ref if m.any() else math.nan
                 for m in (s <= lo + zone, s >= hi - zone))

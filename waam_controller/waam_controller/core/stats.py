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


def _sd(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.std(x)) if x.size >= 2 else math.nan


def _mean(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(np.mean(x)) if x.size else math.nan


def layer_statistics(layer: int, direction: int, length: float, s, total_height, width,
                     layer_height=(), predicted_dh=(), predicted_w=(), temperature=(),
                     fallback_count: int = 0, edge_exclusion: float = 0.005,
                     period_width=None) -> LayerStatistics:
    """SD of the wall height h(s) and of the width w(s) over one layer.

    `s` (m) is the absolute path position of each sample; the `*_ex` values leave out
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
        height_sd=_sd(h), width_sd=_sd(w), height_sd_ex=_sd(h[inner]),
        width_sd_ex=_sd(w[inner]), edge_exclusion=float(edge_exclusion),
        mean_layer_height=_mean(dh), mean_width=_mean(w), dh_prediction_mae=dh_mae,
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
    ref = float(np.mean(h[mid]))
    return tuple(float(np.mean(h[m])) - ref if m.any() else math.nan
                 for m in (s <= lo + zone, s >= hi - zone))

"""Sample basis of layer data: control periods (10 Hz) or equal path segments.

The models step once per control period, so data recorded once per path segment (a row per
segment of torch travel, as many labs log their scans) are resampled to the control period
before training: a segment of length ``ds`` printed at torch speed ``v_T`` lasts
``ds / v_T`` seconds, i.e. ``max(1, round(ds / (v_T * period)))`` periods, which get the
segment's inputs and context and positions spread along it; the segment's measurement is
placed on the period nearest its centre and the others are left unmeasured (NaN), so every
segment weighs the same in the loss and in the errors. SI units; no ROS, no torch.
"""

import math
from typing import List, Optional, Tuple

import numpy as np

from .dataset import Sequence

BASES = ('auto', 'time', 'distance')


def detect_basis(seqs: List[Sequence], period: float = 0.1) -> Tuple[str, Optional[float]]:
    """``('time', None)`` for rows one control period apart, ``('distance', ds)`` for rows
    ``ds`` metres of path apart.

    Distance basis: the steps along s are equal within 10 % while ``v_T`` varies (or the
    steps are equal and do not match the speed). Time basis: the median of
    ``|s_k - s_{k-1}| / (v_T,k period)`` is within 30 % of 1.

    Raises:
        ValueError: the rows are neither (pass the basis explicitly).
    """
    from .dataset import varies
    ratios, steps, speeds = [], [], []
    for q in seqs:
        if len(q) < 3:
            continue
        ds = np.abs(np.diff(q.s))
        steps.append(ds)
        speeds.append(q.u[1:, 0])
        ratios.append(ds / (q.u[1:, 0] * period))
    if not steps:
        return 'time', None
    ds = np.concatenate(steps)
    r = float(np.median(np.concatenate(ratios)))
    step = float(np.median(ds))
    even = step > 0 and float(np.percentile(np.abs(ds - step), 90)) <= 0.1 * step
    if even and varies(np.concatenate(speeds)):
        return 'distance', step
    if 0.7 <= r <= 1.3:
        return 'time', None
    if even:
        return 'distance', step
    raise ValueError(f'rows are neither {period} s control periods (median s step / (v_T '
                     f'period) = {r:.2f}) nor equal path segments (median step {1e3 * step:.3g} '
                     f'mm, uneven): pass --sample-basis time or distance')


def resample_to_period(seqs: List[Sequence], step: float, period: float = 0.1
                       ) -> List[Sequence]:
    """Per-segment sequences (segments ``step`` m long) -> per-period sequences (see module)."""
    if not (math.isfinite(step) and step > 0):
        raise ValueError(f'segment length {step!r} m must be > 0')
    out = []
    for q in seqs:
        d = 1 if q.direction >= 0 else -1
        s_rows, u_rows, y_rows, idx = [], [], [], []
        for j in range(len(q)):
            n = max(1, int(round(step / (q.u[j, 0] * period))))
            start = q.s[j] - d * step / 2.0
            frac = (np.arange(n) + 1.0) / n
            s_rows.append(start + d * step * frac)
            u_rows.append(np.repeat(q.u[j:j + 1], n, axis=0))
            y = np.full((n, 2), np.nan)
            y[int(np.argmin(np.abs(frac - 0.5 - 0.5 / n)))] = q.y[j]
            y_rows.append(y)
            idx.append(np.full(n, j))
        idx = np.concatenate(idx)
        ctx = {k: v[idx] for k, v in q.context.items()}
        out.append(Sequence(q.build, q.layer, q.direction, np.concatenate(s_rows),
                            np.concatenate(u_rows), np.concatenate(y_rows), ctx))
    return out

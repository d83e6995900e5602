"""Apply a model to data as it was trained: the sample basis and the context inputs.

Every model steps once per control period (``CONTROL_PERIOD`` = 0.1 s) and reads the
context inputs its metadata declares (``inputs``). Data recorded once per path segment are
brought to control periods first (:mod:`.basis`), and the derived context is filled in from
the layers' layout (:func:`.context.derive_context`); `waam train` does both before it
trains, and :func:`prepare_sequences` does the same for new data. :func:`check_sequences`
refuses sequences that a model would read wrongly (called by every batch a model is run on,
:class:`.training.Batch`): a declared input that is not there, or rows that are not control
periods. No ROS.
"""

from typing import Iterable, List, Optional, Sequence as Seq, Tuple

import numpy as np

from .basis import detect_basis, resample_to_period
from .context import derive_context
from .dataset import Sequence

CONTROL_PERIOD = 0.1
#: Rows are control periods when the median of |s_k - s_{k-1}| / (v_T,k period) is in here.
PERIOD_RATIO = (0.7, 1.3)


def period_ratio(seqs: Iterable[Sequence], period: float = CONTROL_PERIOD) -> Optional[float]:
    """Median over the rows of ``|s_k - s_{k-1}| / (v_T,k period)`` (1 for control periods),
    or None when no sequence has 3 rows with a positive torch speed."""
    ratios = []
    for q in seqs:
        if len(q) < 3:
            continue
        vt = q.u[1:, 0]
        ok = np.isfinite(vt) & (vt > 0)
        if ok.any():
            ratios.append(np.abs(np.diff(q.s))[ok] / (vt[ok] * period))
    if not ratios:
        return None
    r = np.concatenate(ratios)
    r = r[np.isfinite(r)]
    return float(np.median(r)) if r.size else None


def missing_inputs(seqs: Seq[Sequence], inputs: Seq[str]) -> List[str]:
    """Declared context inputs that none of the sequences carries (where some do and others
    not, the others read the input's training mean, as a missing value online)."""
    return [name for name in inputs[2:] if not any(name in q.context for q in seqs)]


def check_sequences(model, seqs: Seq[Sequence], period: float = CONTROL_PERIOD) -> None:
    """Raise ValueError naming what is wrong when ``model`` cannot read ``seqs`` as it was
    trained: a declared input missing, or rows that are not ``period`` s apart."""
    seqs = list(seqs)
    missing = missing_inputs(seqs, tuple(model.inputs))
    if missing:
        raise ValueError(
            'the sequences lack the model input(s) %s (the model reads %s): derive the '
            'context with waam_model.core.context.derive_context, or prepare the data with '
            'waam_model.core.apply.prepare_sequences (`waam predict`)'
            % (', '.join(missing), ', '.join(model.inputs)))
    r = period_ratio(seqs, period)
    if r is not None and not PERIOD_RATIO[0] <= r <= PERIOD_RATIO[1]:
        raise ValueError(
            'the rows are not %g s control periods, which the model steps in (median s step '
            '/ (v_T period) = %.2f): resample them first, waam_model.core.apply.'
            'prepare_sequences (`waam predict`), as `waam train` did' % (period, r))


def prepare_sequences(seqs: List[Sequence], sample_basis: str = 'auto',
                      period: float = CONTROL_PERIOD, step: Optional[float] = None
                      ) -> Tuple[List[Sequence], dict]:
    """Bring layer sequences to control periods and derive their context, as `waam train`
    does before training. ``sample_basis``: 'auto' (told apart from s and v_T), 'time' or
    'distance' (rows are path segments ``step`` m long; None: their median length).

    Returns the prepared sequences (new ones when resampled; the context is filled in place)
    and the basis: ``{'kind': 'time', 'period': period}``, with ``resampled_from`` =
    ``{'kind': 'distance', 'step': step}`` when the rows were path segments.
    """
    seqs = list(seqs)
    if sample_basis not in ('auto', 'time', 'distance'):
        raise ValueError('sample_basis %r is invalid; allowed: auto, time, distance'
                         % (sample_basis,))
    if sample_basis == 'auto':
        kind, found = detect_basis(seqs, period)
        step = step if step is not None else found
    else:
        kind = sample_basis
    basis = {'kind': 'time', 'period': period}
    if kind == 'distance':
        if step is None:
            diffs = [np.abs(np.diff(q.s)) for q in seqs if len(q) > 1]
            if not diffs:
                raise ValueError('no sequence has 2 rows: the segment length is unknown')
            step = float(np.median(np.concatenate(diffs)))
        seqs = resample_to_period(seqs, step, period)
        basis['resampled_from'] = {'kind': 'distance', 'step': float(step)}
    derive_context(seqs)
    return seqs, basis

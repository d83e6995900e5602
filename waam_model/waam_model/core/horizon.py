"""Predictions further ahead than one period, and the input a model says a layer needs.

Both work on an :class:`~waam_model.core.fastpath.OnlinePredictor` (NumPy, no torch at
run time) and leave its state as they found it.

* :func:`predict_ahead`: the free response of each output ``N_j`` periods ahead with the
  input held, ``ybar_j = y_j(k + N_j)``, and its sensitivity ``J_j = d ybar_j / d u``. With
  ``N = (1, 1)`` it is the paper's one-step prediction. A process whose output answers the
  input with a lag (the pool's length, the pool's temperature) shows the one-step
  controller only the first few per cent of what an input change does; the value
  ``N_j`` periods ahead shows it most of it (predictive control's coincidence points).
* :func:`rise_horizon`: ``N_j`` from the model itself: the first period at which the
  model's response of output j to a held step of either input reaches ``rise`` (63 %) of
  its final value, the larger over the two inputs. A model of a plant with a longer lag
  gets a longer horizon; nothing here is set for one plant.
* :func:`layer_input`: the constant input whose free-run over a whole layer gives, on
  average, the targets ``(dh*, w*)``: the model inverted, as the log-log baseline inverts
  its power law, but with the learned (and between layers adapted) model. Used as the
  input a layer starts from, so the controller does not spend the layer travelling
  there from a nominal input the model says is wrong.

Units: u in m/s ``[v_T, v_W]``, outputs in m ``[dh, w]``, J in m / (m/s).
"""

import math
from typing import Optional, Sequence, Tuple

import numpy as np

__all__ = ['MAX_HORIZON', 'layer_input', 'predict_ahead', 'rise_horizon']

#: Longest horizon accepted, in control periods.
MAX_HORIZON = 50

#: Weight of the distance from the reference input in :func:`layer_input` (relative to
#: the box), against relative output errors: 0.1 trades 10 % of the box for 3 % of error.
#: Chosen on the training plants of the plant panel (docs/RESULTS.md): with 0.01 a model
#: trained on another plant inverted its way into corners of the box where it was wrong
#: by a factor of two (a plant's layers alternating 4.3 and 0.8 mm).
REGULARISATION = 0.1


def check_horizon(horizon) -> Tuple[int, int]:
    """``horizon`` as a pair of ints in [1, MAX_HORIZON]; ValueError otherwise."""
    h = tuple(int(x) for x in horizon)
    if len(h) != 2 or any(x < 1 or x > MAX_HORIZON for x in h) or \
            any(float(a) != float(b) for a, b in zip(horizon, h)):
        raise ValueError('horizon %r is invalid; allowed: 2 integers in [1, %d] (periods)'
                         % (list(horizon), MAX_HORIZON))
    return h


def _roll(predictor, u, context, horizon) -> np.ndarray:
    """y_j(k + N_j) with u held, from the current state; the state is restored."""
    x0 = predictor.state
    y = np.empty(2)
    try:
        for j in range(max(horizon)):
            yj = predictor.predict(u, context)[0]
            for i in range(2):
                if horizon[i] == j + 1:
                    y[i] = yj[i]
            if j + 1 < max(horizon):
                predictor.advance(u, context)
    finally:
        predictor.set_state(x0)
    return y


def _rnn_ahead(p, u, context, horizon):
    """The Elman RNN rolled forward with its sensitivity carried along (forward mode):
    h' = tanh(W_u z + W_hh h + b), dh'/du = (1 - h'^2) (W_u + W_hh dh/du); exact, and one
    pass instead of three."""
    a_u = p._wu @ p._input(u, context) + p._b      # the held input's part, once
    m = np.zeros((p.size, 3))                      # [h | dh/du], one product per step
    m[:, 0] = p._h
    y = np.empty(2)
    J = np.empty((2, 2))
    for j in range(max(horizon)):
        r = p._whh @ m
        h = np.tanh(a_u + r[:, 0])
        m[:, 0] = h
        m[:, 1:] = (1.0 - h * h)[:, None] * (p._wu2 + r[:, 1:])
        for i in range(2):
            if horizon[i] == j + 1:
                out = p._c[i] @ m
                y[i] = out[0] + p._d[i]
                J[i] = out[1:]
    return y, J


def predict_ahead(predictor, u, context=None, horizon=(1, 1)):
    """``(ybar [2] m, J [2, 2] m/(m/s))`` of each output ``horizon[j]`` periods ahead.

    ``u`` (m/s) is held over the horizon, ``context`` (the model's context inputs, or
    None) too. ``horizon`` (1, 1) is the one-step ``predictor.predict``. J is exact for the
    Elman RNN (carried forward with the state), by forward differences of relative size
    1e-4 of the model's input scale for the other structures; an input the model's data did
    not vary keeps a zero column. The predictor's state is unchanged.
    """
    horizon = check_horizon(horizon)
    u = np.asarray(u, dtype=float).reshape(2)
    if horizon == (1, 1):
        return predictor.predict(u, context)
    if predictor.structure == 'rnn':
        return _rnn_ahead(predictor, u, context, horizon)
    y = _roll(predictor, u, context, horizon)
    J = np.zeros((2, 2))
    for i in range(2):
        if predictor.u_scale[i] == 0.0:
            continue            # inactive input: no sensitivity
        du = np.zeros(2)
        du[i] = 1e-4 * float(predictor.u_std[i])
        J[:, i] = (_roll(predictor, u + du, context, horizon) - y) / du[i]
    return y, J


def rise_horizon(predictor, u, rise: float = 0.63, step: float = 0.1,
                 settle: int = 30, max_periods: int = MAX_HORIZON) -> Tuple[int, int]:
    """Horizon ``(N_dh, N_w)`` from the model's step response about ``u`` (m/s).

    From the state after ``settle`` periods at ``u``, each input in turn is stepped by
    ``step`` of its model scale and held; ``N_j`` is the first period (1-based) at which
    output j has moved ``rise`` of the way to where it is after ``max_periods``, the larger
    over the two inputs (inputs the model does not use are skipped). An output that does
    not move gives 1. The predictor is reset before and after.
    """
    u = np.asarray(u, dtype=float).reshape(2)
    if not (0.0 < rise < 1.0):
        raise ValueError('rise %r is invalid; allowed: (0, 1)' % rise)
    out = [1, 1]
    for i in range(2):
        if predictor.u_scale[i] == 0.0:
            continue
        predictor.reset()
        for _ in range(settle):
            predictor.advance(u)
        y0 = predictor.predict(u)[0]
        u1 = u.copy()
        u1[i] += step * float(predictor.u_std[i])
        ys = np.empty((max_periods, 2))
        for k in range(max_periods):
            ys[k] = predictor.predict(u1)[0] - y0
            predictor.advance(u1)
        for j in range(2):
            final = ys[-1, j]
            if not math.isfinite(final) or abs(final) < 1e-12:
                continue
            frac = ys[:, j] / final
            hit = np.nonzero(frac >= rise)[0]
            n = int(hit[0]) + 1 if hit.size else max_periods
            out[j] = max(out[j], n)
    predictor.reset()
    return out[0], out[1]


def layer_input(predictor, y_target: Sequence[float], u_min: Sequence[float],
                u_max: Sequence[float], path_length: float, period: float,
                weights: Sequence[float] = (1.0, 1.0), grid: int = 6,
                max_evaluations: int = 40,
                fallback: Optional[Sequence[float]] = None,
                reference: Optional[Sequence[float]] = None,
                regularisation: float = REGULARISATION) -> np.ndarray:
    """The constant input (m/s) whose free-run over a layer gives the targets on average.

    For a candidate u the model is run from its layer-start state over the
    ``path_length / (v_T period)`` periods a layer at u lasts, and its mean output compared
    with ``y_target`` (m) in relative terms, weighted by ``weights``; the best point of a
    ``grid`` x ``grid`` search over the box [u_min, u_max] is refined by bounded least
    squares (SciPy). Two inputs and two outputs that move together leave a valley of inputs
    that lay nearly the same bead, where a small change of the targets moves the exact
    solution far (to inputs the model's data may never have seen): ``regularisation`` rho
    adds rho * ((u - reference) / (u_max - u_min)) ** 2 to the cost, so of the inputs that
    lay the targets the one nearest ``reference`` (default ``fallback``, else the box
    centre) is taken. Returns ``fallback`` (or the box centre) when the model gives no
    finite output. The predictor is left reset.
    """
    from scipy.optimize import least_squares

    lo = np.asarray(u_min, dtype=float).reshape(2)
    hi = np.asarray(u_max, dtype=float).reshape(2)
    yt = np.asarray(y_target, dtype=float).reshape(2)
    wt = np.asarray(weights, dtype=float).reshape(2)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo > 0)
            and np.all(hi > lo)):
        raise ValueError('layer_input: bounds %r .. %r are invalid' % (lo, hi))
    if not (np.all(np.isfinite(yt)) and np.all(yt > 0)):
        raise ValueError('layer_input: targets %r are invalid; allowed: > 0 (m)' % (yt,))
    if not (math.isfinite(path_length) and path_length > 0 and math.isfinite(period)
            and period > 0):
        raise ValueError('layer_input: path_length and period must be > 0')
    if not (math.isfinite(regularisation) and regularisation >= 0.0):
        raise ValueError('layer_input: regularisation %r is invalid; allowed: >= 0'
                         % (regularisation,))
    n_ctx = predictor.n_in - 2
    used = np.array([predictor.u_scale[i] != 0.0 for i in range(2)])
    ref = np.asarray(reference if reference is not None else (
        fallback if fallback is not None else 0.5 * (lo + hi)), dtype=float).reshape(2)
    root = math.sqrt(regularisation)

    def residual(u):
        u = np.clip(u, lo, hi)
        steps = int(min(max(round(path_length / (u[0] * period)), 2), 2000))
        z = np.full((steps, 2 + n_ctx), np.nan)
        z[:, :2] = u
        y = predictor.simulate(z).mean(axis=0)
        r = wt * (y - yt) / yt
        r = np.where(np.isfinite(r), r, 1e3)
        return np.concatenate([r, root * (u - ref) / (hi - lo)])

    best = None
    axes = [np.linspace(lo[i], hi[i], grid) if used[i] else [0.5 * (lo[i] + hi[i])]
            for i in range(2)]
    for a in axes[0]:
        for b in axes[1]:
            r = residual(np.array([a, b]))
            cost = float(r @ r)
            if best is None or cost < best[0]:
                best = (cost, np.array([a, b]))
    out = best[1]
    if best[0] >= 1e5:   # no finite output anywhere
        predictor.reset()
        return np.asarray(fallback if fallback is not None else 0.5 * (lo + hi), dtype=float)
    if used.all():
        sol = least_squares(residual, out, bounds=(lo, hi), x_scale=hi - lo,
                            diff_step=1e-3, max_nfev=max_evaluations)
        if float(sol.fun @ sol.fun) <= best[0]:
            out = np.clip(sol.x, lo, hi)
    predictor.reset()
    return out

"""Model characteristics of paper Sec. III.E: state norms, constant-input response, local
stability (spectral radius of the linearised state map along a trajectory).

All functions start from the layer-start state ``x_0 = 0`` and take inputs in m/s.
"""

from typing import Union

import numpy as np
import torch

from .fastpath import OnlinePredictor
from .models import ProcessModel

ModelLike = Union[ProcessModel, OnlinePredictor]


def _predictor(model: ModelLike) -> OnlinePredictor:
    if isinstance(model, OnlinePredictor):
        model.reset()
        return model
    return OnlinePredictor.from_model(model)


def _inputs(u_seq) -> np.ndarray:
    u = np.asarray(u_seq, dtype=float)
    if u.ndim != 2 or u.shape[1] != 2:
        raise ValueError(f'u_seq must be [T, 2], got {u.shape}')
    return u


def spectral_radius_along(model: ModelLike, u_seq) -> np.ndarray:
    """Spectral radius of ``A_k = df/dx (x_k, u_k)`` for ``k = 0..T-1`` along the free run.

    rnn/gru: Jacobian of the hidden state; lstm: of ``[h, c]``; narx: companion matrix of the
    output recursion (``2n x 2n``; the exogenous input history only adds zero eigenvalues).
    Values above 1 indicate local (linearised) instability. Returns ``[T]`` (dimensionless).
    """
    u = _inputs(u_seq)
    p = _predictor(model)
    out = np.empty(len(u))
    for k in range(len(u)):
        out[k] = float(np.max(np.abs(np.linalg.eigvals(p.state_jacobian(u[k])))))
        p.advance(u[k])
    return out


def state_norms(model: ModelLike, u_seq) -> np.ndarray:
    """``||x_{k+1}||`` after consuming each ``u_k`` (``[T]``, dimensionless state).

    The state is the hidden state (rnn/gru), ``[h, c]`` (lstm) or the normalised histories
    (narx); see :class:`waam_model.core.fastpath.OnlinePredictor`.
    """
    u = _inputs(u_seq)
    p = _predictor(model)
    out = np.empty(len(u))
    for k in range(len(u)):
        p.advance(u[k])
        out[k] = p.state_norm()
    return out


@torch.no_grad()
def constant_input_response(model: ProcessModel, u, n_steps: int) -> np.ndarray:
    """Free-run output ``[n_steps, 2]`` (m) under the constant input ``u = [v_T, v_W]`` (m/s)."""
    u = np.asarray(u, dtype=float).reshape(2)
    if isinstance(model, OnlinePredictor):
        return model.simulate(np.tile(u, (int(n_steps), 1)))
    model.eval()
    ut = torch.as_tensor(np.tile(u, (int(n_steps), 1)), dtype=model.u_mean.dtype,
                         device=model.u_mean.device)
    return model(ut).cpu().double().numpy()


def settling_step(y: np.ndarray, rel_tol: float = 0.02) -> int:
    """First index after which ``y [T, 2]`` stays within ``rel_tol`` of its final value."""
    y = np.asarray(y, dtype=float)
    final = y[-1]
    scale = np.maximum(np.abs(final), 1e-12)
    outside = np.any(np.abs(y - final) > rel_tol * scale, axis=1)
    idx = np.nonzero(outside)[0]
    return 0 if idx.size == 0 else int(idx[-1] + 1)


#: The process's own signs of d y / d u (rows dh, w; columns v_T, v_W): more wire lays a
#: higher and wider bead, faster travel a lower and narrower one (less metal and heat per
#: length; paper Sec. II.A, and every bead-geometry study since).
PRIOR_SIGNS = np.array([[-1.0, 1.0], [-1.0, 1.0]])
SENSITIVITY_NAMES = (('dh', 'v_T'), ('dh', 'v_W'), ('w', 'v_T'), ('w', 'v_W'))
#: Each entry of J as (key 'dh/v_T', ..., output row, input column).
SENSITIVITY_ENTRIES = tuple((f'{y}/{u}', i, j) for (y, u), (i, j) in
                            zip(SENSITIVITY_NAMES, ((0, 0), (0, 1), (1, 0), (1, 1))))
#: Share of samples whose sign must agree with the prior, per entry, for a model to be
#: called fit for control.
FIT_FOR_CONTROL_SHARE = 0.95


def sensitivity_signs(model: ProcessModel, seqs) -> dict:
    """How often the model's input Jacobian ``J_k = d yhat_{k+1} / d u_k`` has the process's
    signs (:data:`PRIOR_SIGNS`) along the given layers, each run free from ``x_0`` on its
    inputs and context, as the controller linearises it.

    Returns ``{'dh/v_T': share, ...}`` for each output the model predicts and each input
    it identified (shares in [0, 1]), ``samples`` and ``fit_for_control``: every share at
    least :data:`FIT_FOR_CONTROL_SHARE`.
    """
    from .context import input_matrix
    seqs = [q for q in seqs if len(q)]
    if not seqs:
        raise ValueError('no samples to take the sensitivity over')
    pred = OnlinePredictor.from_model(model)
    n_c = len(model.inputs) - 2
    jac = []
    for q in seqs:
        z = input_matrix(q, model.inputs)
        pred.reset()
        for k in range(len(q)):
            c = z[k, 2:] if n_c else None
            jac.append(pred.predict(q.u[k], c)[1])
            pred.advance(q.u[k], c)
    jac = np.stack(jac)
    out = {'samples': int(jac.shape[0])}
    ok = []
    ident = list(model.identified)[:2]
    for key, i, j in SENSITIVITY_ENTRIES:
        if not model.outputs_active[i] or not ident[j]:
            continue
        share = float(np.mean(jac[:, i, j] * PRIOR_SIGNS[i, j] > 0.0))
        out[key] = share
        ok.append(share >= FIT_FOR_CONTROL_SHARE)
    out['fit_for_control'] = bool(ok) and all(ok)
    return out

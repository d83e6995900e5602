"""Regularised adaptive fine-tuning on the last deposited layer(s) (paper Sec. II.F).

Loss: ``L = MSE(yhat, y) + lam * ||theta - theta_i||^2`` with the MSE over normalised outputs
(as in offline training) and ``theta_i`` the parameters before the update (normalisation buffers
are not parameters and stay fixed).

Hold-out rule (accept/reject): the last ``holdout_frac`` of every layer's samples (a contiguous
tail) is held out. The fit loss only sees the outputs of the first part; the model is still run
over the whole layer from ``x_0 = 0``, which is leak-free because every model is causal in its
inputs and, in free run, never reads measured outputs. The held-out error is the free-run MSE on
the tail. The update is accepted only if ``err_new <= err_old * (1 - min_improvement)``;
otherwise the old model is returned unchanged. (The tail tests extrapolation along the layer,
which is what the next layer needs; it does include the arc-off transient, which the fit part
does not show, so a stronger ``lam`` keeps that behaviour from the offline model.)

Sensitivity rule (optional, ``max_sensitivity_ratio > 0``): the controller acts on the model's
input Jacobian J = d y_{k+1} / d u_k, not only on its prediction. One closed-loop layer moves
the inputs little and slowly, so it identifies the prediction far better than J, and a
candidate can fit the layer better while its J is off by several times, or has the wrong sign.
The one-step QP is a gradient step (Lambda dominates J'W'WJ with the paper's values), so its
loop gain is proportional to J. In one RNN-adaptive build that diverged (all weights, W = I,
seed 0: 9 mm beads every other layer from layer 13), the models it switched to had
d w / d v_T up to 3.5 times the offline model's, and some the wrong sign. With the rule
on, both models are run free over the layers' inputs, each entry of J is taken as its median
over the samples, and the candidate is rejected unless every entry has the sign of the
``reference`` model's (the offline-trained model, whose J was identified on excited
inputs) and lies within a factor ``max_sensitivity_ratio`` of it.

Scope: ``scope='all'`` fine-tunes every weight, as the paper writes it; ``scope='offset'`` only
the output offset ``d`` of ``y = C x + d`` (the last layer's bias for the NARX), with the same
loss over those parameters. The offset carries what changes from layer to layer on a wall
that heats up (the level of dh and w), and leaves the input Jacobian exactly as identified
offline (``J = C diag(1 - h^2) W_u`` does not contain ``d``). For rnn/gru/lstm the offset is
solved exactly (the output is linear in ``d`` and the state does not depend on it), so a
large shift is taken in one update instead of ``epochs * lr`` at most; the NARX, whose own
predictions feed back, runs the Adam loop on its last bias. On the default simulated cell
(`waam offline`, W = I), fine-tuning every weight on one closed-loop layer drove
d dh / d v_W below zero in nearly every candidate after layer 10 (the inputs of a
closed-loop layer move together with the wall temperature, so the fit credits the inputs
with the heat's effect), and RNN-adaptive did worse than the plain RNN. With the offset,
the previous (3-layer-wall) model did better than the plain RNN on every seed run with
W = I, offline and through the graph; the shipped tall-wall model already carries the hot
wall's level, and the offset gains less (docs/RESULTS.md).

``scope='output'`` fits the output layer ``C, d`` of ``y = C x + d``: for rnn/gru/lstm the
state does not depend on them, so the loss is a ridge regression of each output on
``[x, 1]`` with its prior at the current weights, solved in closed form (the Bayesian
linear update of the last layer); the NARX runs the Adam loop on its last layer. It moves
the input Jacobian through ``C``, which the sensitivity rule then checks. On the training
panel of plants it did not beat the offset (docs/RESULTS.md, the plant panel).

Defaults: ``lam=1e-2``, ``epochs=100``, ``lr=5e-3`` (Adam, full batch, gradient clipping 1.0);
a size-16 RNN on one 150-sample layer takes about 0.5 s on one CPU core.
"""

import copy
import dataclasses
import math
import time
from typing import List, Optional

import numpy as np
import torch

from .dataset import Sequence
from .fastpath import OnlinePredictor
from .models import ProcessModel
from .training import Batch, masked_mse


#: What fine-tuning may change: every parameter, the output layer, or the output offset only.
SCOPES = ('all', 'output', 'offset')


@dataclasses.dataclass
class FineTuneResult:
    """Outcome of :func:`finetune`.

    Attributes:
        model_new: the fine-tuned copy if accepted, else the *original* model object.
        accepted: whether the update passed the hold-out test.
        reason: human-readable explanation of the decision.
        err_old, err_new: hold-out MSE (normalised) of the old and the candidate model.
        seconds: wall-clock time (s).
        loss: total fine-tuning loss per epoch (before each update).
        fit_mse: fit-part MSE per epoch (without the regulariser).
        distance: ``||theta - theta_i||`` of the candidate (dimensionless parameters).
        n_fit, n_holdout: valid output entries in the fit and hold-out parts.
        candidate: the fine-tuned model whether accepted or not (``None`` if training did not
            run), for diagnostics.
        sensitivity_ref, sensitivity_new: median input Jacobians ``[2, 2]`` (m/(m/s)) of the
            reference and the candidate over the layers (``None`` when the rule is off or
            training did not finish).
    """

    model_new: ProcessModel
    accepted: bool
    reason: str
    err_old: float
    err_new: float
    seconds: float
    loss: List[float]
    fit_mse: List[float]
    distance: float
    n_fit: int
    n_holdout: int
    candidate: Optional[ProcessModel] = None
    sensitivity_ref: Optional[np.ndarray] = None
    sensitivity_new: Optional[np.ndarray] = None


def median_sensitivity(model: ProcessModel, seqs: List[Sequence]) -> np.ndarray:
    """Median over all samples of the input Jacobian ``J_k = d yhat_{k+1} / d u_k`` ``[2, 2]``.

    Each layer is run free from ``x_0`` on its applied inputs, and ``J_k`` is taken about the
    input of period ``k``, as the controller takes it (m/(m/s), rows ``[dh, w]``, columns
    ``[v_T, v_W]``).
    """
    pred = OnlinePredictor.from_model(model)
    jac = []
    for q in seqs:
        pred.reset()
        for u in q.u:
            jac.append(pred.predict(u)[1])
            pred.advance(u)
    return np.median(np.stack(jac), axis=0)


def sensitivity_violations(j_ref: np.ndarray, j_new: np.ndarray, ratio: float) -> List[str]:
    """Entries of ``j_new`` off the sign of ``j_ref`` or outside a factor ``ratio`` of it."""
    names = (('dh', 'v_T'), ('dh', 'v_W'), ('w', 'v_T'), ('w', 'v_W'))
    out = []
    for (y, u), a, b in zip(names, np.ravel(j_ref), np.ravel(j_new)):
        if a == 0.0 or not math.isfinite(b) or a * b <= 0.0:
            out.append(f'd{y}/d{u} {b:.3g} against {a:.3g} (sign)')
        elif not 1.0 / ratio <= b / a <= ratio:
            out.append(f'd{y}/d{u} {b:.3g} against {a:.3g} ({b / a:.2f} times)')
    return out


def regularisation_distance(model_a: ProcessModel, model_b: ProcessModel) -> float:
    """Euclidean distance ``||theta_a - theta_b||`` over all trainable parameters."""
    pa = dict(model_a.named_parameters())
    pb = dict(model_b.named_parameters())
    if set(pa) != set(pb):
        raise ValueError('models have different parameter sets')
    tot = 0.0
    for k, va in pa.items():
        vb = pb[k]
        if va.shape != vb.shape:
            raise ValueError(f'parameter {k} differs in shape: {va.shape} vs {vb.shape}')
        tot += float(((va.detach().double().cpu() - vb.detach().double().cpu()) ** 2).sum())
    return math.sqrt(tot)


def holdout_masks(seqs: List[Sequence], holdout_frac: float, t_max: int):
    """Boolean ``[N, T, 1]`` masks ``(fit, holdout)``: each layer's last ``holdout_frac`` held out.

    At least one sample of each layer is held out and at least one is fitted (layers of a single
    sample are only fitted).
    """
    fit = np.zeros((len(seqs), t_max, 1), dtype=bool)
    hold = np.zeros_like(fit)
    for i, q in enumerate(seqs):
        n = len(q)
        n_hold = min(max(int(round(holdout_frac * n)), 1), n - 1) if n > 1 else 0
        fit[i, :n - n_hold] = True
        hold[i, n - n_hold:n] = True
    return fit, hold


def finetune(model: ProcessModel, seqs: List[Sequence], lam: float = 1e-2, epochs: int = 100,
             lr: float = 5e-3, holdout_frac: float = 0.25, seed: int = 0,
             min_improvement: float = 0.0, grad_clip: float = 1.0,
             max_seconds: Optional[float] = None, max_sensitivity_ratio: float = 0.0,
             reference: Optional[ProcessModel] = None, scope: str = 'all') -> FineTuneResult:
    """Fine-tune a copy of ``model`` on recent layers and accept it only if it generalises.

    Args:
        model: the current model (never modified).
        seqs: layers from the current build (typically the last one or few), SI units.
        lam: weight of ``||theta - theta_i||^2`` (``0`` = plain fine-tuning).
        epochs: full-batch Adam steps.
        lr: Adam learning rate.
        holdout_frac: fraction at the end of each layer held out for the acceptance test.
        seed: seeds torch for the update (the procedure itself is deterministic on CPU).
        min_improvement: relative hold-out improvement required to accept (0 = not worse).
        grad_clip: max gradient norm (``None``/0 disables).
        max_seconds: optional wall-clock cap; training stops early when reached.
        max_sensitivity_ratio: reject a candidate whose median input Jacobian over ``seqs``
            differs in sign from the reference's or by more than this factor in any entry
            (``0`` = off; see the module docstring).
        reference: the model of the sensitivity rule (default: ``model``); the model adapter
            passes the offline-trained model, so that sensitivities cannot drift over layers.
        scope: ``'all'`` (every parameter) or ``'offset'`` (the output offset only).

    Returns:
        :class:`FineTuneResult`; ``model_new is model`` when rejected.
    """
    t0 = time.perf_counter()
    seqs = [q for q in seqs if len(q) > 0]
    if not seqs:
        raise ValueError('no data to fine-tune on')
    if not 0.0 < holdout_frac < 1.0:
        raise ValueError(f'holdout_frac must be in (0, 1), got {holdout_frac}')
    if lam < 0.0:
        raise ValueError(f'lam must be >= 0, got {lam}')
    if scope not in SCOPES:
        raise ValueError(f'scope must be one of {SCOPES}, got {scope!r}')
    if not (max_sensitivity_ratio == 0.0 or max_sensitivity_ratio > 1.0):
        raise ValueError(f'max_sensitivity_ratio must be 0 (off) or > 1, '
                         f'got {max_sensitivity_ratio}')
    batch = Batch(model, seqs)
    t_max = batch.un.shape[1]
    fit_m, hold_m = holdout_masks(seqs, holdout_frac, t_max)
    dt = batch.mask.dtype
    dev = batch.mask.device
    fit_b = batch.with_mask(torch.as_tensor(fit_m, dtype=dt, device=dev))
    hold_b = batch.with_mask(torch.as_tensor(hold_m, dtype=dt, device=dev))

    def reject(reason, err_old=math.nan, err_new=math.nan, loss=(), fit=(), dist=0.0,
               cand=None):
        return FineTuneResult(model, False, reason, err_old, err_new,
                              time.perf_counter() - t0, list(loss), list(fit), dist,
                              int(fit_b.n_valid), int(hold_b.n_valid), cand)

    if fit_b.n_valid == 0 or hold_b.n_valid == 0:
        return reject(f'not enough valid samples (fit {int(fit_b.n_valid)}, '
                      f'hold-out {int(hold_b.n_valid)})')
    with torch.no_grad():
        model.eval()
        err_old = float(masked_mse(model.forward_norm(batch.un), hold_b))

    new = copy.deepcopy(model)
    new.train()
    if scope == 'offset':
        out = new.lin3 if new.structure == 'narx' else new.out
        params = [out.bias]
    elif scope == 'output':
        out = new.lin3 if new.structure == 'narx' else new.out
        params = [out.weight, out.bias]
    else:
        params = list(new.parameters())
    theta_i = [p.detach().clone() for p in params]
    losses: List[float] = []
    fits: List[float] = []
    if scope == 'offset' and new.structure != 'narx':
        # The output of a recurrent model is linear in d and its state does not depend on
        # it: the loss has its minimum at d_i + delta, delta_j = S_j / (n_j + lam N) (S_j the
        # summed fit residual of output j, n_j its valid samples, N = n_0 + n_1).
        with torch.no_grad():
            r = (batch.yn - new.forward_norm(batch.un)) * fit_b.mask
            n_j = fit_b.mask.sum(dim=(0, 1))
            delta = r.sum(dim=(0, 1)) / (n_j + lam * fit_b.n_valid)
            mse0 = float((r * r).sum() / fit_b.n_valid)
            fits.append(mse0)
            losses.append(mse0)
            new.out.bias.add_(delta)
            mse = float(masked_mse(new.forward_norm(batch.un), fit_b))
            fits.append(mse)
            losses.append(mse + lam * float((delta * delta).sum()))
        epochs = 0
    if scope == 'output' and new.structure != 'narx':
        # y = C h + d with h independent of (C, d): the loss is a ridge regression of each
        # output on [h, 1] with its prior at the current weights, solved in closed form
        # (the Bayesian linear update of the output layer).
        with torch.no_grad():
            h, _ = new.rnn(batch.un)
            phi = torch.cat([h, torch.ones_like(h[..., :1])], dim=-1).double()
            n_all = float(fit_b.n_valid)
            theta = torch.cat([new.out.weight, new.out.bias[:, None]], dim=1).double()
            r0 = (batch.yn - new.forward_norm(batch.un)) * fit_b.mask
            fits.append(float((r0 * r0).sum() / fit_b.n_valid))
            losses.append(fits[-1])
            eye = torch.eye(phi.shape[-1], dtype=phi.dtype)
            for j in range(theta.shape[0]):
                m = fit_b.mask[..., j].double()
                if float(m.sum()) == 0.0:
                    continue
                pm = phi * m[..., None]
                a = torch.einsum('btk,btl->kl', pm, phi) / n_all + lam * eye
                b = torch.einsum('btk,bt->k', pm, batch.yn[..., j].double()) / n_all \
                    + lam * theta[j]
                theta[j] = torch.linalg.solve(a, b)
            new.out.weight.copy_(theta[:, :-1].to(new.out.weight.dtype))
            new.out.bias.copy_(theta[:, -1].to(new.out.bias.dtype))
            mse = float(masked_mse(new.forward_norm(batch.un), fit_b))
            fits.append(mse)
            reg = sum(float(((p - p0) ** 2).sum()) for p, p0 in zip(params, theta_i))
            losses.append(mse + lam * reg)
        epochs = 0
    if epochs > 0:  # Adam (creating it imports torch._dynamo: seconds, once per process)
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(int(seed))
            opt = torch.optim.Adam(params, lr=lr)
            for _ in range(int(epochs)):
                opt.zero_grad(set_to_none=True)
                mse = masked_mse(new.forward_norm(batch.un), fit_b)
                loss = mse
                if lam > 0.0:
                    reg = sum(((p - p0) ** 2).sum() for p, p0 in zip(params, theta_i))
                    loss = mse + lam * reg
                if not torch.isfinite(loss):
                    return reject('non-finite fine-tuning loss', err_old, loss=losses, fit=fits,
                                  cand=new)
                loss.backward()
                if grad_clip:
                    torch.nn.utils.clip_grad_norm_(params, grad_clip)
                opt.step()
                losses.append(float(loss.item()))
                fits.append(float(mse.item()))
                if max_seconds is not None and time.perf_counter() - t0 > max_seconds:
                    break
    new.eval()
    with torch.no_grad():
        err_new = float(masked_mse(new.forward_norm(batch.un), hold_b))
    dist = regularisation_distance(new, model)
    if not math.isfinite(err_new):
        return reject('candidate prediction is not finite', err_old, err_new, losses, fits, dist,
                      new)
    if err_new > err_old * (1.0 - min_improvement):
        return reject(f'rejected: hold-out MSE would rise {err_old:.4g} -> {err_new:.4g}',
                      err_old, err_new, losses, fits, dist, new)
    j_ref = j_new = None
    if max_sensitivity_ratio:
        j_ref = median_sensitivity(reference if reference is not None else model, seqs)
        j_new = median_sensitivity(new, seqs)
        bad = sensitivity_violations(j_ref, j_new, max_sensitivity_ratio)
        if bad:
            res = reject(f'rejected: hold-out MSE {err_old:.4g} -> {err_new:.4g} but the '
                         f'sensitivities leave the factor {max_sensitivity_ratio:g} of the '
                         f'reference model: ' + '; '.join(bad),
                         err_old, err_new, losses, fits, dist, new)
            res.sensitivity_ref, res.sensitivity_new = j_ref, j_new
            return res
    return FineTuneResult(new, True, f'hold-out MSE {err_old:.4g} -> {err_new:.4g}',
                          err_old, err_new, time.perf_counter() - t0, losses, fits, dist,
                          int(fit_b.n_valid), int(hold_b.n_valid), new, j_ref, j_new)

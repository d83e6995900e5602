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
from .models import ProcessModel
from .training import Batch, masked_mse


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
             max_seconds: Optional[float] = None) -> FineTuneResult:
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
    theta_i = [p.detach().clone() for p in new.parameters()]
    params = list(new.parameters())
    losses: List[float] = []
    fits: List[float] = []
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
    if err_new <= err_old * (1.0 - min_improvement):
        return FineTuneResult(new, True, f'hold-out MSE {err_old:.4g} -> {err_new:.4g}',
                              err_old, err_new, time.perf_counter() - t0, losses, fits, dist,
                              int(fit_b.n_valid), int(hold_b.n_valid), new)
    return reject(f'rejected: hold-out MSE would rise {err_old:.4g} -> {err_new:.4g}',
                  err_old, err_new, losses, fits, dist, new)

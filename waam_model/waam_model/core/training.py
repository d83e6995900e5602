"""Offline training and evaluation of :class:`ProcessModel` (paper Sec. II.C, III.C).

Loss: mean squared error of the *normalised* outputs over all valid (non-NaN) entries, each
channel entry counted once. Optimiser: Adam. Recurrent models are trained by backpropagation
through time over whole layers (every layer starts from ``x_0 = 0``); variable-length layers are
padded into one batch and the padding is masked. The NARX is trained in simulation mode (its own
predictions in the regressor, also BPTT) unless ``teacher_forcing=True``.

Default hyper-parameters (chosen for the paper's 5000 full-batch epochs on models of size
3-64): ``lr=1e-2`` with cosine decay to ``lr_min_frac * lr = 1e-3``, gradient-norm clipping at
1.0, full batch (``batch_size=None``), validation every ``log_every=10`` epochs, and the weights
with the lowest validation MSE (training loss without a validation set) are restored at the end.
"""

import copy
import dataclasses
import math
import sys
import time
from typing import Dict, List, Optional

import numpy as np
import torch
from tqdm.auto import tqdm

from .dataset import pad_batch, Sequence
from .models import ProcessModel

#: Least size of a sensitivity entry, in normalised units (output SDs per input SD), that
#: the sensitivity prior asks for with the process's sign. The shipped paper-input model has
#: |J| of 0.1-1 in these units.
SENSITIVITY_MARGIN = 0.02
#: Structures whose training can take the sensitivity prior.
PRIOR_STRUCTURES = ('rnn', 'gru')

# s between two progress frames written into a file (not a terminal)
PROGRESS_FILE_INTERVAL_S = 30.0


@dataclasses.dataclass
class TrainResult:
    """Outcome of :func:`train`.

    Attributes:
        train_loss: normalised training MSE per epoch (before that epoch's update).
        val_epochs: epochs (0-based, after the update) at which validation was run.
        val_mse: normalised validation MSE (free run) at ``val_epochs``.
        best_state: ``state_dict`` (CPU tensors) with the lowest validation MSE, or the lowest
            training loss without validation data.
        best_epoch: epoch of ``best_state``.
        best_loss: the loss/MSE of ``best_state``.
        seconds: wall-clock training time (s).
        device: the device the model was trained on.
        epochs_run: epochs actually run (fewer than asked when early stopping ended it).
    """

    train_loss: List[float]
    val_epochs: List[int]
    val_mse: List[float]
    best_state: Dict[str, torch.Tensor]
    best_epoch: int
    best_loss: float
    seconds: float
    device: str
    epochs_run: int = 0


class Batch:
    """Padded, normalised tensors of a list of sequences for one model (refused with
    ValueError when the model cannot read them as it was trained: `apply.check_sequences`).

    Attributes:
        un: normalised inputs ``[N, T, 2]``.
        yn: normalised targets ``[N, T, 2]`` (NaN replaced by 0).
        yn_teacher: normalised targets with NaN kept (for NARX teacher forcing).
        mask: 1.0 where the target is valid, ``[N, T, 2]``.
        lengths: samples per sequence ``[N]``.
    """

    def __init__(self, model: ProcessModel, seqs: List[Sequence], device=None):
        from .apply import check_sequences
        check_sequences(model, seqs)
        u, y, lengths = pad_batch(list(seqs), model.inputs)
        ref = model.u_mean
        dev = ref.device if device is None else torch.device(device)
        ut = torch.as_tensor(u, dtype=ref.dtype, device=dev)
        yt = torch.as_tensor(y, dtype=ref.dtype, device=dev)
        self.un = torch.nan_to_num((ut - model.u_mean.to(dev)) / model.u_std.to(dev)
                                   * model.u_active.to(dev), nan=0.0)
        self.yn_teacher = (yt - model.y_mean.to(dev)) / model.y_std.to(dev)
        active = torch.tensor([1.0 if a else 0.0 for a in model.outputs_active],
                              dtype=ref.dtype, device=dev)
        self.mask = torch.isfinite(self.yn_teacher).to(ref.dtype) * active
        self.yn = torch.nan_to_num(self.yn_teacher, nan=0.0)
        self.lengths = lengths
        self.n_valid = float(self.mask.sum().item())
        t = torch.arange(self.un.shape[1], device=dev)
        self.tmask = (t[None, :] < torch.as_tensor(lengths, device=dev)[:, None]).to(ref.dtype)

    def subset(self, idx: torch.Tensor) -> 'Batch':
        """Rows ``idx`` of the batch (a shallow copy)."""
        b = copy.copy(self)
        b.un, b.yn, b.yn_teacher, b.mask, b.tmask = (
            self.un[idx], self.yn[idx], self.yn_teacher[idx], self.mask[idx], self.tmask[idx])
        b.lengths = self.lengths[idx.cpu().numpy()]
        b.n_valid = float(b.mask.sum().item())
        return b

    def with_mask(self, mask: torch.Tensor) -> 'Batch':
        """Copy of the batch with the loss mask multiplied by ``mask`` (same shape)."""
        b = copy.copy(self)
        b.mask = self.mask * mask
        b.n_valid = float(b.mask.sum().item())
        return b


def masked_mse(yhat_n: torch.Tensor, batch: Batch) -> torch.Tensor:
    """Mean squared error over the valid entries of ``batch`` (normalised units)."""
    err = (yhat_n - batch.yn) * batch.mask
    return (err * err).sum() / max(batch.n_valid, 1.0)


def batch_loss(model: ProcessModel, batch: Batch, teacher_forcing: bool = False) -> torch.Tensor:
    """Forward ``batch`` through ``model`` (normalised) and return :func:`masked_mse`."""
    tf = batch.yn_teacher if (teacher_forcing and model.structure == 'narx') else None
    return masked_mse(model.forward_norm(batch.un, tf), batch)


def sensitivity_penalty(model: ProcessModel, un: torch.Tensor, h: torch.Tensor,
                        batch: Batch, margin: float = SENSITIVITY_MARGIN) -> torch.Tensor:
    """Mean over the samples of ``batch`` of ``sum_ij relu(margin - s_ij J_ij)^2``: how far the
    model's one-step sensitivity ``J = d yhat / d u`` (normalised units,
    :meth:`ProcessModel.input_jacobian_norm`) falls short of the process's signs ``s``
    (:data:`waam_model.core.analysis.PRIOR_SIGNS`: more wire higher and wider, faster travel
    lower and narrower) by at least ``margin``. Entries of an output the model does not
    predict or of an input the data did not vary are left out."""
    from .analysis import PRIOR_SIGNS
    jac = model.input_jacobian_norm(un, h)
    signs = torch.as_tensor(PRIOR_SIGNS, dtype=jac.dtype, device=jac.device)
    out_act = torch.tensor([1.0 if a else 0.0 for a in model.outputs_active],
                           dtype=jac.dtype, device=jac.device)
    active = out_act[:, None] * model.u_active[None, :2].to(jac.device)
    short = torch.relu(margin - signs * jac) * active
    per_sample = (short * short).sum(dim=(-1, -2))
    return (per_sample * batch.tmask).sum() / batch.tmask.sum().clamp(min=1.0)


def prior_loss(model: ProcessModel, batch: Batch, weight: float,
               margin: float = SENSITIVITY_MARGIN) -> torch.Tensor:
    """:func:`masked_mse` of a recurrent model plus ``weight`` times its
    :func:`sensitivity_penalty`, from one forward pass."""
    h = model.hidden_norm(batch.un)
    loss = masked_mse(model.out(h), batch)
    if weight > 0.0:
        loss = loss + weight * sensitivity_penalty(model, batch.un, h, batch, margin)
    return loss


def _resolve_device(device: str) -> torch.device:
    if device == 'auto':
        return torch.device('cuda' if torch.cuda.is_available() else 'cpu')
    dev = torch.device(device)
    if dev.type == 'cuda' and not torch.cuda.is_available():
        raise ValueError(f'device {device!r} requested but CUDA is not available')
    return dev


def train(model: ProcessModel, train_seqs: List[Sequence],
          val_seqs: Optional[List[Sequence]] = None, epochs: int = 5000, lr: float = 1e-2,
          seed: int = 0, progress: bool = True, device: str = 'cpu', log_every: int = 10,
          batch_size: Optional[int] = None, lr_min_frac: float = 0.1, grad_clip: float = 1.0,
          weight_decay: float = 0.0, teacher_forcing: bool = False,
          restore_best: bool = True, patience: Optional[int] = None,
          sensitivity_prior: float = 0.0,
          sensitivity_margin: float = SENSITIVITY_MARGIN) -> TrainResult:
    """Train ``model`` in place on whole-layer sequences.

    Args:
        model: the model; its normalisation buffers must already be set (e.g. from
            :func:`waam_model.core.dataset.compute_normalisation` of ``train_seqs``).
        train_seqs, val_seqs: layers (:class:`Sequence`); ``val_seqs`` is evaluated in free run.
        epochs: passes over the training set (paper: 5000).
        lr: Adam learning rate at the start; cosine-decayed to ``lr * lr_min_frac``.
        seed: seeds the mini-batch shuffling (no other randomness); CPU training is
            deterministic for a given model initialisation and seed.
        progress: show a tqdm bar with the loss.
        device: ``'cpu'``, ``'cuda'`` or ``'auto'``; the model is moved back to its original
            device at the end.
        log_every: validation / progress-bar update period in epochs.
        batch_size: sequences per Adam step; ``None`` = full batch (one step per epoch).
        grad_clip: max gradient 2-norm (``None`` or 0 disables).
        weight_decay: Adam L2 weight decay.
        teacher_forcing: NARX only; train series-parallel on measured outputs.
        restore_best: load ``best_state`` into the model before returning.
        patience: with validation data, stop once this many epochs have passed without a
            new best validation MSE (``None`` or 0: run every epoch).
        sensitivity_prior: weight of :func:`sensitivity_penalty` in the training loss (0:
            the paper's MSE alone); simple RNN and GRU. The model selection stays on the
            validation MSE.
        sensitivity_margin: the penalty's margin (normalised units).
    """
    train_seqs = list(train_seqs)
    val_seqs = list(val_seqs) if val_seqs else []
    if not train_seqs:
        raise ValueError('no training sequences')
    if epochs < 1:
        raise ValueError(f'epochs must be >= 1, got {epochs}')
    if not (math.isfinite(sensitivity_prior) and sensitivity_prior >= 0.0):
        raise ValueError(f'sensitivity_prior must be a finite number >= 0, got '
                         f'{sensitivity_prior!r}')
    if not (math.isfinite(sensitivity_margin) and sensitivity_margin >= 0.0):
        raise ValueError(f'sensitivity_margin must be a finite number >= 0, got '
                         f'{sensitivity_margin!r}')
    if sensitivity_prior > 0.0 and model.structure not in PRIOR_STRUCTURES:
        raise ValueError(f'the sensitivity prior trains the structures '
                         f'{", ".join(PRIOR_STRUCTURES)}, not {model.structure!r}')
    dev = _resolve_device(device)
    orig_dev = model.u_mean.device
    model.to(dev)
    t0 = time.perf_counter()
    try:
        tb = Batch(model, train_seqs)
        vb = Batch(model, val_seqs) if val_seqs else None
        if tb.n_valid == 0:
            raise ValueError('training sequences contain no valid output samples')
        gen = torch.Generator().manual_seed(int(seed))
        opt = torch.optim.Adam(model.parameters(), lr=lr, weight_decay=weight_decay)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(epochs, 1),
                                                           eta_min=lr * lr_min_frac)
        n = tb.un.shape[0]
        bs = n if not batch_size else int(batch_size)
        hist: List[float] = []
        val_epochs: List[int] = []
        val_mse: List[float] = []
        best_loss = math.inf
        best_epoch = -1
        best_state = prev_state = _cpu_state(model)
        # on a terminal the bar redraws freely; into a file (`waam train > log`) at most
        # one frame every PROGRESS_FILE_INTERVAL_S
        tty = bool(getattr(sys.stderr, 'isatty', lambda: False)())
        bar = tqdm(range(epochs), disable=not progress, desc=f'train {model.structure}',
                   leave=True, dynamic_ncols=tty, file=sys.stderr,
                   mininterval=0.1 if tty else PROGRESS_FILE_INTERVAL_S)
        for epoch in bar:
            model.train()
            perm = torch.randperm(n, generator=gen) if bs < n else torch.arange(n)
            tot, cnt = 0.0, 0.0
            for start in range(0, n, bs):
                sub = tb if bs >= n else tb.subset(perm[start:start + bs].to(dev))
                if sub.n_valid == 0:
                    continue
                opt.zero_grad(set_to_none=True)
                if sensitivity_prior > 0.0:
                    loss = prior_loss(model, sub, sensitivity_prior, sensitivity_margin)
                else:
                    loss = batch_loss(model, sub, teacher_forcing)
                if not torch.isfinite(loss):
                    raise FloatingPointError(f'non-finite training loss at epoch {epoch}')
                loss.backward()
                if grad_clip:
                    torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip)
                opt.step()
                tot += float(loss.item()) * sub.n_valid
                cnt += sub.n_valid
            sched.step()
            ep_loss = tot / max(cnt, 1.0)
            hist.append(ep_loss)
            last = epoch == epochs - 1
            if vb is not None and (epoch % log_every == 0 or last):
                vm = _mse(model, vb)
                val_epochs.append(epoch)
                val_mse.append(vm)
                if vm < best_loss:
                    best_loss, best_epoch, best_state = vm, epoch, _cpu_state(model)
                elif patience and epoch - best_epoch >= patience:
                    break
            elif vb is None:
                # ep_loss belongs to the weights before this epoch's update
                if ep_loss < best_loss:
                    best_loss, best_epoch, best_state = ep_loss, epoch, prev_state
                prev_state = _cpu_state(model)
            if progress and (epoch % log_every == 0 or last):
                post = {'loss': f'{ep_loss:.3e}'}
                if val_mse:
                    post['val'] = f'{val_mse[-1]:.3e}'
                bar.set_postfix(post, refresh=tty)
        bar.close()
        if vb is None:
            final = _mse(model, tb, teacher_forcing)
            if final < best_loss:
                best_loss, best_epoch, best_state = final, epochs, _cpu_state(model)
        if restore_best:
            model.load_state_dict(best_state)
    finally:
        model.to(orig_dev)
    return TrainResult(hist, val_epochs, val_mse, best_state, best_epoch, float(best_loss),
                       time.perf_counter() - t0, str(dev), len(hist))


def _cpu_state(model: ProcessModel) -> Dict[str, torch.Tensor]:
    return {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}


@torch.no_grad()
def _mse(model: ProcessModel, batch: Batch, teacher_forcing: bool = False) -> float:
    model.eval()
    return float(batch_loss(model, batch, teacher_forcing).item())


@torch.no_grad()
def predict_sequences(model: ProcessModel, seqs: List[Sequence],
                      one_step: bool = False) -> List[np.ndarray]:
    """Predictions ``[T_i, 2]`` (m) for each sequence, every layer from ``x_0 = 0``: in free
    run, or with ``one_step`` each one from the measured past (the NN-NARX's regressor filled
    with the measured outputs; a recurrent model never reads its outputs, so both are the
    same for it). The sequences must be what the model was trained on: control periods with
    the context it declares (ValueError otherwise, see `apply.check_sequences`)."""
    seqs = list(seqs)
    if not seqs:
        return []
    model.eval()
    b = Batch(model, seqs)
    teacher = b.yn_teacher if one_step and model.structure == 'narx' else None
    yn = model.forward_norm(b.un, teacher)
    y = model.denormalise_y(yn).cpu().double().numpy()
    return [y[i, :len(q)].copy() for i, q in enumerate(seqs)]


@torch.no_grad()
def evaluate(model: ProcessModel, seqs: List[Sequence], one_step: bool = False
             ) -> Dict[str, float]:
    """Free-run (or, with ``one_step``, one-step: see `predict_sequences`) prediction errors
    over ``seqs``.

    Returns:
        ``mse_norm`` (normalised MSE, the training loss), ``mae_dh``, ``mae_w`` (mean absolute
        error, m), ``p95_dh``, ``p95_w`` (95th percentile absolute error, m), ``n_dh``, ``n_w``
        (measured samples). Channels without measured samples, or that the model does not
        predict, give NaN.
    """
    seqs = list(seqs)
    if not seqs:
        raise ValueError('no sequences to evaluate')
    preds = predict_sequences(model, seqs, one_step)
    err = np.concatenate([p - q.y for p, q in zip(preds, seqs)])
    err[:, [not a for a in model.outputs_active]] = np.nan
    y_std = np.array(model.normalisation()['y_std'])
    en = err / y_std
    valid = np.isfinite(en)
    out = {'mse_norm': float(np.mean(en[valid] ** 2)) if valid.any() else math.nan}
    err = np.abs(err)
    for j, name in enumerate(('dh', 'w')):
        e = err[:, j][np.isfinite(err[:, j])]
        out[f'mae_{name}'] = float(np.mean(e)) if e.size else math.nan
        out[f'p95_{name}'] = float(np.percentile(e, 95)) if e.size else math.nan
        out[f'n_{name}'] = int(e.size)
    return out

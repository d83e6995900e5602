"""Learned in-layer process models: RNN, LSTM, GRU and NN-NARX (paper Sec. II.C, Appendix).

Every model maps the input sequence of one layer ``u = [v_T, v_W]`` (torch speed and wire feed
rate, m/s) to the output sequence ``y = [dh, w]`` (layer height increment and bead width, m).
Normalisation (per-channel mean/std computed from the training data) is stored inside the model
as buffers, so the public :meth:`ProcessModel.forward` takes and returns SI values while the
network itself works on dimensionless signals.

Time alignment (shared with the rest of the project): sample ``k`` holds ``u_k``, the input
applied during control period ``k``, and ``y_k``, the geometry deposited under ``u_k``. For the
recurrent models ``x_{k+1} = f(x_k, u_k)`` and ``yhat_k = C x_{k+1} + d`` with ``x_0 = 0`` at every
layer start, i.e. ``yhat_k = C h_k + d`` where ``h_k`` is the torch RNN output after consuming
``u_k``.

NN-NARX (``structure='narx'``, ``size = n`` the history length): two ``tanh`` hidden layers of
``narx_hidden`` units over the regressor ``[y_{k-1}, ..., y_{k-n}, u_k, ..., u_{k-n+1}]`` (each
entry a 2-vector, newest first, normalised). Before the layer start the histories are padded with
the *physical* zero (no deposit, no motion: ``y = 0 m``, ``u = 0 m/s``), so the network can tell
the arc-on transient apart. In :meth:`ProcessModel.forward` the NARX runs in simulation mode,
i.e. it feeds back its own predictions; passing ``y_teacher`` selects teacher forcing
(series-parallel: the measured outputs fill the regressor, NaN entries replaced by the channel
mean), which is what the paper calls training with standard backpropagation.
"""

import copy
from typing import Dict, Optional, Tuple, Union

import numpy as np
import torch
from torch import nn

from .context import check_inputs, PAPER_INPUTS

STRUCTURES = ('rnn', 'lstm', 'gru', 'narx')
N_U = 2
N_Y = 2
DEFAULT_NARX_HIDDEN = 32

Norm = Dict[str, list]


def identity_normalisation(n_in: int = N_U) -> Norm:
    """Return a normalisation that leaves signals unchanged (mean 0, std 1 for each channel)."""
    return {'u_mean': [0.0] * n_in, 'u_std': [1.0] * n_in, 'u_active': [1.0] * n_in,
            'y_mean': [0.0, 0.0], 'y_std': [1.0, 1.0], 'y_active': [1.0, 1.0]}


def _check_norm(norm: Optional[dict], n_in: int) -> Norm:
    if norm is None:
        return identity_normalisation(n_in)
    out = {}
    sizes = {'u_mean': n_in, 'u_std': n_in, 'u_active': n_in, 'y_mean': N_Y, 'y_std': N_Y,
             'y_active': N_Y}
    for key, n in sizes.items():
        if key not in norm:
            if key.endswith('_active'):
                out[key] = [1.0] * n
                continue
            raise ValueError(f'normalisation is missing {key!r}')
        val = np.asarray(norm[key], dtype=float).reshape(-1)
        if val.shape != (n,) or not np.all(np.isfinite(val)):
            raise ValueError(f'normalisation {key!r} must be {n} finite numbers, got {norm[key]!r}')
        if key.endswith('_std') and np.any(val <= 0.0):
            raise ValueError(f'normalisation {key!r} must be positive, got {val.tolist()}')
        if key.endswith('_active') and not np.all((val == 0.0) | (val == 1.0)):
            raise ValueError(f'normalisation {key!r} must hold 0 or 1, got {val.tolist()}')
        out[key] = [float(v) for v in val]
    return out


class ProcessModel(nn.Module):
    """Recurrent or NARX model of the in-layer WAAM dynamics with SI inputs and outputs.

    Args:
        structure: one of ``'rnn'`` (Elman, tanh), ``'lstm'``, ``'gru'``, ``'narx'``.
        size: hidden-state size (rnn/lstm/gru) or history length ``n`` (narx), >= 1.
        norm: dict with ``u_mean``, ``u_std`` (one value per input, SI units), ``u_active`` (0
            for an input the data did not vary: it enters as 0 and gets no sensitivity),
            ``y_mean``, ``y_std`` (m) and ``y_active`` (0 for an output the data did not
            measure); ``None`` means identity.
        narx_hidden: units in each of the two NARX hidden layers (ignored otherwise).
        inputs: input names, ``v_T``, ``v_W`` first, then context
            (:mod:`waam_model.core.context`); default the paper's two.

    Attributes:
        u_mean, u_std, u_active: input normalisation buffers, shape ``(n_in,)``, SI units
            (``u_active`` is not saved in the state dict; it comes with the normalisation).
        y_mean, y_std: output normalisation buffers, shape ``(2,)``, m.
        outputs_active: which of (dh, w) the model predicts.
        rnn: the ``torch.nn.RNN/LSTM/GRU`` (one layer, batch_first) for recurrent structures.
        out: ``nn.Linear(size, 2)``, the output map ``C x + d`` in normalised units.
        lin1, lin2, lin3: the NARX layers ``4n -> h -> h -> 2``.
    """

    def __init__(self, structure: str, size: int, norm: Optional[dict] = None,
                 narx_hidden: int = DEFAULT_NARX_HIDDEN, inputs=PAPER_INPUTS):
        super().__init__()
        if structure not in STRUCTURES:
            raise ValueError(f'structure must be one of {STRUCTURES}, got {structure!r}')
        if int(size) != size or size < 1:
            raise ValueError(f'size must be a positive integer, got {size!r}')
        if int(narx_hidden) != narx_hidden or narx_hidden < 1:
            raise ValueError(f'narx_hidden must be a positive integer, got {narx_hidden!r}')
        self.structure = structure
        self.size = int(size)
        self.narx_hidden = int(narx_hidden)
        self.inputs = check_inputs(inputs)
        self.n_in = n_in = len(self.inputs)
        norm = _check_norm(norm, n_in)
        for key in ('u_mean', 'u_std', 'y_mean', 'y_std'):
            self.register_buffer(key, torch.tensor(norm[key], dtype=torch.float32))
        self.register_buffer('u_active', torch.tensor(norm['u_active'], dtype=torch.float32),
                             persistent=False)
        self.outputs_active = tuple(bool(v) for v in norm['y_active'])
        if structure == 'rnn':
            self.rnn = nn.RNN(n_in, self.size, nonlinearity='tanh', batch_first=True)
        elif structure == 'lstm':
            self.rnn = nn.LSTM(n_in, self.size, batch_first=True)
        elif structure == 'gru':
            self.rnn = nn.GRU(n_in, self.size, batch_first=True)
        if structure == 'narx':
            n = self.size
            self.lin1 = nn.Linear(N_Y * n + n_in * n, self.narx_hidden)
            self.lin2 = nn.Linear(self.narx_hidden, self.narx_hidden)
            self.lin3 = nn.Linear(self.narx_hidden, N_Y)
        else:
            self.out = nn.Linear(self.size, N_Y)

    # ----------------------------------------------------------------- description
    def config(self) -> dict:
        """Return the constructor arguments other than the normalisation."""
        return {'structure': self.structure, 'size': self.size, 'narx_hidden': self.narx_hidden,
                'inputs': list(self.inputs)}

    def normalisation(self) -> Norm:
        """Return the normalisation as plain lists (SI units)."""
        out = {k: [float(v) for v in getattr(self, k).detach().cpu().tolist()]
               for k in ('u_mean', 'u_std', 'u_active', 'y_mean', 'y_std')}
        out['y_active'] = [1.0 if a else 0.0 for a in self.outputs_active]
        return out

    @property
    def identified(self) -> list:
        """Per input, whether the training data varied it (the model has a sensitivity)."""
        return [bool(v) for v in self.u_active.tolist()]

    @property
    def state_dim(self) -> int:
        """Dimension of the (dimensionless) model state used by the online predictor."""
        if self.structure == 'lstm':
            return 2 * self.size
        if self.structure == 'narx':
            return N_Y * self.size + self.n_in * (self.size - 1)
        return self.size

    def extra_repr(self) -> str:
        return f'structure={self.structure!r}, size={self.size}'

    # ------------------------------------------------------------- normalisation
    def normalise_u(self, u: torch.Tensor) -> torch.Tensor:
        """SI input (m/s; context in its units) -> dimensionless input.

        An input the data did not vary enters as 0, and so does missing context (NaN).
        """
        return torch.nan_to_num((u - self.u_mean) / self.u_std * self.u_active, nan=0.0)

    def normalise_y(self, y: torch.Tensor) -> torch.Tensor:
        """SI output (m) -> dimensionless output."""
        return (y - self.y_mean) / self.y_std

    def denormalise_y(self, yn: torch.Tensor) -> torch.Tensor:
        """Dimensionless output -> SI output (m)."""
        return yn * self.y_std + self.y_mean

    def _pads(self) -> Tuple[torch.Tensor, torch.Tensor]:
        """Normalised values of the physical zero used to pad the NARX histories (context:
        its mean)."""
        pad_u = -self.u_mean / self.u_std * self.u_active
        pad_u = torch.cat([pad_u[:N_U], torch.zeros_like(pad_u[N_U:])])
        return pad_u, -self.y_mean / self.y_std

    # ------------------------------------------------------------------- forward
    def forward(self, u: torch.Tensor, y_teacher: Optional[torch.Tensor] = None) -> torch.Tensor:
        """Predict a batch of layer output sequences from their input sequences.

        Args:
            u: inputs ``[B, T, n_in]`` (or ``[T, n_in]``), ``[v_T, v_W]`` in m/s and the
                context; every sequence starts at a layer start (``x_0 = 0``).
            y_teacher: NARX only, optional measured outputs ``[B, T, 2]`` in m for teacher
                forcing; ignored by the recurrent structures.

        Returns:
            Predicted ``[dh, w]`` in m with the same leading shape as ``u``.
        """
        squeeze = u.dim() == 2
        if squeeze:
            u = u.unsqueeze(0)
            if y_teacher is not None:
                y_teacher = y_teacher.unsqueeze(0)
        yt = None if y_teacher is None else self.normalise_y(y_teacher)
        y = self.denormalise_y(self.forward_norm(self.normalise_u(u), yt))
        return y.squeeze(0) if squeeze else y

    def forward_norm(self, un: torch.Tensor,
                     yn_teacher: Optional[torch.Tensor] = None) -> torch.Tensor:
        """Forward pass in normalised coordinates: ``un [B, T, 2] -> yn [B, T, 2]``.

        For the Elman RNN on the CPU with gradients enabled, the hidden sequence is computed by
        :class:`ElmanBPTT` (same forward as ``nn.RNN``, hand-written backward through time,
        about 3x faster to train than the per-step autograd graph; gradients equal up to
        rounding).
        """
        if self.structure != 'narx':
            return self.out(self.hidden_norm(un))
        return self._narx_forward(un, yn_teacher)

    def hidden_norm(self, un: torch.Tensor) -> torch.Tensor:
        """Hidden sequence ``h [B, T, size]`` of a recurrent structure from normalised inputs
        ``un [B, T, n_in]`` (``forward_norm = out(hidden_norm)``); ValueError for the NARX."""
        if self.structure == 'narx':
            raise ValueError('the NN-NARX has no hidden sequence')
        if self.structure == 'rnn' and un.device.type == 'cpu' and torch.is_grad_enabled():
            r = self.rnn
            return ElmanBPTT.apply(un, r.weight_ih_l0, r.weight_hh_l0, r.bias_ih_l0,
                                   r.bias_hh_l0)
        h, _ = self.rnn(un)
        return h

    def input_jacobian_norm(self, un: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """The controller's sensitivity ``J_k = d yhat_k / d u_k`` to ``(v_T, v_W)`` at every
        sample, in normalised units, ``[B, T, 2, 2]`` (rows dh, w), from the normalised inputs
        ``un`` and their hidden sequence ``h`` (:meth:`hidden_norm`): the derivative of one step with the state before it
        held, as :class:`waam_model.core.fastpath.OnlinePredictor` gives it to the QP.
        Differentiable in the weights. Simple RNN and GRU (ValueError for the others)."""
        c = self.out.weight                                   # [2, H]
        if self.structure == 'rnn':
            w_u = self.rnn.weight_ih_l0[:, :N_U]              # [H, 2]
            dh_du = (1.0 - h * h).unsqueeze(-1) * w_u         # [B, T, H, 2]
        elif self.structure == 'gru':
            hs = self.size
            r_ = self.rnn
            h_prev = torch.cat([torch.zeros_like(h[:, :1]), h[:, :-1]], dim=1)
            gh = h_prev @ r_.weight_hh_l0.t() + r_.bias_hh_l0
            gi = un @ r_.weight_ih_l0.t() + r_.bias_ih_l0
            rz = torch.sigmoid(gi[..., :2 * hs] + gh[..., :2 * hs])
            r, z = rz[..., :hs], rz[..., hs:]
            ghn = gh[..., 2 * hs:]
            n = torch.tanh(gi[..., 2 * hs:] + r * ghn)
            a_n = (1.0 - z) * (1.0 - n * n)
            a_r = a_n * ghn * r * (1.0 - r)
            a_z = (h_prev - n) * z * (1.0 - z)
            w = r_.weight_ih_l0[:, :N_U]
            dh_du = (a_r.unsqueeze(-1) * w[:hs] + a_z.unsqueeze(-1) * w[hs:2 * hs]
                     + a_n.unsqueeze(-1) * w[2 * hs:])
        else:
            raise ValueError(f'the input Jacobian in training is for the simple RNN and the '
                             f'GRU, not {self.structure!r}')
        return torch.einsum('yh,bthu->btyu', c, dh_du)

    def _narx_forward(self, un: torch.Tensor, yn_teacher: Optional[torch.Tensor]) -> torch.Tensor:
        n = self.size
        bsz, t_len, _ = un.shape
        pad_u, pad_y = self._pads()
        n_in = self.n_in
        upad = torch.cat([pad_u.expand(bsz, n - 1, n_in), un], dim=1)
        # window for sample k, newest first: [u_k, u_{k-1}, ..., u_{k-n+1}]
        uwin = torch.cat([upad[:, n - 1 - j:n - 1 - j + t_len] for j in range(n)], dim=-1)
        w1 = self.lin1.weight
        w1y, w1u = w1[:, :N_Y * n], w1[:, N_Y * n:]
        pre_u = uwin @ w1u.t() + self.lin1.bias
        if yn_teacher is not None:
            yt = torch.nan_to_num(yn_teacher, nan=0.0)
            ypad = torch.cat([pad_y.expand(bsz, n, N_Y), yt], dim=1)
            ywin = torch.cat([ypad[:, n - 1 - j:n - 1 - j + t_len] for j in range(n)], dim=-1)
            x1 = torch.tanh(pre_u + ywin @ w1y.t())
            return self.lin3(torch.tanh(self.lin2(x1)))
        yhist = pad_y.repeat(n).expand(bsz, N_Y * n)
        outs = []
        for k in range(t_len):
            x1 = torch.tanh(pre_u[:, k] + yhist @ w1y.t())
            yk = self.lin3(torch.tanh(self.lin2(x1)))
            outs.append(yk)
            yhist = torch.cat([yk, yhist[:, :N_Y * (n - 1)]], dim=-1)
        return torch.stack(outs, dim=1)

    # -------------------------------------------------------------- single step
    def initial_state(self, batch_size: int = 1):
        """Return the layer-start state ``x_0`` for :meth:`step` (zeros / padded histories)."""
        ref = self.u_mean
        if self.structure in ('rnn', 'gru'):
            return torch.zeros(1, batch_size, self.size, dtype=ref.dtype, device=ref.device)
        if self.structure == 'lstm':
            z = torch.zeros(1, batch_size, self.size, dtype=ref.dtype, device=ref.device)
            return (z, z.clone())
        pad_u, pad_y = self._pads()
        n = self.size
        return (pad_y.repeat(n).expand(batch_size, N_Y * n).clone(),
                pad_u.repeat(n - 1).expand(batch_size, self.n_in * (n - 1)).clone())

    def step(self, u: torch.Tensor, state=None):
        """Advance one control period: ``(u_k [B, n_in], x_k) -> (yhat_k [B, 2] m, x_{k+1})``.

        This is the framework single-step path (used for timing comparisons and tests); the
        per-tick controller path is :class:`waam_model.core.fastpath.OnlinePredictor`.
        """
        if u.dim() == 1:
            u = u.unsqueeze(0)
        if state is None:
            state = self.initial_state(u.shape[0])
        un = self.normalise_u(u)
        if self.structure != 'narx':
            h, state = self.rnn(un.unsqueeze(1), state)
            return self.denormalise_y(self.out(h[:, 0])), state
        yhist, uhist = state
        n = self.size
        x1 = torch.tanh(self.lin1(torch.cat([yhist, un, uhist], dim=-1)))
        yn = self.lin3(torch.tanh(self.lin2(x1)))
        new_state = (torch.cat([yn, yhist], dim=-1)[:, :N_Y * n],
                     torch.cat([un, uhist], dim=-1)[:, :self.n_in * (n - 1)])
        return self.denormalise_y(yn), new_state

    def copy(self) -> 'ProcessModel':
        """Return a deep copy (same weights, independent parameters)."""
        return copy.deepcopy(self)


class ElmanBPTT(torch.autograd.Function):
    """Hidden sequence of a one-layer tanh RNN from ``h_{-1} = 0`` with a manual BPTT backward.

    ``h_t = tanh(W_ih x_t + b_ih + W_hh h_{t-1} + b_hh)``; inputs ``x [B, T, n_in]``, output
    ``h [B, T, H]``. The forward calls the same kernel as ``nn.RNN``; the backward runs one fused
    ``addmm`` and one multiply per time step instead of a per-step autograd graph.
    """

    @staticmethod
    def forward(ctx, x, w_ih, w_hh, b_ih, b_hh):
        h0 = torch.zeros(1, x.shape[0], w_hh.shape[0], dtype=x.dtype, device=x.device)
        h, _ = torch._VF.rnn_tanh(x, h0, (w_ih, w_hh, b_ih, b_hh), True, 1, 0.0, False,
                                  False, True)
        ctx.save_for_backward(x, w_ih, w_hh, h)
        return h

    @staticmethod
    def backward(ctx, grad_h):
        x, w_ih, w_hh, h = ctx.saved_tensors
        t_len = h.shape[1]
        dtanh = (1.0 - h * h).unbind(1)
        g = grad_h.unbind(1)
        das = [None] * t_len
        dh = g[t_len - 1]
        for t in range(t_len - 1, 0, -1):
            das[t] = da_t = dh * dtanh[t]
            dh = torch.addmm(g[t - 1], da_t, w_hh)
        das[0] = dh * dtanh[0]
        da = torch.stack(das, dim=1)
        h_prev = torch.cat([torch.zeros_like(h[:, :1]), h[:, :-1]], dim=1)
        da2 = da.reshape(-1, da.shape[-1])
        d_w_ih = da2.t() @ x.reshape(-1, x.shape[-1])
        d_w_hh = da2.t() @ h_prev.reshape(-1, h.shape[-1])
        d_b = da2.sum(0)
        d_x = da @ w_ih if ctx.needs_input_grad[0] else None
        return d_x, d_w_ih, d_w_hh, d_b, d_b.clone()


def make_model(structure: str, size: int, norm: Optional[dict] = None, seed: int = 0,
               narx_hidden: int = DEFAULT_NARX_HIDDEN, inputs=PAPER_INPUTS) -> ProcessModel:
    """Build a freshly initialised :class:`ProcessModel`.

    Args:
        structure: ``'rnn'``, ``'lstm'``, ``'gru'`` or ``'narx'``.
        size: hidden size (rnn/lstm/gru) or history length (narx); the paper uses 3, 8, 16, 64.
        norm: normalisation dict (see :func:`waam_model.core.dataset.compute_normalisation`);
            ``None`` for identity.
        seed: seed of the weight initialisation (PyTorch default schemes); the global torch RNG
            is left untouched.
        narx_hidden: NARX hidden-layer width (default 32).
        inputs: input names (see :class:`ProcessModel`).
    """
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(int(seed))
        return ProcessModel(structure, size, norm=norm, narx_hidden=narx_hidden, inputs=inputs)


def as_tensor(x: Union[np.ndarray, torch.Tensor, list], like: torch.Tensor) -> torch.Tensor:
    """Convert ``x`` to a tensor with the dtype and device of ``like``."""
    return torch.as_tensor(np.asarray(x) if not torch.is_tensor(x) else x,
                           dtype=like.dtype, device=like.device)


@torch.no_grad()
def simulate(model: ProcessModel, u: np.ndarray) -> np.ndarray:
    """Free-run ``model`` on one layer's inputs ``u [T, n_in]`` -> outputs ``[T, 2]`` (m)."""
    ut = as_tensor(np.asarray(u, dtype=float), model.u_mean)
    return model(ut).cpu().numpy().astype(float)

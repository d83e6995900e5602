"""NumPy export of a trained :class:`ProcessModel` for the 10 Hz per-tick prediction path.

A framework call per control period costs 50-100 us of dispatch overhead; the same arithmetic
in NumPy float64 for a size-16 RNN takes a few microseconds. The predictor keeps the model state
and implements the one-step-ahead prediction of the paper (Sec. II.E):

* at period ``k`` the state is ``x_k`` (after the input ``u_{k-1}`` applied during period
  ``k-1``);
* free response ``ybar = C f(x_k, u_{k-1}) + d`` and Jacobian ``J = C df/du (x_k, u_{k-1})``;
* the predicted output for a candidate ``u_k = u_{k-1} + du`` is ``ybar + J du``.

Typical use per layer::

    p = OnlinePredictor.from_model(model)
    p.reset()                       # arc on, x_0 = 0
    ybar, J = p.predict(u_init)     # period 0, linearised about the initial command
    ...                             # controller picks u_0
    ybar, J = p.step(u_0)           # period 1: x_1 = f(x_0, u_0), then predict about u_0

Units: ``u`` in m/s (``[v_T, v_W]``), ``ybar`` in m (``[dh, w]``), ``J`` in m per (m/s), rows
``[dh, w]`` and columns ``[v_T, v_W]``. A context-aware model (``model.inputs`` beyond
``v_T, v_W``) takes its context as the optional ``context`` argument of ``advance``,
``predict`` and ``step`` (one value per context input, in the model's order, NaN = unknown:
the training mean); J stays the sensitivity to ``[v_T, v_W]``. An input the training data
did not vary has a zero column in J. The state is dimensionless (hidden state of the network;
``[h, c]`` for the LSTM; normalised ``[y_{k-1..k-n}, u_{k-1..k-n+1}]`` for the NARX).

The gate equations follow PyTorch exactly (GRU: ``n = tanh(W_in u + b_in + r * (W_hn h + b_hn))``,
``h' = (1 - z) n + z h``; LSTM gate order i, f, g, o), which differs cosmetically from the
paper's appendix.
"""

import copy
import time
from typing import Tuple

import numpy as np
import torch

from .models import N_U, N_Y, ProcessModel


def _sig(x: np.ndarray) -> np.ndarray:
    # one ufunc instead of three; identical to 1 / (1 + exp(-x)) up to rounding
    return 0.5 + 0.5 * np.tanh(0.5 * x)


def _np(t: torch.Tensor) -> np.ndarray:
    return t.detach().cpu().double().numpy().copy()


class OnlinePredictor:
    """Per-tick NumPy predictor; build it with :meth:`from_model`."""

    structure = ''

    def __init__(self, model: ProcessModel):
        self.size = model.size
        self.inputs = tuple(model.inputs)
        self.n_in = len(self.inputs)
        norm = model.normalisation()
        # Fold the normalisation in float64 from the float32 buffers the torch model uses,
        # so both paths normalise identically; inactive inputs have a zero scale.
        self.u_mean = np.array(norm['u_mean'], dtype=float)
        self.u_std = np.array(norm['u_std'], dtype=float)
        self.u_scale = np.array(norm['u_active'], dtype=float) / self.u_std
        self.y_mean = np.array(norm['y_mean'], dtype=float)
        self.y_std = np.array(norm['y_std'], dtype=float)
        self._z = np.array(self.u_mean, dtype=float)
        self._load(model)
        self.reset()

    def _input(self, u, context=None) -> np.ndarray:
        """The full model input [v_T, v_W, context...] (missing context: its mean)."""
        z = self._z
        z[:N_U] = u
        if self.n_in > N_U:
            if context is None:
                z[N_U:] = self.u_mean[N_U:]
            else:
                c = np.asarray(context, dtype=float).reshape(-1)
                if c.shape != (self.n_in - N_U,):
                    raise ValueError(f'context must have {self.n_in - N_U} values '
                                     f'{self.inputs[N_U:]}, got {c.shape[0]}')
                z[N_U:] = np.where(np.isfinite(c), c, self.u_mean[N_U:])
        return z

    @staticmethod
    def from_model(model: ProcessModel) -> 'OnlinePredictor':
        """Export the current weights of ``model`` (copied; later training does not affect it)."""
        cls = {'rnn': _RNNPredictor, 'gru': _GRUPredictor, 'lstm': _LSTMPredictor,
               'narx': _NARXPredictor}[model.structure]
        return cls(model)

    # interface implemented by the subclasses ------------------------------------
    def _load(self, model: ProcessModel) -> None:
        raise NotImplementedError

    def reset(self) -> None:
        """Layer start (arc on): ``x = x_0`` (zeros; padded histories for the NARX)."""
        raise NotImplementedError

    def advance(self, u_prev, context=None) -> None:
        """Consume the input applied during the last period: ``x <- f(x, u_prev)`` (u in m/s)."""
        raise NotImplementedError

    def predict(self, u_prev, context=None) -> Tuple[np.ndarray, np.ndarray]:
        """Return ``(ybar [2] m, J [2, 2] m/(m/s))`` about ``u_prev``; the state is unchanged."""
        raise NotImplementedError

    def state_jacobian(self, u) -> np.ndarray:
        """Return ``df/dx`` at the current state and input ``u`` (dimensionless, square)."""
        raise NotImplementedError

    @property
    def state(self) -> np.ndarray:
        """Copy of the current (dimensionless) state ``x_k`` as a 1-D float64 array."""
        raise NotImplementedError

    def set_state(self, x) -> None:
        """Overwrite the state with ``x`` (as returned by :attr:`state`)."""
        raise NotImplementedError

    # shared -------------------------------------------------------------------
    def step(self, u_prev, context=None, context_next=None) -> Tuple[np.ndarray, np.ndarray]:
        """:meth:`advance` with ``u_prev`` (and the context of the period it was applied in)
        then :meth:`predict` about ``u_prev`` (with ``context_next``, default ``context``)."""
        self.advance(u_prev, context)
        return self.predict(u_prev, context if context_next is None else context_next)

    def state_norm(self) -> float:
        """Euclidean norm of the (dimensionless) state."""
        return float(np.linalg.norm(self.state))

    def simulate(self, u_seq) -> np.ndarray:
        """Free-run a whole layer from ``x_0``: ``u [T, n_in]`` (inputs, then context) ->
        ``yhat [T, 2]`` m.

        ``yhat_k = C f(x_k, u_k) + d``; the predictor's state is left at ``x_T``.
        """
        u_seq = np.asarray(u_seq, dtype=float)
        self.reset()
        out = np.empty((len(u_seq), N_Y))
        for k, z in enumerate(u_seq):
            u, c = z[:N_U], (z[N_U:] if self.n_in > N_U else None)
            out[k] = self.predict(u, c)[0]
            self.advance(u, c)
        return out


class _RNNPredictor(OnlinePredictor):
    structure = 'rnn'

    def _load(self, model):
        r = model.rnn
        w_ih = _np(r.weight_ih_l0)
        b = _np(r.bias_ih_l0) + _np(r.bias_hh_l0)
        # fold the input normalisation into the weights: W (u - m) / s = (W / s) u - (W / s) m
        self._wu = w_ih * self.u_scale[None, :]
        self._b = b - self._wu @ self.u_mean
        self._wu2 = np.ascontiguousarray(self._wu[:, :N_U])
        self._whh = _np(r.weight_hh_l0)
        self._c = self.y_std[:, None] * _np(model.out.weight)
        self._d = self.y_std * _np(model.out.bias) + self.y_mean

    def reset(self):
        self._h = np.zeros(self.size)

    def advance(self, u_prev, context=None):
        z = self._input(u_prev, context)
        self._h = np.tanh(self._wu @ z + self._whh @ self._h + self._b)

    def predict(self, u_prev, context=None):
        z = self._input(u_prev, context)
        h1 = np.tanh(self._wu @ z + self._whh @ self._h + self._b)
        return self._c @ h1 + self._d, (self._c * (1.0 - h1 * h1)) @ self._wu2

    def step(self, u_prev, context=None, context_next=None):
        a_u = self._wu @ self._input(u_prev, context) + self._b
        self._h = h = np.tanh(a_u + self._whh @ self._h)
        if context_next is not None:
            a_u = self._wu @ self._input(u_prev, context_next) + self._b
        h1 = np.tanh(a_u + self._whh @ h)
        return self._c @ h1 + self._d, (self._c * (1.0 - h1 * h1)) @ self._wu2

    def state_jacobian(self, u, context=None):
        h1 = np.tanh(self._wu @ self._input(u, context) + self._whh @ self._h + self._b)
        return (1.0 - h1 * h1)[:, None] * self._whh

    @property
    def state(self):
        return self._h.copy()

    def set_state(self, x):
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.shape != (self.size,):
            raise ValueError(f'state must have {self.size} entries, got {x.shape}')
        self._h = x.copy()


class _GRUPredictor(OnlinePredictor):
    structure = 'gru'

    def _load(self, model):
        r = model.rnn
        w_ih = _np(r.weight_ih_l0)
        self._wi = w_ih * self.u_scale[None, :]
        self._bi = _np(r.bias_ih_l0) - self._wi @ self.u_mean
        self._wi2 = np.ascontiguousarray(self._wi[:, :N_U])
        self._wh = _np(r.weight_hh_l0)
        self._bh = _np(r.bias_hh_l0)
        self._c = self.y_std[:, None] * _np(model.out.weight)
        self._c3 = np.tile(self._c, (1, 3))
        self._d = self.y_std * _np(model.out.bias) + self.y_mean

    def reset(self):
        self._h = np.zeros(self.size)

    def _gates(self, u):
        hs = self.size
        gi = self._wi @ u + self._bi
        gh = self._wh @ self._h + self._bh
        rz = _sig(gi[:2 * hs] + gh[:2 * hs])
        r = rz[:hs]
        z = rz[hs:]
        ghn = gh[2 * hs:]
        n = np.tanh(gi[2 * hs:] + r * ghn)
        return r, z, n, ghn

    def advance(self, u_prev, context=None):
        _, z, n, _ = self._gates(self._input(u_prev, context))
        self._h = n + z * (self._h - n)

    def predict(self, u_prev, context=None):
        r, z, n, ghn = self._gates(self._input(u_prev, context))
        h1 = n + z * (self._h - n)
        # dh'/du = diag(a_r) W_ir + diag(a_z) W_iz + diag(a_n) W_in with the row blocks of W_i
        a_n = (1.0 - z) * (1.0 - n * n)
        a = np.concatenate([a_n * ghn * r * (1.0 - r), (self._h - n) * z * (1.0 - z), a_n])
        return self._c @ h1 + self._d, (self._c3 * a) @ self._wi2

    def state_jacobian(self, u, context=None):
        hs = self.size
        r, z, n, ghn = self._gates(self._input(u, context))
        wh = self._wh
        dr = (r * (1.0 - r))[:, None] * wh[:hs]
        dz = (z * (1.0 - z))[:, None] * wh[hs:2 * hs]
        dn = (1.0 - n * n)[:, None] * (r[:, None] * wh[2 * hs:] + ghn[:, None] * dr)
        return (1.0 - z)[:, None] * dn + (self._h - n)[:, None] * dz + np.diag(z)

    @property
    def state(self):
        return self._h.copy()

    def set_state(self, x):
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.shape != (self.size,):
            raise ValueError(f'state must have {self.size} entries, got {x.shape}')
        self._h = x.copy()


class _LSTMPredictor(OnlinePredictor):
    structure = 'lstm'

    def _load(self, model):
        r = model.rnn
        w_ih = _np(r.weight_ih_l0)
        self._wi = w_ih * self.u_scale[None, :]
        self._b = _np(r.bias_ih_l0) + _np(r.bias_hh_l0) - self._wi @ self.u_mean
        self._wi2 = np.ascontiguousarray(self._wi[:, :N_U])
        self._wh = _np(r.weight_hh_l0)
        self._c_out = self.y_std[:, None] * _np(model.out.weight)
        self._c4 = np.tile(self._c_out, (1, 4))
        self._d = self.y_std * _np(model.out.bias) + self.y_mean

    def reset(self):
        self._h = np.zeros(self.size)
        self._cell = np.zeros(self.size)

    def _gates(self, u):
        hs = self.size
        g = self._wi @ u + self._wh @ self._h + self._b
        sg = _sig(g)
        i = sg[:hs]
        f = sg[hs:2 * hs]
        o = sg[3 * hs:]
        gg = np.tanh(g[2 * hs:3 * hs])
        c1 = f * self._cell + i * gg
        tc = np.tanh(c1)
        return i, f, gg, o, c1, tc

    def advance(self, u_prev, context=None):
        _, _, _, o, c1, tc = self._gates(self._input(u_prev, context))
        self._h = o * tc
        self._cell = c1

    def _d_dw(self, w, i, f, gg, o, tc):
        hs = self.size
        di = (i * (1.0 - i))[:, None] * w[:hs]
        df = (f * (1.0 - f))[:, None] * w[hs:2 * hs]
        dg = (1.0 - gg * gg)[:, None] * w[2 * hs:3 * hs]
        do = (o * (1.0 - o))[:, None] * w[3 * hs:]
        dc = self._cell[:, None] * df + gg[:, None] * di + i[:, None] * dg
        dh = tc[:, None] * do + (o * (1.0 - tc * tc))[:, None] * dc
        return dh, dc

    def predict(self, u_prev, context=None):
        i, f, gg, o, c1, tc = self._gates(self._input(u_prev, context))
        # dh'/du = sum over gates of diag(a_gate) W_i,gate (row blocks i, f, g, o of W_i)
        k = o * (1.0 - tc * tc)
        a = np.concatenate([k * gg * i * (1.0 - i), k * self._cell * f * (1.0 - f),
                            k * i * (1.0 - gg * gg), tc * o * (1.0 - o)])
        return self._c_out @ (o * tc) + self._d, (self._c4 * a) @ self._wi2

    def state_jacobian(self, u, context=None):
        """Jacobian of ``[h', c']`` wrt ``[h, c]`` (``2 size`` square)."""
        i, f, gg, o, c1, tc = self._gates(self._input(u, context))
        dh_dh, dc_dh = self._d_dw(self._wh, i, f, gg, o, tc)
        dc_dc = np.diag(f)
        dh_dc = np.diag(o * (1.0 - tc * tc) * f)
        return np.block([[dh_dh, dh_dc], [dc_dh, dc_dc]])

    @property
    def state(self):
        return np.concatenate([self._h, self._cell])

    def set_state(self, x):
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.shape != (2 * self.size,):
            raise ValueError(f'state must have {2 * self.size} entries ([h, c]), got {x.shape}')
        self._h = x[:self.size].copy()
        self._cell = x[self.size:].copy()


class _NARXPredictor(OnlinePredictor):
    structure = 'narx'

    def _load(self, model):
        n = self.size
        m = self.n_in
        w1 = _np(model.lin1.weight)
        self._w1y = w1[:, :N_Y * n]
        self._w1u0 = w1[:, N_Y * n:N_Y * n + m]
        self._w1ur = w1[:, N_Y * n + m:]
        self._b1 = _np(model.lin1.bias)
        self._w2 = _np(model.lin2.weight)
        self._b2 = _np(model.lin2.bias)
        self._w3 = _np(model.lin3.weight)
        self._b3 = _np(model.lin3.bias)
        self._inv = self.u_scale.copy()
        pad = -self.u_mean * self._inv
        pad[N_U:] = 0.0
        self._pad_u = pad
        self._pad_y = -self.y_mean / self.y_std

    def reset(self):
        n = self.size
        self._yh = np.tile(self._pad_y, n)
        self._uh = np.tile(self._pad_u, n - 1)

    def _forward(self, un):
        x1 = np.tanh(self._w1y @ self._yh + self._w1u0 @ un + self._w1ur @ self._uh + self._b1)
        x2 = np.tanh(self._w2 @ x1 + self._b2)
        return x1, x2, self._w3 @ x2 + self._b3

    def _norm(self, u, context):
        return (self._input(u, context) - self.u_mean) * self._inv

    def advance(self, u_prev, context=None):
        un = self._norm(u_prev, context)
        _, _, yn = self._forward(un)
        n = self.size
        self._yh = np.concatenate([yn, self._yh])[:N_Y * n]
        self._uh = np.concatenate([un, self._uh])[:self.n_in * (n - 1)]

    def _back(self, x1, x2, w):
        return (((self._w3 * (1.0 - x2 * x2)) @ self._w2) * (1.0 - x1 * x1)) @ w

    def predict(self, u_prev, context=None):
        un = self._norm(u_prev, context)
        x1, x2, yn = self._forward(un)
        jn = self._back(x1, x2, self._w1u0[:, :N_U])
        return self.y_std * yn + self.y_mean, (self.y_std[:, None] * jn) * self._inv[None, :N_U]

    def state_jacobian(self, u, context=None):
        """Companion matrix of the output recursion, ``d[y_k..y_{k-n+1}] / d[y_{k-1}..y_{k-n}]``.

        The input history is exogenous (a pure shift with eigenvalues 0), so the spectral radius
        of the full NARX state map equals that of this ``2n x 2n`` matrix.
        """
        un = self._norm(u, context)
        x1, x2, _ = self._forward(un)
        m = N_Y * self.size
        a = np.zeros((m, m))
        a[:N_Y] = self._back(x1, x2, self._w1y)
        a[N_Y:, :m - N_Y] = np.eye(m - N_Y)
        return a

    @property
    def state(self):
        return np.concatenate([self._yh, self._uh])

    def set_state(self, x):
        n = self.size
        x = np.asarray(x, dtype=float).reshape(-1)
        m = N_Y * n + self.n_in * (n - 1)
        if x.shape != (m,):
            raise ValueError(f'state must have {m} entries, got {x.shape}')
        self._yh = x[:N_Y * n].copy()
        self._uh = x[N_Y * n:].copy()


def random_inputs(model: ProcessModel, n_steps: int, seed: int = 0) -> np.ndarray:
    """Smooth random input sequence ``[n_steps, n_in]`` around the model's training range.

    A random walk of about one standard deviation per 10 steps around ``u_mean`` clipped to
    ``u_mean +- 2 u_std`` (kept positive when the mean is), for tests and benchmarks.
    """
    norm = model.normalisation()
    m = np.array(norm['u_mean'])
    s = np.array(norm['u_std'])
    rng = np.random.default_rng(seed)
    z = np.clip(np.cumsum(rng.normal(0.0, 0.3, size=(n_steps, len(m))), axis=0), -2.0, 2.0)
    u = m + s * z
    return np.where(m > 0, np.maximum(u, 0.05 * m), u)


@torch.no_grad()
def agreement(model: ProcessModel, n_steps: int = 200, seed: int = 0) -> float:
    """Max abs difference (m) between :class:`OnlinePredictor` and the torch model, both float64.

    The torch model is run in float64 on a copy (free-run over a random input sequence); the
    predictor is built from the same weights and evaluated with ``predict``/``advance``.
    """
    ref = copy.deepcopy(model).double().cpu().eval()
    u = random_inputs(model, n_steps, seed)
    y_torch = ref(torch.as_tensor(u, dtype=torch.float64)).numpy()
    pred = OnlinePredictor.from_model(ref)
    y_np = pred.simulate(u)
    # also check the single-step torch path agrees with the sequence path
    state = ref.initial_state(1)
    y_step = np.empty_like(y_np)
    for k in range(n_steps):
        yk, state = ref.step(torch.as_tensor(u[k:k + 1], dtype=torch.float64), state)
        y_step[k] = yk[0].numpy()
    return float(max(np.max(np.abs(y_torch - y_np)), np.max(np.abs(y_step - y_np))))


@torch.no_grad()
def time_per_step(model: ProcessModel, n_steps: int = 2000, seed: int = 0) -> dict:
    """Measure the mean per-step time (s) of ``OnlinePredictor.step`` vs a torch single step.

    Returns ``{'numpy_step_s', 'torch_step_s', 'speedup'}``; the torch figure is ``model.step``
    (float32, one sample, no grad) and includes no Jacobian, so the comparison favours torch.
    """
    u = random_inputs(model, n_steps, seed)
    uc, ctx = u[:, :N_U], (u[:, N_U:] if u.shape[1] > N_U else [None] * n_steps)
    pred = OnlinePredictor.from_model(model)
    pred.reset()
    for k in range(min(50, n_steps)):
        pred.step(uc[k], ctx[k])
    pred.reset()
    t0 = time.perf_counter()
    for k in range(n_steps):
        pred.step(uc[k], ctx[k])
    t_np = (time.perf_counter() - t0) / n_steps
    ut = torch.as_tensor(u, dtype=model.u_mean.dtype, device=model.u_mean.device)
    state = model.initial_state(1)
    for k in range(min(50, n_steps)):
        _, state = model.step(ut[k:k + 1], state)
    state = model.initial_state(1)
    t0 = time.perf_counter()
    for k in range(n_steps):
        _, state = model.step(ut[k:k + 1], state)
    t_torch = (time.perf_counter() - t0) / n_steps
    return {'numpy_step_s': t_np, 'torch_step_s': t_torch, 'speedup': t_torch / t_np}

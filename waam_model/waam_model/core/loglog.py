"""Static log-log (power-law) baseline model (paper Sec. II.D, eq. loglog).

    ln dh = a0 ln v_T + a1 ln v_W + a2
    ln w  = b0 ln v_T + b1 ln v_W + b2

Inputs ``[v_T, v_W]`` in m/s, outputs ``[dh, w]`` in m. The exponents ``a0, a1, b0, b1`` are
unit-free, but the intercepts ``a2, b2`` depend on the units (SI here, recorded as
``units: 'SI'`` in the file; a fit in mm and mm/s would give different intercepts).
"""

import json
import os
from pathlib import Path
from typing import Optional, Union

import numpy as np

FORMAT = 'waam_loglog'
FORMAT_VERSION = 1


class LogLogModel:
    """Power-law map from ``u = [v_T, v_W]`` (m/s) to ``y = [dh, w]`` (m).

    Attributes:
        alpha: ``(a0, a1, a2)`` of the height law.
        beta: ``(b0, b1, b2)`` of the width law.
        rms_log: RMS residual of the last fit in log space, per output (dimensionless).
        n_fit: samples used by the last fit, per output.
    """

    def __init__(self, alpha=None, beta=None):
        self.alpha = np.zeros(3) if alpha is None else np.asarray(alpha, dtype=float).copy()
        self.beta = np.zeros(3) if beta is None else np.asarray(beta, dtype=float).copy()
        if self.alpha.shape != (3,) or self.beta.shape != (3,):
            raise ValueError('alpha and beta must have 3 coefficients each')
        self.rms_log = np.full(2, np.nan)
        self.n_fit = np.zeros(2, dtype=int)
        self.identified = [True, True]

    # ----------------------------------------------------------------------- fit
    def fit(self, u, y) -> 'LogLogModel':
        """Least-squares fit in log space (``np.linalg.lstsq``) and return ``self``.

        Args:
            u: inputs ``[N, 2]`` in m/s.
            y: outputs ``[N, 2]`` in m; samples that are NaN, non-finite or <= 0 in the output
                being fitted (or in either input) are ignored, per output.

        An input that does not vary in the data (relative spread below
        ``dataset.CONSTANT_REL_STD``) is dropped from the regression: its exponent is 0 and
        ``identified`` says so. An output without usable samples is not fitted: its
        coefficients are NaN (it predicts NaN) and ``outputs`` leaves it out.

        Raises:
            ValueError: no output has 3 usable samples, or the inputs kept are collinear.
        """
        u = np.asarray(u, dtype=float).reshape(-1, 2)
        y = np.asarray(y, dtype=float).reshape(-1, 2)
        if len(u) != len(y):
            raise ValueError(f'u and y differ in length: {len(u)} vs {len(y)}')
        from .dataset import varies
        with np.errstate(invalid='ignore', divide='ignore'):
            u_ok = np.all(np.isfinite(u) & (u > 0.0), axis=1)
            keep = [varies(np.log(u[u_ok, i])) for i in range(2)]
            coefs = []
            for j, name in enumerate(('dh', 'w')):
                ok = u_ok & np.isfinite(y[:, j]) & (y[:, j] > 0.0)
                if ok.sum() < 3:
                    coefs.append(np.full(3, np.nan))
                    self.n_fit[j] = int(ok.sum())
                    continue
                cols = [np.log(u[ok, i]) for i in range(2) if keep[i]]
                x = np.column_stack(cols + [np.ones(int(ok.sum()))])
                t = np.log(y[ok, j])
                c, _, rank, _ = np.linalg.lstsq(x, t, rcond=None)
                if rank < x.shape[1]:
                    raise ValueError(f'log-log fit of {name}: ln v_T and ln v_W vary together '
                                     '(rank-deficient regression)')
                r = t - x @ c
                self.rms_log[j] = float(np.sqrt(np.mean(r * r)))
                self.n_fit[j] = int(ok.sum())
                full = np.zeros(3)
                full[[i for i in range(2) if keep[i]] + [2]] = c
                coefs.append(full)
        if not any(np.all(np.isfinite(c)) for c in coefs):
            raise ValueError('log-log fit: no output has 3 usable samples (dh, w > 0)')
        self.alpha, self.beta = coefs
        self.identified = keep
        return self

    @property
    def outputs(self) -> list:
        """The outputs the model predicts (fitted coefficients)."""
        return [n for n, c in (('dh', self.alpha), ('w', self.beta)) if np.all(np.isfinite(c))]

    # ------------------------------------------------------------------- evaluate
    def _exponents(self) -> np.ndarray:
        return np.array([[self.alpha[0], self.alpha[1]], [self.beta[0], self.beta[1]]])

    def predict(self, u) -> np.ndarray:
        """``u [..., 2]`` (m/s, > 0) -> ``y [..., 2]`` (m)."""
        u = np.asarray(u, dtype=float)
        lu = np.log(u)
        ly = lu @ self._exponents().T + np.array([self.alpha[2], self.beta[2]])
        return np.exp(ly)

    def jacobian(self, u) -> np.ndarray:
        """``dy/du`` at one input ``u [2]``: ``[2, 2]`` in m per (m/s) (rows dh, w)."""
        u = np.asarray(u, dtype=float).reshape(2)
        y = self.predict(u)
        return y[:, None] * self._exponents() / u[None, :]

    def invert(self, y_target) -> np.ndarray:
        """Input giving ``y_target [..., 2]`` (m, > 0): solve the 2x2 system in log space.

        Bounds are not applied; the caller clips the result to the admissible inputs.

        Raises:
            ValueError: non-positive target or singular exponent matrix.
        """
        y = np.asarray(y_target, dtype=float)
        if np.any(~np.isfinite(y)) or np.any(y <= 0.0):
            raise ValueError(f'log-log inversion needs positive finite targets, got {y}')
        e = self._exponents()
        if abs(np.linalg.det(e)) < 1e-12 * max(1.0, np.abs(e).max() ** 2):
            raise ValueError('log-log exponent matrix is singular; cannot invert')
        rhs = np.log(y) - np.array([self.alpha[2], self.beta[2]])
        lu = np.linalg.solve(e, rhs.reshape(-1, 2).T).T.reshape(rhs.shape)
        return np.exp(lu)

    # ------------------------------------------------------------------------ files
    def to_dict(self) -> dict:
        """JSON-able description (coefficients, units, fit statistics)."""
        return {'format': FORMAT, 'format_version': FORMAT_VERSION, 'units': 'SI',
                'alpha': [None if np.isnan(v) else float(v) for v in self.alpha],
                'beta': [None if np.isnan(v) else float(v) for v in self.beta],
                'identified': [bool(v) for v in self.identified],
                'rms_log': [None if np.isnan(v) else float(v) for v in self.rms_log],
                'n_fit': [int(v) for v in self.n_fit]}

    @classmethod
    def from_dict(cls, d: dict) -> 'LogLogModel':
        """Inverse of :meth:`to_dict`; refuses other units or formats with ``ValueError``."""
        if d.get('units') != 'SI':
            raise ValueError(f'log-log model units must be SI, got {d.get("units")!r}')
        if d.get('format', FORMAT) != FORMAT:
            raise ValueError(f'not a log-log model file (format {d.get("format")!r})')
        def coef(v):
            return [np.nan if x is None else x for x in v]
        m = cls(coef(d['alpha']), coef(d['beta']))
        if not any(np.all(np.isfinite(c)) for c in (m.alpha, m.beta)) or \
                np.any(np.isinf(m.alpha)) or np.any(np.isinf(m.beta)):
            raise ValueError('log-log coefficients must be finite (null: output not fitted)')
        if d.get('identified') is not None:
            m.identified = [bool(v) for v in d['identified']]
        if d.get('rms_log') is not None:
            m.rms_log = np.array([np.nan if v is None else v for v in d['rms_log']], dtype=float)
        if d.get('n_fit') is not None:
            m.n_fit = np.array(d['n_fit'], dtype=int)
        return m

    def save(self, path: Union[str, os.PathLike]) -> Path:
        """Write the model as JSON to ``path``; returns the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + '.tmp')
        tmp.write_text(json.dumps(self.to_dict(), indent=2))
        os.replace(tmp, path)
        return path

    @classmethod
    def load(cls, path: Union[str, os.PathLike]) -> 'LogLogModel':
        """Read a model written by :meth:`save` (``ValueError`` if invalid)."""
        try:
            d = json.loads(Path(path).read_text())
        except (OSError, ValueError) as exc:
            raise ValueError(f'cannot read log-log model {path}: {exc}') from exc
        if not isinstance(d, dict):
            raise ValueError(f'{path}: not a log-log model file')
        try:
            return cls.from_dict(d)
        except (KeyError, TypeError) as exc:
            raise ValueError(f'{path}: malformed log-log model: {exc}') from exc

    def __repr__(self) -> str:
        return f'LogLogModel(alpha={self.alpha.tolist()}, beta={self.beta.tolist()})'


def fit_sequences(seqs, model: Optional[LogLogModel] = None) -> LogLogModel:
    """Fit a :class:`LogLogModel` on all samples of a list of :class:`Sequence`."""
    seqs = list(seqs)
    if not seqs:
        raise ValueError('no sequences')
    u = np.concatenate([q.u for q in seqs])
    y = np.concatenate([q.y for q in seqs])
    return (model or LogLogModel()).fit(u, y)

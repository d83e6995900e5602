"""Layer time-series data: containers, group-wise splits, CSV and npz files, fingerprints.

One :class:`Sequence` is one deposited layer sampled at the 10 Hz control rate. Sample ``k``
holds the input applied during period ``k`` (``u_k = [v_T, v_W]``, m/s), the path position the
torch reached at the end of the period (``s_k``, m) and the geometry measured there
(``y_k = [dh, w]``, m), i.e. deposited under ``u_k``. ``y`` may contain NaN (missing measurement).

CSV time-series format (one row per sample, SI units, header required)::

    build,layer,direction,s,v_T,v_W,dh,w
    b01,0,1,0.0001,0.008,0.07,0.0016,0.0051
    b01,0,1,0.0009,0.008,0.07,,0.0050        <- dh missing

Rows are grouped into sequences by ``(build, layer)`` in order of first appearance, keeping row
order inside each sequence. ``direction`` is an integer (``+1`` for ``s`` increasing, ``-1`` for
the return pass by convention) and must be constant within a sequence. Blank lines and lines
starting with ``#`` are ignored.
"""

import csv
import dataclasses
import hashlib
import json
import math
import os
from pathlib import Path
from typing import Dict, Iterable, List, Optional, Tuple, Union

import numpy as np

CSV_COLUMNS = ('build', 'layer', 'direction', 's', 'v_T', 'v_W', 'dh', 'w')
DATASET_FORMAT_VERSION = 1

PathLike = Union[str, os.PathLike]


@dataclasses.dataclass
class Sequence:
    """One layer's synchronised time series (10 Hz samples).

    Attributes:
        build: build (experiment) identifier.
        layer: layer index within the build.
        direction: print direction (``+1`` / ``-1``).
        s: path position at the end of each period, ``[T]``, m.
        u: inputs ``[T, 2]`` = ``[v_T, v_W]``, m/s (must be finite).
        y: outputs ``[T, 2]`` = ``[dh, w]``, m (NaN = missing).
    """

    build: str
    layer: int
    direction: int
    s: np.ndarray
    u: np.ndarray
    y: np.ndarray

    def __post_init__(self):
        self.build = str(self.build)
        self.layer = int(self.layer)
        self.direction = int(self.direction)
        self.s = np.asarray(self.s, dtype=float).reshape(-1)
        self.u = np.asarray(self.u, dtype=float)
        self.y = np.asarray(self.y, dtype=float)
        t_len = self.s.shape[0]
        if self.u.shape != (t_len, 2) or self.y.shape != (t_len, 2):
            raise ValueError(f'sequence {self.key}: s [T], u [T, 2], y [T, 2] expected, got '
                             f'{self.s.shape}, {self.u.shape}, {self.y.shape}')
        if not np.all(np.isfinite(self.u)):
            raise ValueError(f'sequence {self.key}: u must be finite')

    @property
    def key(self) -> Tuple[str, int]:
        """``(build, layer)``, the identity of the sequence."""
        return (self.build, self.layer)

    def __len__(self) -> int:
        return int(self.s.shape[0])

    def equals(self, other: 'Sequence') -> bool:
        """Exact equality of metadata and arrays (NaN equal to NaN)."""
        return (self.key == other.key and self.direction == other.direction
                and np.array_equal(self.s, other.s, equal_nan=True)
                and np.array_equal(self.u, other.u, equal_nan=True)
                and np.array_equal(self.y, other.y, equal_nan=True))


# ---------------------------------------------------------------------- normalisation
def compute_normalisation(seqs: Iterable[Sequence], min_std: float = 1e-9) -> Dict[str, list]:
    """Per-channel mean and std of ``u`` (m/s) and ``y`` (m, NaN ignored) over all samples.

    ``min_std`` floors each std (SI units) so that constant channels do not divide by zero.
    """
    seqs = list(seqs)
    if not seqs:
        raise ValueError('no sequences')
    u = np.concatenate([q.u for q in seqs])
    y = np.concatenate([q.y for q in seqs])
    if np.any(np.sum(np.isfinite(y), axis=0) == 0):
        raise ValueError('an output channel has no finite samples')
    return {'u_mean': np.mean(u, axis=0).tolist(),
            'u_std': np.maximum(np.std(u, axis=0), min_std).tolist(),
            'y_mean': np.nanmean(y, axis=0).tolist(),
            'y_std': np.maximum(np.nanstd(y, axis=0), min_std).tolist()}


# ------------------------------------------------------------------------ fingerprint
def fingerprint(seqs: Iterable[Sequence]) -> str:
    """SHA-256 hex digest of the data (keys, directions and float64 arrays, in list order).

    NaNs are canonicalised so that the digest only depends on the values.
    """
    h = hashlib.sha256()
    h.update(b'waam_model.dataset.v1')
    for q in seqs:
        b = q.build.encode('utf-8')
        h.update(np.array([len(b)], dtype='<i8').tobytes())
        h.update(b)
        h.update(np.array([q.layer, q.direction, len(q)], dtype='<i8').tobytes())
        for arr in (q.s, q.u, q.y):
            a = np.where(np.isnan(arr), np.nan, arr).astype('<f8')
            h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


# ----------------------------------------------------------------------------- splits
def _group_of(q: Sequence, by: str):
    if by == 'build':
        return q.build
    if by == 'layer':
        return q.key
    raise ValueError(f"by must be 'build' or 'layer', got {by!r}")


def split_keys(seqs: Iterable[Sequence], val_frac: float = 0.2, seed: int = 0,
               by: str = 'build') -> dict:
    """Split into train/validation *groups* (whole builds or whole layers, never samples).

    Returns a JSON-able dict ``{'by', 'seed', 'val_frac', 'train': [[build, layer], ...],
    'val': [...]}``. The number of validation groups is ``round(val_frac * n_groups)``, at least
    1 when ``val_frac > 0`` and at most ``n_groups - 1``; the choice is a seeded permutation of the
    sorted group ids, so it does not depend on the list order.
    """
    seqs = list(seqs)
    if not 0.0 <= val_frac < 1.0:
        raise ValueError(f'val_frac must be in [0, 1), got {val_frac}')
    groups = sorted({_group_of(q, by) for q in seqs}, key=repr)
    n_val = int(round(val_frac * len(groups)))
    if val_frac > 0.0:
        if len(groups) < 2:
            raise ValueError(f'cannot split {len(groups)} {by} group(s) into train and val')
        n_val = min(max(n_val, 1), len(groups) - 1)
    perm = np.random.default_rng(seed).permutation(len(groups))
    val_groups = {groups[i] for i in perm[:n_val]}
    train, val = [], []
    for q in seqs:
        (val if _group_of(q, by) in val_groups else train).append([q.build, q.layer])
    return {'by': by, 'seed': int(seed), 'val_frac': float(val_frac), 'train': train, 'val': val}


def select(seqs: Iterable[Sequence], keys: Iterable) -> List[Sequence]:
    """Sequences of ``seqs`` whose ``(build, layer)`` is in ``keys`` (list order of ``seqs``)."""
    wanted = {(str(b), int(k)) for b, k in keys}
    return [q for q in seqs if q.key in wanted]


def split_by_group(seqs: Iterable[Sequence], val_frac: float = 0.2, seed: int = 0,
                   by: str = 'build') -> Tuple[List[Sequence], List[Sequence]]:
    """Return ``(train, val)`` lists split by whole builds (``by='build'``) or layers.

    See :func:`split_keys` for the rule; no group ever appears in both lists.
    """
    seqs = list(seqs)
    sp = split_keys(seqs, val_frac=val_frac, seed=seed, by=by)
    return select(seqs, sp['train']), select(seqs, sp['val'])


@dataclasses.dataclass
class Dataset:
    """A list of :class:`Sequence` plus the train/validation ``split`` stored with it."""

    sequences: List[Sequence]
    split: dict = dataclasses.field(default_factory=dict)

    def make_split(self, val_frac: float = 0.2, seed: int = 0, by: str = 'build') -> dict:
        """Compute, store and return a group-wise split (see :func:`split_keys`)."""
        self.split = split_keys(self.sequences, val_frac=val_frac, seed=seed, by=by)
        return self.split

    def train_sequences(self) -> List[Sequence]:
        """Training part of the stored split (all sequences if there is no split)."""
        if not self.split:
            return list(self.sequences)
        return select(self.sequences, self.split.get('train', []))

    def val_sequences(self) -> List[Sequence]:
        """Validation part of the stored split (empty if there is no split)."""
        return select(self.sequences, self.split.get('val', []))

    def fingerprint(self) -> str:
        """:func:`fingerprint` of the sequences."""
        return fingerprint(self.sequences)

    def save(self, path: PathLike) -> Path:
        """:func:`save_dataset` to ``path``."""
        return save_dataset(path, self)

    def __len__(self) -> int:
        return len(self.sequences)


# --------------------------------------------------------------------------- npz files
def _stem(path: PathLike) -> Path:
    p = Path(path)
    return p.with_suffix('') if p.suffix in ('.npz', '.json') else p


def save_dataset(path: PathLike, data: Union[Dataset, List[Sequence]]) -> Path:
    """Write ``<stem>.npz`` (arrays, no pickles) and ``<stem>.json`` (split, fingerprint).

    ``path`` may be the stem or either file name. Returns the ``.npz`` path.
    """
    if not isinstance(data, Dataset):
        data = Dataset(list(data))
    stem = _stem(path)
    stem.parent.mkdir(parents=True, exist_ok=True)
    seqs = data.sequences
    arrays = {
        'build': np.array([q.build for q in seqs], dtype=str),
        'layer': np.array([q.layer for q in seqs], dtype=np.int64),
        'direction': np.array([q.direction for q in seqs], dtype=np.int64),
        'length': np.array([len(q) for q in seqs], dtype=np.int64),
        's': np.concatenate([q.s for q in seqs]) if seqs else np.zeros(0),
        'u': np.concatenate([q.u for q in seqs]) if seqs else np.zeros((0, 2)),
        'y': np.concatenate([q.y for q in seqs]) if seqs else np.zeros((0, 2)),
    }
    npz = stem.with_suffix('.npz')
    tmp = stem.with_name(stem.name + '.tmp.npz')
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, npz)
    meta = {'format_version': DATASET_FORMAT_VERSION, 'n_sequences': len(seqs),
            'fingerprint': fingerprint(seqs), 'split': data.split}
    tmpj = stem.with_name(stem.name + '.tmp.json')
    tmpj.write_text(json.dumps(meta, indent=2, sort_keys=True))
    os.replace(tmpj, stem.with_suffix('.json'))
    return npz


def load_dataset(path: PathLike) -> Dataset:
    """Read a dataset written by :func:`save_dataset`; the fingerprint is verified.

    Raises:
        ValueError: missing/unreadable files, unsupported version or fingerprint mismatch.
    """
    stem = _stem(path)
    npz, js = stem.with_suffix('.npz'), stem.with_suffix('.json')
    try:
        meta = json.loads(js.read_text())
        with np.load(npz, allow_pickle=False) as z:
            arr = {k: z[k] for k in ('build', 'layer', 'direction', 'length', 's', 'u', 'y')}
    except (OSError, ValueError, KeyError) as exc:
        raise ValueError(f'cannot read dataset {stem}: {exc}') from exc
    if meta.get('format_version') != DATASET_FORMAT_VERSION:
        raise ValueError(f'{js}: unsupported format_version {meta.get("format_version")!r}')
    seqs = []
    start = 0
    for i, n in enumerate(arr['length'].tolist()):
        sl = slice(start, start + n)
        seqs.append(Sequence(str(arr['build'][i]), int(arr['layer'][i]),
                             int(arr['direction'][i]), arr['s'][sl], arr['u'][sl], arr['y'][sl]))
        start += n
    if fingerprint(seqs) != meta.get('fingerprint'):
        raise ValueError(f'{npz}: data does not match the fingerprint in {js.name}')
    return Dataset(seqs, meta.get('split') or {})


# --------------------------------------------------------------------------- CSV files
def _float(cell: str, name: str, where: str, allow_missing: bool) -> float:
    cell = cell.strip()
    if cell == '' or cell.lower() == 'nan':
        if allow_missing:
            return math.nan
        raise ValueError(f'{where}: {name} is missing')
    try:
        val = float(cell)
    except ValueError:
        raise ValueError(f'{where}: {name}={cell!r} is not a number') from None
    if not math.isfinite(val):
        raise ValueError(f'{where}: {name}={cell!r} is not finite')
    return val


def _int(cell: str, name: str, where: str) -> int:
    try:
        return int(cell.strip())
    except ValueError:
        raise ValueError(f'{where}: {name}={cell!r} is not an integer') from None


def read_csv(path: PathLike) -> List[Sequence]:
    """Read the CSV time-series format (see the module docstring) into sequences.

    Raises:
        ValueError: with ``<path>:<line>:`` for a bad header, wrong column count, unparsable or
            non-finite number, missing ``s``/``v_T``/``v_W``, or a direction change within a
            sequence.
    """
    path = Path(path)
    groups: Dict[Tuple[str, int], dict] = {}
    header = None
    with open(path, newline='') as fh:
        reader = csv.reader(fh)
        for row in reader:
            line = reader.line_num
            where = f'{path}:{line}'
            if not row or all(c.strip() == '' for c in row) or row[0].lstrip().startswith('#'):
                continue
            if header is None:
                names = [c.strip() for c in row]
                if sorted(names) != sorted(CSV_COLUMNS) or len(set(names)) != len(names):
                    raise ValueError(f'{where}: header must have the columns '
                                     f'{",".join(CSV_COLUMNS)}, got {",".join(names)}')
                header = {n: i for i, n in enumerate(names)}
                continue
            if len(row) != len(header):
                raise ValueError(f'{where}: expected {len(header)} columns, got {len(row)}')
            cell = {n: row[i] for n, i in header.items()}
            build = cell['build'].strip()
            if not build:
                raise ValueError(f'{where}: build is empty')
            layer = _int(cell['layer'], 'layer', where)
            direction = _int(cell['direction'], 'direction', where)
            vals = [_float(cell[n], n, where, n in ('dh', 'w'))
                    for n in ('s', 'v_T', 'v_W', 'dh', 'w')]
            g = groups.setdefault((build, layer), {'direction': direction, 'rows': []})
            if g['direction'] != direction:
                raise ValueError(f'{where}: direction {direction} differs from {g["direction"]} '
                                 f'earlier in build {build!r} layer {layer}')
            g['rows'].append(vals)
    if header is None:
        raise ValueError(f'{path}:1: empty file, header expected')
    seqs = []
    for (build, layer), g in groups.items():
        a = np.array(g['rows'], dtype=float).reshape(-1, 5)
        seqs.append(Sequence(build, layer, g['direction'], a[:, 0], a[:, 1:3], a[:, 3:5]))
    return seqs


def _fmt(x: float) -> str:
    return '' if math.isnan(x) else repr(float(x))


def write_csv(path: PathLike, seqs: Iterable[Sequence]) -> Path:
    """Write sequences in the CSV time-series format (exact float round trip, NaN -> empty)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, 'w', newline='') as fh:
        wr = csv.writer(fh, lineterminator='\n')
        wr.writerow(CSV_COLUMNS)
        for q in seqs:
            for k in range(len(q)):
                wr.writerow([q.build, q.layer, q.direction, _fmt(q.s[k]), _fmt(q.u[k, 0]),
                             _fmt(q.u[k, 1]), _fmt(q.y[k, 0]), _fmt(q.y[k, 1])])
    return path


# ------------------------------------------------------------------- synthetic data
def synthetic_plant(u: np.ndarray, a: float = 0.8, gain: float = 1.0,
                    start_bump: float = 0.3) -> np.ndarray:
    """Toy first-order nonlinear deposition plant for tests and examples (not physics).

    Steady state from a power law, ``dh_ss = 1.5e-3 (v_T / 8e-3)^-0.6 (v_W / 7e-2)^0.5`` m and
    ``w_ss = 5e-3 (v_T / 8e-3)^-0.3 (v_W / 7e-2)^0.4`` m, scaled by ``gain``; the output follows it
    with the lag ``y_k = a y_{k-1} + (1 - a) y_ss(u_k)`` starting from
    ``(1 + start_bump) y_ss(u_0)`` (arc-on over-deposit). ``u [T, 2]`` in m/s -> ``y [T, 2]`` in m.
    """
    u = np.asarray(u, dtype=float)
    vt = u[:, 0] / 8e-3
    vw = u[:, 1] / 7e-2
    yss = gain * np.stack([1.5e-3 * vt ** -0.6 * vw ** 0.5, 5e-3 * vt ** -0.3 * vw ** 0.4], 1)
    y = np.empty_like(yss)
    prev = (1.0 + start_bump) * yss[0]
    for k in range(len(u)):
        prev = a * prev + (1.0 - a) * yss[k]
        y[k] = prev
    return y


def make_synthetic(n_seq: int = 20, n_steps: int = 60, seed: int = 0, n_builds: int = 5,
                   a: float = 0.8, gain: float = 1.0, noise: float = 0.0,
                   nan_frac: float = 0.0, dt: float = 0.1) -> List[Sequence]:
    """Generate ``n_seq`` layers of :func:`synthetic_plant` data (SI units, 10 Hz).

    Inputs are piecewise constant with random levels in ``v_T`` 4-12 mm/s and ``v_W`` 40-100 mm/s
    (changes every 5-20 samples); ``noise`` is a relative Gaussian output noise, ``nan_frac`` the
    fraction of output entries replaced by NaN. Layers are spread over ``n_builds`` builds.
    """
    rng = np.random.default_rng(seed)
    seqs = []
    for i in range(n_seq):
        u = np.empty((n_steps, 2))
        k = 0
        while k < n_steps:
            m = int(rng.integers(5, 21))
            u[k:k + m] = [rng.uniform(4e-3, 12e-3), rng.uniform(0.04, 0.10)]
            k += m
        y = synthetic_plant(u, a=a, gain=gain)
        if noise > 0.0:
            y = y * (1.0 + noise * rng.normal(size=y.shape))
        if nan_frac > 0.0:
            y[rng.random(y.shape) < nan_frac] = np.nan
        build = f'syn{i % n_builds:02d}'
        layer = i // n_builds
        direction = 1 if layer % 2 == 0 else -1
        s = np.cumsum(u[:, 0] * dt)
        seqs.append(Sequence(build, layer, direction, s, u, y))
    return seqs


def pad_batch(seqs: List[Sequence]) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pad sequences into ``u [N, Tmax, 2]``, ``y [N, Tmax, 2]`` (NaN padded) and lengths ``[N]``.

    Padded input samples repeat the last input (harmless: all models are causal and padded
    outputs are NaN, hence masked).
    """
    if not seqs:
        raise ValueError('no sequences')
    lengths = np.array([len(q) for q in seqs], dtype=np.int64)
    t_max = int(lengths.max())
    if t_max == 0:
        raise ValueError('all sequences are empty')
    u = np.zeros((len(seqs), t_max, 2))
    y = np.full((len(seqs), t_max, 2), np.nan)
    for i, q in enumerate(seqs):
        n = len(q)
        if n == 0:
            continue
        u[i, :n] = q.u
        u[i, n:] = q.u[-1]
        y[i, :n] = q.y
    return u, y, lengths


def optional_list(x: Optional[Iterable[Sequence]]) -> List[Sequence]:
    """``list(x)`` or ``[]`` for ``None``."""
    return [] if x is None else list(x)

"""Layer time-series data: containers, group-wise splits, CSV and npz files, fingerprints.

One :class:`Sequence` is one deposited layer sampled at the 10 Hz control rate. Sample ``k``
holds the input applied during period ``k`` (``u_k = [v_T, v_W]``, m/s), the path position the
torch reached at the end of the period (``s_k``, m) and the geometry measured there
(``y_k = [dh, w]``, m), i.e. deposited under ``u_k``. ``y`` may contain NaN (missing measurement).

Besides ``u`` and ``y`` a sequence may carry per-sample *context* (``Sequence.context``, name ->
``[T]`` array, NaN = missing; see :mod:`waam_model.core.context`), which context-aware models
take as further inputs.

CSV time-series format (one row per sample, SI units, header required)::

    build,layer,direction,s,v_T,v_W,dh,w
    b01,0,1,0.0001,0.008,0.07,0.0016,0.0051
    b01,0,1,0.0009,0.008,0.07,,0.0050        <- dh missing

Optional further columns: ``temperature`` (degC, the temperature proxy) and ``prev_dh`` (m,
the previous layer's dh at s; derived from the previous layer when absent). An empty ``dh``
or ``w`` is a missing measurement; a column that is empty on every row is an output the
data do not have. Rows are grouped into sequences by ``(build, layer)`` in order of first
appearance, keeping row order inside each sequence (time order: ``s`` must not run against
``direction``). ``direction`` is ``+1`` (``s`` increasing) or ``-1`` and constant within a
sequence. Speeds must be positive and at most 1 m/s, ``dh`` within +-20 mm and ``w`` within
(0, 50] mm. Blank lines and lines starting with ``#`` are ignored; a UTF-8 byte-order mark
is accepted. A file larger than ``CSV_MAX_BYTES`` (256 MiB), a line longer than
``CSV_MAX_LINE`` (64 KiB) or a NUL byte is refused before the rest is read.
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

from .context import input_matrix, MEASURED_CONTEXT, PAPER_INPUTS

CSV_COLUMNS = ('build', 'layer', 'direction', 's', 'v_T', 'v_W', 'dh', 'w')
CSV_OPTIONAL = MEASURED_CONTEXT
DATASET_FORMAT_VERSION = 2
#: Plausible ranges of the data, SI units (a row outside them is refused, named).
SPEED_MIN = 1e-4         # m/s, v_T and v_W (0.1 mm/s: slower is no deposition process)
SPEED_MAX = 1.0          # m/s, v_T and v_W
LAYER_MAX = 100000       # the largest layer index
TEMPERATURE_RANGE = (-50.0, 3000.0)   # degC, the temperature column
DH_LIMIT = 0.02          # m, |dh|
WIDTH_MAX = 0.05         # m, w
#: bytes, largest CSV file :func:`read_csv` accepts (checked before anything is read)
CSV_MAX_BYTES = 256 * 2**20
#: characters, longest CSV line :func:`read_csv` accepts (lines are read in bounded chunks)
CSV_MAX_LINE = 64 * 2**10
#: A channel whose spread is below this fraction of its magnitude does not vary.
CONSTANT_REL_STD = 1e-3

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
        context: further per-sample values by name, ``[T]`` each (NaN = missing).
    """

    build: str
    layer: int
    direction: int
    s: np.ndarray
    u: np.ndarray
    y: np.ndarray
    context: Dict[str, np.ndarray] = dataclasses.field(default_factory=dict)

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
        ctx = {}
        for name, col in dict(self.context or {}).items():
            col = np.asarray(col, dtype=float).reshape(-1)
            if col.shape != (t_len,):
                raise ValueError(f'sequence {self.key}: context {name!r} has {col.shape[0]} '
                                 f'samples, expected {t_len}')
            ctx[str(name)] = col
        self.context = ctx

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
                and np.array_equal(self.y, other.y, equal_nan=True)
                and sorted(self.context) == sorted(other.context)
                and all(np.array_equal(v, other.context[k], equal_nan=True)
                        for k, v in self.context.items()))


# ---------------------------------------------------------------------- normalisation
def varies(values: np.ndarray) -> bool:
    """True when the finite values spread by more than CONSTANT_REL_STD of their size."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size < 2:
        return False
    return float(np.std(v)) > CONSTANT_REL_STD * max(float(np.mean(np.abs(v))), 1e-12)


def compute_normalisation(seqs: Iterable[Sequence], inputs=PAPER_INPUTS) -> Dict[str, list]:
    """Per-channel mean and std of the model inputs and of ``y`` over all samples (NaN ignored).

    Returns ``u_mean``, ``u_std`` (one entry per name in ``inputs``, SI units), ``u_active``
    (1 for an input that varies in the data, 0 for one that does not: the model gets no
    sensitivity to it), ``y_mean``, ``y_std`` (m) and ``y_active`` (0 for an output without
    any measurement, which the model does not predict).  Inactive channels get mean 0 (inputs:
    their constant value) and std 1.
    """
    seqs = list(seqs)
    if not seqs:
        raise ValueError('no sequences')
    inputs = tuple(inputs)
    z = np.concatenate([input_matrix(q, inputs) for q in seqs])
    y = np.concatenate([q.y for q in seqs])
    out = {'u_mean': [], 'u_std': [], 'u_active': [], 'y_mean': [], 'y_std': [], 'y_active': []}
    for j in range(z.shape[1]):
        col = z[:, j]
        fin = col[np.isfinite(col)]
        act = varies(fin)
        out['u_mean'].append(float(np.mean(fin)) if fin.size else 0.0)
        out['u_std'].append(float(np.std(fin)) if act else 1.0)
        out['u_active'].append(1.0 if act else 0.0)
    for j in range(2):
        fin = y[:, j][np.isfinite(y[:, j])]
        act = fin.size > 0
        out['y_mean'].append(float(np.mean(fin)) if act else 0.0)
        out['y_std'].append(float(max(np.std(fin), 1e-9)) if act else 1.0)
        out['y_active'].append(1.0 if act else 0.0)
    return out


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
        arrays = [q.s, q.u, q.y]
        for name in sorted(q.context):
            if not np.any(np.isfinite(q.context[name])):
                continue  # an all-missing column is the same as none
            n = name.encode('utf-8')
            h.update(np.array([len(n)], dtype='<i8').tobytes())
            h.update(n)
            arrays.append(q.context[name])
        for arr in arrays:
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
    for name in sorted({n for q in seqs for n in q.context}):
        arrays['ctx_' + name] = np.concatenate(
            [q.context.get(name, np.full(len(q), np.nan)) for q in seqs])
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
            ctx = {k[4:]: z[k] for k in z.files if k.startswith('ctx_')}
    except (OSError, ValueError, KeyError) as exc:
        raise ValueError(f'cannot read dataset {stem}: {exc}') from exc
    if meta.get('format_version') not in (1, DATASET_FORMAT_VERSION):
        raise ValueError(f'{js}: unsupported format_version {meta.get("format_version")!r}')
    seqs = []
    start = 0
    for i, n in enumerate(arr['length'].tolist()):
        sl = slice(start, start + n)
        seqs.append(Sequence(str(arr['build'][i]), int(arr['layer'][i]),
                             int(arr['direction'][i]), arr['s'][sl], arr['u'][sl], arr['y'][sl],
                             {k: v[sl] for k, v in ctx.items()
                              if np.any(np.isfinite(v[sl]))}))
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


def _int(cell: str, name: str, where: str, low: int = -LAYER_MAX, high: int = LAYER_MAX) -> int:
    text = cell.strip()
    try:
        value = int(text) if len(text) <= 12 else None
    except ValueError:
        value = None
    if value is None:
        raise ValueError(f'{where}: {name}={cell!r} is not an integer') from None
    if not low <= value <= high:
        raise ValueError(f'{where}: {name}={value} is outside [{low}, {high}]')
    return value


def _check_optional(where: str, name: str, v: float) -> None:
    if math.isnan(v):
        return
    if name == 'temperature' and not TEMPERATURE_RANGE[0] <= v <= TEMPERATURE_RANGE[1]:
        raise ValueError(f'{where}: temperature={v!r} degC is outside '
                         f'[{TEMPERATURE_RANGE[0]:g}, {TEMPERATURE_RANGE[1]:g}] degC')
    if name == 'prev_dh' and abs(v) > DH_LIMIT:
        raise ValueError(f'{where}: prev_dh={v!r} m is outside +-{DH_LIMIT} m (heights in m)')


def _check_row(where: str, vals: list) -> None:
    s_, vt, vw, dh, w = vals
    for name, v in (('v_T', vt), ('v_W', vw)):
        if not SPEED_MIN <= v <= SPEED_MAX:
            raise ValueError(f'{where}: {name}={v!r} m/s is outside [{SPEED_MIN}, {SPEED_MAX}] '
                             f'm/s (speeds in m/s, SI units)')
    if not math.isnan(dh) and abs(dh) > DH_LIMIT:
        raise ValueError(f'{where}: dh={dh!r} m is outside +-{DH_LIMIT} m (heights in m)')
    if not math.isnan(w) and not 0.0 < w <= WIDTH_MAX:
        raise ValueError(f'{where}: w={w!r} m is outside (0, {WIDTH_MAX}] m (widths in m)')


def check_physical(q: Sequence) -> Optional[str]:
    """Why a sequence's values are physically impossible (a sentence), or None.

    The ranges of the CSV format: speeds in [SPEED_MIN, SPEED_MAX] m/s, |dh| <= DH_LIMIT,
    w in (0, WIDTH_MAX] m (NaN: missing), s finite, the layer index in [0, LAYER_MAX].
    """
    if not 0 <= int(q.layer) <= LAYER_MAX:
        return f'layer {q.layer} is outside [0, {LAYER_MAX}]'
    if not np.all(np.isfinite(q.s)):
        return f'layer {q.layer}: s is not finite'
    for j, name in enumerate(('v_T', 'v_W')):
        bad = ~((q.u[:, j] >= SPEED_MIN) & (q.u[:, j] <= SPEED_MAX))
        if np.any(bad):
            return (f'layer {q.layer}: {name}={q.u[bad, j][0]!r} m/s is outside '
                    f'[{SPEED_MIN}, {SPEED_MAX}] m/s')
    dh, w = q.y[:, 0], q.y[:, 1]
    bad = np.isfinite(dh) & (np.abs(dh) > DH_LIMIT) | np.isinf(dh)
    if np.any(bad):
        return f'layer {q.layer}: dh={dh[bad][0]!r} m is outside +-{DH_LIMIT} m'
    bad = np.isfinite(w) & ~((w > 0.0) & (w <= WIDTH_MAX)) | np.isinf(w)
    if np.any(bad):
        return f'layer {q.layer}: w={w[bad][0]!r} m is outside (0, {WIDTH_MAX}] m'
    return None


def _csv_lines(fh, path: Path):
    """Yield the lines of the text file ``fh`` one by one, reading at most ``CSV_MAX_LINE`` + 2
    characters at a time; a longer line, a NUL byte, text that is not UTF-8, or more than
    ``CSV_MAX_BYTES`` in all (a file that grows, or no regular file) raise ValueError naming
    the line."""
    total, number = 0, 0
    while True:
        try:
            line = fh.readline(CSV_MAX_LINE + 2)   # room for the line end, \r\n
        except UnicodeDecodeError as exc:
            raise ValueError(f'{path}:{number + 1}: not UTF-8 text ({exc.reason})') from None
        if not line:
            return
        number += 1
        text = line.rstrip('\r\n')
        if '\0' in text:
            raise ValueError(f'{path}:{number}: NUL byte at column {text.index(chr(0)) + 1}: '
                             f'not a CSV text file')
        if len(text) > CSV_MAX_LINE:
            raise ValueError(f'{path}:{number}: line longer than {CSV_MAX_LINE} characters '
                             f'(the most a CSV line may have)')
        total += len(line.encode('utf-8'))
        if total > CSV_MAX_BYTES:
            raise ValueError(f'{path}:{number}: more than {CSV_MAX_BYTES} bytes (the largest '
                             f'CSV file read)')
        yield line


def read_csv(path: PathLike) -> List[Sequence]:
    """Read the CSV time-series format (see the module docstring) into sequences.

    The file is read line by line: one larger than ``CSV_MAX_BYTES`` (256 MiB) is refused
    before reading, a line longer than ``CSV_MAX_LINE`` (64 KiB) or holding a NUL byte as soon
    as it is met, so a hostile file (a few KB, then gigabytes of NUL bytes) costs neither
    memory nor time.

    Raises:
        ValueError: with ``<path>:<line>:`` for a bad header, wrong column count, unparsable or
            non-finite number, missing ``s``/``v_T``/``v_W``, a value outside the plausible
            ranges, ``s`` running against ``direction``, a direction change within a
            sequence, a NUL byte, text that is not UTF-8, a line longer than
            ``CSV_MAX_LINE`` or malformed quoting; with ``<path>:`` for a file larger than
            ``CSV_MAX_BYTES``.
    """
    path = Path(path)
    groups: Dict[Tuple[str, int], dict] = {}
    header = None
    optional: List[str] = []
    with open(path, newline='', encoding='utf-8-sig') as fh:
        size = os.fstat(fh.fileno()).st_size
        if size > CSV_MAX_BYTES:
            raise ValueError(f'{path}: {size} bytes, larger than {CSV_MAX_BYTES} bytes (the '
                             f'largest CSV file read); split it into several files')
        reader = csv.reader(_csv_lines(fh, path))
        while True:
            try:
                row = next(reader)
            except StopIteration:
                break
            except csv.Error as exc:
                raise ValueError(f'{path}:{reader.line_num}: {exc}') from None
            line = reader.line_num
            where = f'{path}:{line}'
            if not row or all(c.strip() == '' for c in row) or row[0].lstrip().startswith('#'):
                continue
            if header is None:
                names = [c.strip() for c in row]
                missing = [n for n in CSV_COLUMNS if n not in names]
                unknown = [n for n in names if n not in CSV_COLUMNS + CSV_OPTIONAL]
                if missing or unknown or len(set(names)) != len(names):
                    raise ValueError(
                        f'{where}: header must have the columns {",".join(CSV_COLUMNS)} '
                        f'(optional: {",".join(CSV_OPTIONAL)}), got {",".join(names)}'
                        + (f'; missing {",".join(missing)}' if missing else '')
                        + (f'; unknown {",".join(unknown)}' if unknown else ''))
                header = {n: i for i, n in enumerate(names)}
                optional = [n for n in CSV_OPTIONAL if n in header]
                continue
            if len(row) != len(header):
                raise ValueError(f'{where}: expected {len(header)} columns, got {len(row)}')
            cell = {n: row[i] for n, i in header.items()}
            build = cell['build'].strip()
            if not build:
                raise ValueError(f'{where}: build is empty')
            layer = _int(cell['layer'], 'layer', where, 0, LAYER_MAX)
            direction = _int(cell['direction'], 'direction', where)
            if direction not in (1, -1):
                raise ValueError(f'{where}: direction={direction} must be 1 or -1')
            vals = [_float(cell[n], n, where, n in ('dh', 'w'))
                    for n in ('s', 'v_T', 'v_W', 'dh', 'w')]
            _check_row(where, vals)
            extra = [_float(cell[n], n, where, True) for n in optional]
            for n, v in zip(optional, extra):
                _check_optional(where, n, v)
            vals += extra
            g = groups.setdefault((build, layer), {'direction': direction, 'rows': [],
                                                   'line': line})
            if g['direction'] != direction:
                raise ValueError(f'{where}: direction {direction} differs from {g["direction"]} '
                                 f'earlier in build {build!r} layer {layer}')
            if g['rows'] and direction * (vals[0] - g['rows'][-1][0]) < -1e-3:
                raise ValueError(f'{where}: s={vals[0]!r} m runs against direction {direction} '
                                 f'(previous row s={g["rows"][-1][0]!r}); rows of a layer must '
                                 f'be in time order and s follow the torch')
            g['rows'].append(vals)
    if header is None:
        raise ValueError(f'{path}:1: empty file, header expected')
    seqs = []
    for (build, layer), g in groups.items():
        a = np.array(g['rows'], dtype=float).reshape(-1, 5 + len(optional))
        ctx = {n: a[:, 5 + k] for k, n in enumerate(optional) if np.any(np.isfinite(a[:, 5 + k]))}
        seqs.append(Sequence(build, layer, g['direction'], a[:, 0], a[:, 1:3], a[:, 3:5], ctx))
    return seqs


def _fmt(x: float) -> str:
    return '' if math.isnan(x) else repr(float(x))


def write_csv(path: PathLike, seqs: Iterable[Sequence]) -> Path:
    """Write sequences in the CSV time-series format (exact float round trip, NaN -> empty)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    seqs = list(seqs)
    extra = [n for n in CSV_OPTIONAL if any(n in q.context for q in seqs)]
    with open(path, 'w', newline='') as fh:
        wr = csv.writer(fh, lineterminator='\n')
        wr.writerow(CSV_COLUMNS + tuple(extra))
        for q in seqs:
            cols = [q.context.get(n, np.full(len(q), np.nan)) for n in extra]
            for k in range(len(q)):
                wr.writerow([q.build, q.layer, q.direction, _fmt(q.s[k]), _fmt(q.u[k, 0]),
                             _fmt(q.u[k, 1]), _fmt(q.y[k, 0]), _fmt(q.y[k, 1])]
                            + [_fmt(c[k]) for c in cols])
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
        if direction < 0:  # the return pass runs s back
            s = s[-1] + s[0] - s
        seqs.append(Sequence(build, layer, direction, s, u, y))
    return seqs


def pad_batch(seqs: List[Sequence], inputs=PAPER_INPUTS
              ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pad sequences into model inputs ``u [N, Tmax, len(inputs)]`` (NaN where context is
    missing), ``y [N, Tmax, 2]`` (NaN padded) and lengths ``[N]``.

    Padded input samples repeat the last input (harmless: all models are causal and padded
    outputs are NaN, hence masked).
    """
    if not seqs:
        raise ValueError('no sequences')
    lengths = np.array([len(q) for q in seqs], dtype=np.int64)
    t_max = int(lengths.max())
    if t_max == 0:
        raise ValueError('all sequences are empty')
    u = np.zeros((len(seqs), t_max, len(inputs)))
    y = np.full((len(seqs), t_max, 2), np.nan)
    for i, q in enumerate(seqs):
        n = len(q)
        if n == 0:
            continue
        u[i, :n] = input_matrix(q, inputs)
        u[i, n:] = u[i, n - 1]
        y[i, :n] = q.y
    return u, y, lengths


def optional_list(x: Optional[Iterable[Sequence]]) -> List[Sequence]:
    """``list(x)`` or ``[]`` for ``None``."""
    return [] if x is None else list(x)

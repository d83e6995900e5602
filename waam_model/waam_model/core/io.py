"""Model files: ``<stem>.pt`` (state_dict only) + ``<stem>.json`` (metadata).

The weights are written with ``torch.save(state_dict)`` and read back **only** with
``torch.load(..., weights_only=True)``, which refuses pickles that reference anything but
tensors and plain containers, so a file carrying code is rejected instead of executed. Before
unpickling, the SHA-256 of the ``.pt`` bytes is checked against the metadata; after it, the
state_dict keys and shapes are checked against a model built from the metadata.

Metadata keys written by :func:`save_model` (user-supplied keys are kept as well)::

    format_version  int, FORMAT_VERSION
    structure       'rnn' | 'lstm' | 'gru' | 'narx'
    size            hidden size / NARX history length
    narx_hidden     NARX hidden width
    normalisation   {u_mean, u_std, u_active (per input), y_mean, y_std (m), y_active}
    inputs          input names: v_T, v_W, then context (waam_model.core.context)
    outputs         the outputs the model predicts: a subset of [dh, w]
    identified      {input name: bool}: False where the training data did not vary the
                    input, so the model has no sensitivity to it (its J column is 0)
    sample_basis    {kind: 'time', period: s} (one step per control period)
    data_fingerprint  sha256 of the training data (dataset.fingerprint) or None
    metrics         dict, e.g. training.evaluate() output
    version         int (default 1), parent_version int or None
    created         ISO 8601 UTC time stamp
    weights_sha256  sha256 hex of the .pt file
"""

import datetime
import hashlib
import io as _io
import json
import math
import os
from pathlib import Path
from typing import Tuple, Union

import numpy as np
import torch

from .context import PAPER_INPUTS
from .models import make_model, ProcessModel, STRUCTURES

#: Largest model a file may declare (hidden size or NARX history / width): checked before
#: anything is allocated.
MAX_SIZE = 1024
#: bytes, the largest model metadata file read (checked before it is read whole)
METADATA_MAX_BYTES = 16 * 1024 * 1024
#: Largest weights file read, bytes.
MAX_WEIGHTS_BYTES = 64 * 1024 * 1024

FORMAT_VERSION = 1

PathLike = Union[str, os.PathLike]


class ModelFileError(Exception):
    """A model file is missing, corrupt, inconsistent with its metadata, or unsafe."""


def model_paths(path: PathLike) -> Tuple[Path, Path]:
    """``(<stem>.pt, <stem>.json)`` for a stem or either file name."""
    p = Path(path)
    stem = p.with_suffix('') if p.suffix in ('.pt', '.json') else p
    return stem.with_name(stem.name + '.pt'), stem.with_name(stem.name + '.json')


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.floating, float)):
        x = float(x)
        return x if math.isfinite(x) else None
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if torch.is_tensor(x):
        return _jsonable(x.detach().cpu().tolist())
    return x


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + '.tmp')
    with open(tmp, 'wb') as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def save_model(model: ProcessModel, path_stem: PathLike, metadata: dict = None) -> Path:
    """Write ``<stem>.pt`` and ``<stem>.json`` and return the ``.pt`` path.

    ``metadata`` may carry ``version``, ``parent_version``, ``data_fingerprint``, ``metrics``,
    ``created`` and any further JSON-able keys; the model description, normalisation, format
    version and weights hash are always filled in from ``model``. Both files are replaced
    atomically, the weights first, so a reader never sees metadata without its weights.
    """
    metadata = dict(metadata or {})
    pt, js = model_paths(path_stem)
    pt.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
    buf = _io.BytesIO()
    torch.save(state, buf)
    data = buf.getvalue()
    version = metadata.get('version', 1)
    if isinstance(version, bool) or not isinstance(version, (int, np.integer)):
        raise ValueError(f'metadata version must be an int, got {version!r}')
    parent = metadata.get('parent_version')
    if parent is not None and (isinstance(parent, bool)
                               or not isinstance(parent, (int, np.integer))):
        raise ValueError(f'metadata parent_version must be an int or None, got {parent!r}')
    meta = dict(metadata)
    meta.update({
        'format_version': FORMAT_VERSION,
        'structure': model.structure,
        'size': model.size,
        'narx_hidden': model.narx_hidden,
        'normalisation': model.normalisation(),
        'inputs': list(model.inputs),
        'outputs': [n for n, a in zip(('dh', 'w'), model.outputs_active) if a],
        'identified': dict(zip(model.inputs, model.identified)),
        'sample_basis': metadata.get('sample_basis') or {'kind': 'time', 'period': 0.1},
        'data_fingerprint': metadata.get('data_fingerprint'),
        'metrics': metadata.get('metrics', {}),
        'version': int(version),
        'parent_version': None if parent is None else int(parent),
        'created': metadata.get('created') or datetime.datetime.now(
            datetime.timezone.utc).isoformat(timespec='seconds'),
        'weights_sha256': hashlib.sha256(data).hexdigest(),
    })
    text = json.dumps(_jsonable(meta), indent=2, sort_keys=True, allow_nan=False)
    _atomic_write(pt, data)
    _atomic_write(js, text.encode('utf-8'))
    return pt


def read_metadata(path: PathLike) -> dict:
    """Read and minimally validate the ``.json`` metadata of a model file."""
    _, js = model_paths(path)
    if not js.is_file():
        raise ModelFileError(f'model metadata {js} does not exist')
    try:
        with open(js, 'rb') as fh:
            raw = fh.read(METADATA_MAX_BYTES + 1)
        if len(raw) > METADATA_MAX_BYTES:
            raise ModelFileError(f'model metadata {js} is larger than {METADATA_MAX_BYTES} '
                                 f'bytes: not a model file\'s')
        meta = json.loads(raw.decode('utf-8'))
    except (OSError, ValueError) as exc:
        raise ModelFileError(f'model metadata {js} is unreadable: {exc}') from exc
    if not isinstance(meta, dict):
        raise ModelFileError(f'model metadata {js} is not a JSON object')
    if meta.get('format_version') != FORMAT_VERSION:
        raise ModelFileError(f'{js}: unsupported format_version {meta.get("format_version")!r} '
                             f'(expected {FORMAT_VERSION})')
    for key in ('structure', 'size', 'normalisation', 'weights_sha256'):
        if key not in meta:
            raise ModelFileError(f'{js}: metadata lacks {key!r}')
    if meta['structure'] not in STRUCTURES:
        raise ModelFileError(f'{js}: unknown structure {meta["structure"]!r}')
    for key in ('size', 'narx_hidden'):
        v = meta.get(key, 1)
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= MAX_SIZE:
            raise ModelFileError(f'{js}: {key} = {v!r} is outside [1, {MAX_SIZE}]')
    inputs = meta.get('inputs', list(PAPER_INPUTS))
    if not isinstance(inputs, list) or not all(isinstance(n, str) for n in inputs):
        raise ModelFileError(f'{js}: inputs must be a list of names, got {inputs!r}')
    return meta


def _check_inflated_size(pt: Path, data: bytes) -> None:
    """Refuse a weights archive that would inflate beyond MAX_WEIGHTS_BYTES (a zip bomb),
    from its directory alone, before anything is decompressed."""
    import zipfile
    if not zipfile.is_zipfile(_io.BytesIO(data)):
        return  # not an archive: torch.load refuses it below
    try:
        with zipfile.ZipFile(_io.BytesIO(data)) as z:
            total = sum(i.file_size for i in z.infolist())
    except (zipfile.BadZipFile, OSError) as exc:
        raise ModelFileError(f'{pt}: unreadable weights archive: {exc}') from exc
    if total > MAX_WEIGHTS_BYTES:
        raise ModelFileError(f'{pt}: the weights would inflate to {total} bytes, more than '
                             f'the {MAX_WEIGHTS_BYTES} a model file may have')


def load_model(path: PathLike) -> Tuple[ProcessModel, dict]:
    """Load a model saved by :func:`save_model` (``path``: stem, ``.pt`` or ``.json``).

    Returns ``(model, metadata)`` with the model on the CPU in eval mode.

    Raises:
        ModelFileError: missing files, SHA-256 mismatch, unreadable or unsafe pickle (anything
            ``torch.load(weights_only=True)`` refuses), or weights whose keys, shapes or
            normalisation do not match the metadata.
    """
    pt, js = model_paths(path)
    meta = read_metadata(path)
    if not pt.is_file():
        raise ModelFileError(f'model weights {pt} do not exist')
    if pt.stat().st_size > MAX_WEIGHTS_BYTES:
        raise ModelFileError(f'{pt}: {pt.stat().st_size} bytes, more than the '
                             f'{MAX_WEIGHTS_BYTES} a model file may have')
    try:
        data = pt.read_bytes()
    except OSError as exc:
        raise ModelFileError(f'model weights {pt} are unreadable: {exc}') from exc
    sha = hashlib.sha256(data).hexdigest()
    if sha != meta['weights_sha256']:
        raise ModelFileError(f'{pt}: SHA-256 {sha[:12]}... does not match the metadata '
                             f'({str(meta["weights_sha256"])[:12]}...): corrupt or replaced file')
    _check_inflated_size(pt, data)
    try:
        state = torch.load(_io.BytesIO(data), map_location='cpu', weights_only=True)
    except Exception as exc:  # noqa: B902 - any unpickling failure means "refuse"
        raise ModelFileError(f'{pt}: refused to load weights (not a plain state_dict or '
                             f'corrupt): {type(exc).__name__}: {exc}') from exc
    if not isinstance(state, dict) or not all(
            isinstance(k, str) and torch.is_tensor(v) for k, v in state.items()):
        raise ModelFileError(f'{pt}: content is not a state_dict of tensors')
    declared = {'rnn.weight_hh_l0': 'size', 'lin2.weight': 'narx_hidden'}
    for key, what in declared.items():
        t = state.get(key)
        if t is not None and t.dim() == 2 and t.shape[1] != int(meta.get(what, 32)):
            raise ModelFileError(f'{pt}: {key} has shape {tuple(t.shape)}, which does not '
                                 f'match the declared {what} {meta.get(what)}')
    try:
        model = make_model(meta['structure'], int(meta['size']), norm=meta['normalisation'],
                           narx_hidden=int(meta.get('narx_hidden', 32)),
                           inputs=meta.get('inputs', PAPER_INPUTS))
    except (TypeError, ValueError) as exc:
        raise ModelFileError(f'{js}: invalid model description: {exc}') from exc
    expected = {k: tuple(v.shape) for k, v in model.state_dict().items()}
    got = {k: tuple(v.shape) for k, v in state.items()}
    if set(expected) != set(got):
        missing = sorted(set(expected) - set(got))
        extra = sorted(set(got) - set(expected))
        raise ModelFileError(f'{pt}: state_dict keys do not match a {meta["structure"]} of size '
                             f'{meta["size"]} (missing {missing}, unexpected {extra})')
    bad = [k for k in expected if expected[k] != got[k]]
    if bad:
        raise ModelFileError(f'{pt}: tensor shapes do not match the metadata: ' + ', '.join(
            f'{k} {got[k]} != {expected[k]}' for k in bad))
    if not all(torch.isfinite(v).all() for v in state.values() if v.is_floating_point()):
        raise ModelFileError(f'{pt}: weights contain NaN or Inf')
    model.load_state_dict(state, strict=True)
    norm_file = model.normalisation()
    for key, val in norm_file.items():
        if key not in meta['normalisation']:
            continue  # u_active / y_active: absent in files of paper-input models means all 1
        if not np.allclose(val, meta['normalisation'][key], rtol=1e-6, atol=0.0):
            raise ModelFileError(f'{pt}: normalisation {key} in the weights {val} differs from '
                                 f'the metadata {meta["normalisation"][key]}')
    model.eval()
    return model, meta

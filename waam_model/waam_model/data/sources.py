"""Layer sequences from rosbag2 bags of builds and from CSV files (ROS-free: no ``rclpy``).

A build's bag (a rosbag2 folder with ``metadata.yaml``, sqlite3 or mcap storage, as written by
``ros2 bag record`` or by ``rosbags``) holds the ``waam_interfaces/msg/LayerRecord`` messages
the build sequencer publishes on ``layer_record`` once per layer, among many other topics. Each
record becomes one :class:`~waam_model.core.dataset.Sequence`:

==========  =====================================================================
build       the bag folder name
layer       ``stats.layer``
direction   ``stats.direction``
s           ``s`` (m)
u           ``[torch_speed, wire_feed_rate]`` (m/s)
y           ``[layer_height, width]`` (m); non-finite entries become NaN (missing)
==========  =====================================================================

Samples whose input or path position is not finite are dropped; a record left without samples
is skipped. Messages are deserialised with the definitions stored in the bag, or with
:func:`waam_common.bag_types.waam_typestore` for bags that carry none.
"""

import os
from pathlib import Path
from typing import Dict, Iterable, List, Tuple, Union

import numpy as np
from waam_common.bags import find_bags, is_bag, open_bag, READ_ERRORS  # noqa: F401 (find_bags re-exported)

from ..core.dataset import read_csv, Sequence

LAYER_RECORD_TYPE = 'waam_interfaces/msg/LayerRecord'
# LayerRecord fields a Sequence is built from (equal-length float64 arrays)
ARRAY_FIELDS = ('s', 'torch_speed', 'wire_feed_rate', 'layer_height', 'width')
STATS_FIELDS = ('layer', 'direction')

PathLike = Union[str, os.PathLike]



def _match_topics(topics: Iterable[str], topic: str) -> List[str]:
    """Topics named ``topic``: the exact name (leading ``/`` optional), else ``.../topic``."""
    want = '/' + topic.strip('/')
    topics = sorted(set(topics))
    exact = [t for t in topics if t == want]
    return exact or [t for t in topics if t.endswith(want)]


def _record_to_sequence(msg, build: str, where: str) -> Sequence:
    """Deserialised LayerRecord -> :class:`Sequence` (SI), as ``conversions.record_to_sequence``.

    Raises:
        ValueError: the message lacks a field (another LayerRecord definition) or its arrays
            differ in length.
    """
    missing = [f for f in ARRAY_FIELDS + ('stats',) if not hasattr(msg, f)]
    stats = getattr(msg, 'stats', None)
    missing += [f'stats.{f}' for f in STATS_FIELDS if stats is not None and not hasattr(stats, f)]
    if missing:
        raise ValueError(f'{where}: the LayerRecord definition in the bag lacks '
                         f'{", ".join(missing)}; this schema is not supported')
    arrays = {f: np.asarray(getattr(msg, f), dtype=float).reshape(-1) for f in ARRAY_FIELDS}
    lengths = {f: a.shape[0] for f, a in arrays.items()}
    if len(set(lengths.values())) > 1:
        raise ValueError(f'{where}: layer {int(stats.layer)}: LayerRecord arrays differ in '
                         f'length ({", ".join(f"{f}={n}" for f, n in lengths.items())})')
    s = arrays['s']
    u = np.column_stack([arrays['torch_speed'], arrays['wire_feed_rate']])
    y = np.column_stack([arrays['layer_height'], arrays['width']])
    keep = np.all(np.isfinite(u), axis=1) & np.isfinite(s)
    y = np.where(np.isfinite(y), y, np.nan)
    ctx = {}
    temp = np.asarray(getattr(msg, 'temperature', []), dtype=float).reshape(-1)
    if temp.shape == s.shape and np.any(np.isfinite(temp)):
        ctx['temperature'] = np.where(np.isfinite(temp), temp, np.nan)[keep]
    return Sequence(build=build, layer=int(stats.layer), direction=int(stats.direction),
                    s=s[keep], u=u[keep], y=y[keep], context=ctx)


def read_bag_sequences(bag_path: PathLike, topic: str = 'layer_record') -> List[Sequence]:
    """Read the LayerRecord messages on ``topic`` of one bag into sequences (record order).

    Args:
        bag_path: the rosbag2 bag folder; its name is the build id.
        topic: topic name; ``layer_record`` matches ``/layer_record`` or, when there is none,
            a single namespaced ``/<ns>/layer_record``.

    Raises:
        ValueError: not a bag folder; a corrupt or truncated bag; no such topic (the message
            names the topics the bag has) or a topic of another type; messages that do not
            match their definition or a LayerRecord definition without the needed fields.
    """
    path = Path(bag_path)
    if not is_bag(path):
        raise ValueError(f'{path} is not a rosbag2 bag folder (no metadata.yaml)')
    build = path.resolve().name
    try:
        reader = open_bag(path)
    except READ_ERRORS as exc:
        raise ValueError(f'cannot open bag {path} (corrupt, truncated or not a rosbag2 bag): '
                         f'{type(exc).__name__}: {exc}') from exc
    try:
        types: Dict[str, set] = {}
        for conn in reader.connections:
            types.setdefault(conn.topic, set()).add(conn.msgtype)
        names = _match_topics(types, topic)
        if not names:
            have = ', '.join(f'{t} [{"|".join(sorted(m))}]' for t, m in sorted(types.items()))
            raise ValueError(f'bag {path} has no topic {topic!r}; its topics are: '
                             f'{have or "none"}')
        if len(names) > 1:
            raise ValueError(f'bag {path}: topic {topic!r} is ambiguous ({", ".join(names)}); '
                             'give the full name')
        wrong = types[names[0]] - {LAYER_RECORD_TYPE}
        if wrong:
            raise ValueError(f'bag {path}: topic {names[0]} carries {", ".join(sorted(wrong))}, '
                             f'not {LAYER_RECORD_TYPE}')
        conns = [c for c in reader.connections if c.topic == names[0]]
        where = f'bag {path}, topic {names[0]}'
        msgs = []
        try:
            for conn, _, raw in reader.messages(connections=conns):
                msgs.append(reader.deserialize(raw, conn.msgtype))
        except READ_ERRORS as exc:
            raise ValueError(f'{where}: cannot read the messages (corrupt or truncated bag, or '
                             f'data that does not match its message definition): '
                             f'{type(exc).__name__}: {exc}') from exc
    finally:
        reader.close()
    seqs = [_record_to_sequence(m, getattr(m, 'build_id', '') or build, where)
            for m in _own_records(msgs)]
    return [q for q in seqs if len(q) > 0]


def _own_records(msgs):
    """The layer records of this bag's build(s), each (build, layer) once.

    Records carry their build id; a bag split at a build change may still hold the tail of
    the previous build, which then keeps its own id. Records written without a build id
    (older bags) are taken from the bag's first layer-0 record on, since what comes before
    it belongs to the build recorded before. A record repeated verbatim is taken once.
    """
    if msgs and not any(getattr(m, 'build_id', '') for m in msgs):
        first = next((i for i, m in enumerate(msgs) if int(m.stats.layer) == 0), 0)
        msgs = msgs[first:]
    seen, out = set(), []
    for m in msgs:
        key = (getattr(m, 'build_id', ''), int(m.stats.layer))
        if key not in seen:
            seen.add(key)
            out.append(m)
    return out


def _sources_of(item: str) -> List[Tuple[str, Path]]:
    """``[(kind, path)]`` for one input: ``('bag', folder)`` entries or one ``('csv', file)``."""
    path = Path(item)
    if not path.exists():
        raise ValueError(f'input {item} does not exist')
    if path.is_file():
        if path.suffix.lower() == '.csv':
            return [('csv', path)]
        raise ValueError(f'input {item}: expected a .csv file, a bag folder or a folder of bags')
    bags = find_bags(path)
    if not bags:
        raise ValueError(f'input {item}: no rosbag2 bag (folder with metadata.yaml) in it')
    return [('bag', b) for b in bags]


def load_sequences(inputs: Iterable[PathLike], topic: str = 'layer_record') -> List[Sequence]:
    """Load layer sequences from bags and CSV files, in input order.

    Args:
        inputs: each a bag folder (has ``metadata.yaml``), a folder searched recursively for
            bag folders, or a ``.csv`` file in the format of
            :func:`waam_model.core.dataset.read_csv`.
        topic: LayerRecord topic of the bags (see :func:`read_bag_sequences`).

    Raises:
        ValueError: no inputs, a missing or unsupported input, a bad bag or CSV file, no
            sequences at all, or a ``(build, layer)`` key found twice (the message names both
            sources).
    """
    inputs = [str(i) for i in inputs]
    if not inputs:
        raise ValueError('no inputs given')
    seqs: List[Sequence] = []
    origin: Dict[Tuple[str, int], Path] = {}
    for item in inputs:
        for kind, path in _sources_of(item):
            got = read_csv(path) if kind == 'csv' else read_bag_sequences(path, topic)
            for q in got:
                if q.key in origin:
                    raise ValueError(f'build {q.build!r} layer {q.layer} appears twice: in '
                                     f'{origin[q.key]} and in {path}')
                origin[q.key] = path
                seqs.append(q)
    if not seqs:
        raise ValueError(f'no layer sequences in {", ".join(inputs)}')
    return seqs

"""Read the rosbag2 bag of one build into plain arrays for the report (ROS-free: no rclpy).

A build bag (sqlite3 or mcap, as written by the project's recorder, ``ros2 bag record`` or
``rosbags``) holds one ``waam_interfaces/msg/LayerRecord`` per layer on ``/layer_record`` and
the 10 Hz streams of the build. :func:`load_build` reads the topics below (a namespaced
``/<ns>/<topic>`` is accepted when the plain one is absent); every other topic is skipped,
with a warning on the ``waam_tools.report`` logger for topics the stack does not know.

=====================  ======================================  ==============================
topic                  type                                    kept as
=====================  ======================================  ==============================
/layer_record          waam_interfaces/msg/LayerRecord         :class:`LayerData` (required)
/bead_geometry         waam_interfaces/msg/BeadGeometry        ``LayerData.geometry``
/control_step          waam_interfaces/msg/ControlStep         ``LayerData.steps``
/temperature_proxy     sensor_msgs/msg/Temperature             ``LayerData.temperature``
/layer_plan            waam_interfaces/msg/LayerPlan           build id, path length
/active_model,         waam_interfaces/msg/ModelInfo           ``BuildData.model_versions``
/model_update
/diagnostics           diagnostic_msgs/msg/DiagnosticArray     ``BuildData.diagnostics``
=====================  ======================================  ==============================

Units are those of the messages: m, m/s, degC. Problems that make a bag unusable raise
:class:`BagError` naming the bag and the problem.
"""
from dataclasses import dataclass, field
import logging
import os
from typing import Dict, List, Union

import numpy as np
from waam_common.bag_types import waam_typestore
from waam_common.bags import find_bags as _find_bags, is_bag, open_bag, READ_ERRORS

LOG = logging.getLogger('waam_tools.report')

PathLike = Union[str, os.PathLike]

RECORD_ARRAYS = ('s', 'torch_speed', 'wire_feed_rate', 'layer_height', 'width', 'total_height',
                 'predicted_layer_height', 'predicted_width', 'target_layer_height',
                 'target_width')
STATS_FIELDS = ('layer', 'direction', 'height_sd', 'width_sd', 'height_sd_ex', 'width_sd_ex',
                'edge_exclusion', 'mean_layer_height', 'mean_width', 'dh_prediction_mae',
                'w_prediction_mae', 'temperature_sd', 'fallback_count')

LAYER_RECORD = 'waam_interfaces/msg/LayerRecord'
MODEL_INFO = 'waam_interfaces/msg/ModelInfo'
# topic -> (type, fields read); a topic of another type or a definition lacking a field is
# an error
READ = {
    '/layer_record': (LAYER_RECORD, ('strategy', 'model_version', 'temperature', 'stats')
                      + RECORD_ARRAYS),
    '/bead_geometry': ('waam_interfaces/msg/BeadGeometry',
                       ('layer', 's', 'layer_height', 'width', 'total_height', 'valid')),
    '/control_step': ('waam_interfaces/msg/ControlStep',
                      ('layer', 'period', 's', 'input', 'target', 'predicted',
                       'fallback_reason', 'model_version')),
    '/temperature_proxy': ('sensor_msgs/msg/Temperature', ('temperature',)),
    '/layer_plan': ('waam_interfaces/msg/LayerPlan',
                    ('build_id', 'strategy', 'layer', 'path_length', 'active')),
    '/active_model': (MODEL_INFO, ('version',)),
    '/model_update': (MODEL_INFO, ('version',)),
    '/diagnostics': ('diagnostic_msgs/msg/DiagnosticArray', ('status',)),
}
# topics of the stack that the report does not need (skipped without a warning)
KNOWN = ('/process_command', '/prediction', '/clock', '/torch_state', '/joint_states',
         '/line_profile', '/wire_feed_state', '/arc_state', '/rosout', '/parameter_events',
         '/recorder_status', '/interpass_temperature')



class BagError(ValueError):
    """A bag that cannot be evaluated: unreadable, foreign or of another schema."""


@dataclass
class LayerData:
    """One layer of a build (SI units: m, m/s, degC).

    ``record``: the LayerRecord arrays (``RECORD_ARRAYS`` plus ``temperature``), one entry
    per control period, aligned by the torch path position ``s``. ``stats``: the LayerStats
    of the record (``STATS_FIELDS``). ``geometry``: the valid BeadGeometry samples of the layer
    (``s``, ``layer_height``, ``width``, ``total_height``) in arrival order. ``temperature``:
    the temperature-proxy samples received since the previous layer record. ``steps``: the
    control steps by period (``period``, ``s``, ``input`` [n, 2], ``target`` [n, 2],
    ``predicted`` [n, 2], ``model_version``, ``fallback_reason`` list).
    """

    layer: int
    direction: int
    strategy: str
    model_version: int
    path_length: float
    record: Dict[str, np.ndarray]
    stats: Dict[str, float]
    geometry: Dict[str, np.ndarray]
    temperature: np.ndarray
    steps: Dict[str, object]

    @property
    def fallback_count(self) -> int:
        """Control periods of the layer in which the controller fell back."""
        return sum(1 for r in self.steps['fallback_reason'] if r)


@dataclass
class BuildData:
    """One build bag: its layers in layer order and what the bag says about the build.

    ``model_versions``: every model version seen (active_model, model_update, records,
    control steps; 0 = no model is left out). ``diagnostics``: the non-OK diagnostic statuses
    as ``{'level', 'name', 'message'}`` in bag order. ``notes``: how missing data was filled
    in (e.g. the path length when the bag has no layer plan).
    """

    path: str
    build_id: str
    strategy: str
    layers: List[LayerData]
    model_versions: List[int]
    n_fallbacks: int
    diagnostics: List[dict]
    has_geometry: bool
    notes: List[str] = field(default_factory=list)

    def layer(self, index: int) -> LayerData:
        """The layer with index ``index`` (KeyError if the build has none)."""
        for ld in self.layers:
            if ld.layer == index:
                return ld
        raise KeyError(index)


def find_bags(path: PathLike) -> List[str]:
    """Bag folders at or below ``path`` (sorted; a bag's own subfolders are not searched)."""
    return [str(p) for p in _find_bags(path)]


def _topic_map(topics) -> Dict[str, str]:
    """Our topic name -> the bag's topic: the exact name, else a single ``/<ns>/name``."""
    out = {}
    topics = sorted(set(topics))
    for want in READ:
        if want in topics:
            out[want] = want
            continue
        nested = [t for t in topics if t.endswith(want)]
        if len(nested) == 1:
            out[want] = nested[0]
    return out


def _fields(store, msgtype: str) -> List[str]:
    return [name for name, _ in store.fielddefs[msgtype][1]]


def _check_schema(where: str, store, msgtype: str, needed) -> None:
    if msgtype not in store.fielddefs:
        raise BagError(f'{where}: the bag has no definition of {msgtype}')
    have = _fields(store, msgtype)
    missing = [f for f in needed if f not in have]
    if msgtype == LAYER_RECORD and 'stats' in have:
        sub = store.fielddefs[msgtype][1][have.index('stats')][1][1]
        if sub in store.fielddefs:
            stats = _fields(store, sub)
            missing += ['stats.' + f for f in STATS_FIELDS if f not in stats]
    if missing:
        raise BagError(f'{where}: the {msgtype} definition in the bag lacks '
                       f'{", ".join(missing)}; this schema is not supported')


def _array(values) -> np.ndarray:
    return np.asarray(values, dtype=float).reshape(-1)


class _Collector:
    """The deserialised messages of one bag, collected in bag order."""

    def __init__(self):
        self.records = []                        # (time ns, LayerRecord)
        self.geometry: Dict[int, list] = {}      # layer -> valid samples
        self.steps: Dict[int, dict] = {}         # layer -> {period: step}
        self.temps = []                          # (time ns, degC)
        self.plans: Dict[int, object] = {}       # layer -> last active plan
        self.versions = set()
        self.diagnostics = []

    def add(self, topic: str, t: int, m) -> None:
        if topic == '/layer_record':
            self.records.append((t, m))
        elif topic == '/bead_geometry':
            if m.valid:
                self.geometry.setdefault(int(m.layer), []).append(m)
        elif topic == '/control_step':
            self.steps.setdefault(int(m.layer), {})[int(m.period)] = m
            self.versions.add(int(m.model_version))
        elif topic == '/temperature_proxy':
            self.temps.append((t, float(m.temperature)))
        elif topic == '/layer_plan':
            if m.active:
                self.plans[int(m.layer)] = m
        elif topic in ('/active_model', '/model_update'):
            self.versions.add(int(m.version))
        else:  # /diagnostics
            self.diagnostics += [{'level': int(st.level), 'name': st.name,
                                  'message': st.message} for st in m.status if st.level]


def _steps_of(steps: Dict[int, object]) -> Dict[str, object]:
    order = [steps[k] for k in sorted(steps)]
    return {'period': np.array([int(m.period) for m in order], dtype=int),
            's': _array([m.s for m in order]),
            'input': _array([m.input for m in order]).reshape(-1, 2),
            'target': _array([m.target for m in order]).reshape(-1, 2),
            'predicted': _array([m.predicted for m in order]).reshape(-1, 2),
            'model_version': np.array([int(m.model_version) for m in order], dtype=int),
            'fallback_reason': [m.fallback_reason for m in order]}


def _layers(path: str, c: _Collector, notes: List[str]) -> List[LayerData]:
    layers = []
    previous = None
    inferred = []
    for t, rec in sorted(c.records, key=lambda x: x[0]):
        where = f'bag {path}, layer record at t={t * 1e-9:.3f} s'
        arrays = {f: _array(getattr(rec, f)) for f in RECORD_ARRAYS}
        lengths = {f: a.size for f, a in arrays.items()}
        if len(set(lengths.values())) > 1:
            raise BagError(f'{where}: LayerRecord arrays differ in length ('
                           + ', '.join(f'{f}={n}' for f, n in lengths.items()) + ')')
        arrays['temperature'] = _array(rec.temperature)
        stats = {f: getattr(rec.stats, f) for f in STATS_FIELDS}
        stats = {f: (int(v) if f in ('layer', 'direction', 'fallback_count') else float(v))
                 for f, v in stats.items()}
        index = stats['layer']
        geoms = c.geometry.get(index, [])
        steps = _steps_of(c.steps.get(index, {}))
        plan = c.plans.get(index)
        if plan is not None and plan.path_length > 0.0:
            length = float(plan.path_length)
        else:
            s_all = np.concatenate([arrays['s'], steps['s']])
            s_all = s_all[np.isfinite(s_all)]
            length = float(s_all.max()) if s_all.size else 0.0
            inferred.append(index)
        temps = np.array([v for tt, v in c.temps
                          if tt <= t and (previous is None or tt > previous)], dtype=float)
        previous = t
        layers.append(LayerData(
            layer=index, direction=stats['direction'],
            strategy=rec.strategy or (plan.strategy if plan is not None else ''),
            model_version=int(rec.model_version), path_length=length, record=arrays,
            stats=stats,
            geometry={f: _array([getattr(g, f) for g in geoms])
                      for f in ('s', 'layer_height', 'width', 'total_height')},
            temperature=temps, steps=steps))
    if inferred:
        notes.append('no layer plan for layer(s) %s: path length taken as the largest '
                     'recorded s' % ', '.join(str(i) for i in inferred))
    layers.sort(key=lambda ld: ld.layer)
    seen = [ld.layer for ld in layers]
    if len(set(seen)) != len(seen):
        raise BagError(f'bag {path}: several layer records for the same layer index '
                       f'({seen}); one bag must hold one build')
    return layers


def load_build(path: PathLike) -> BuildData:
    """Read the bag folder ``path`` of one build.

    Raises:
        BagError: ``path`` is not a bag folder; the bag is truncated or corrupt; it has none
            of the topics listed above or no layer record; a topic we read carries another
            message type; the definitions in the bag lack fields we read; a layer record's
            arrays differ in length.
    """
    path = str(path)
    if not is_bag(path):
        raise BagError(f'{path} is not a rosbag2 bag folder (no metadata.yaml)')
    try:
        reader = open_bag(path)
    except READ_ERRORS as exc:
        raise BagError(f'cannot open bag {path} (truncated, corrupt or not a rosbag2 bag): '
                       f'{type(exc).__name__}: {exc}') from exc
    collector = _Collector()
    try:
        types: Dict[str, set] = {}
        for conn in reader.connections:
            types.setdefault(conn.topic, set()).add(conn.msgtype)
        ours = _topic_map(types)
        if not ours:
            have = ', '.join(f'{t} [{"|".join(sorted(m))}]' for t, m in sorted(types.items()))
            raise BagError(f'bag {path} has none of the topics of a build ({", ".join(READ)});'
                           f' its topics are: {have or "none"}')
        if '/layer_record' not in ours:
            raise BagError(f'bag {path} has no /layer_record topic (one LayerRecord per '
                           f'layer); it cannot be evaluated')
        for topic in sorted(set(types) - set(ours.values())):
            if topic not in KNOWN and not any(topic.endswith(k) for k in KNOWN):
                LOG.warning('bag %s: skipping unknown topic %s [%s]', path, topic,
                            ', '.join(sorted(types[topic])))
        stores = {}
        for ours_name, topic in ours.items():
            msgtype, needed = READ[ours_name]
            where = f'bag {path}, topic {topic}'
            wrong = types[topic] - {msgtype}
            if wrong:
                raise BagError(f'{where} carries {", ".join(sorted(wrong))}, not {msgtype}')
            store = reader.typestore if msgtype in reader.typestore.fielddefs \
                else waam_typestore()
            _check_schema(where, store, msgtype, needed)
            stores[topic] = (ours_name, store)
        conns = [c for c in reader.connections if c.topic in stores]
        try:
            for conn, t, raw in reader.messages(connections=conns):
                name, store = stores[conn.topic]
                collector.add(name, t, store.deserialize_cdr(raw, conn.msgtype))
        except READ_ERRORS as exc:
            raise BagError(f'bag {path}: cannot read the messages (truncated or corrupt bag, '
                           f'or data that does not match its message definition): '
                           f'{type(exc).__name__}: {exc}') from exc
    finally:
        reader.close()
    if not collector.records:
        raise BagError(f'bag {path}: /layer_record holds no message (no layer finished)')
    notes: List[str] = []
    layers = _layers(path, collector, notes)
    plans = [collector.plans[k] for k in sorted(collector.plans)]
    build_id = next((p.build_id for p in plans if p.build_id), '') or \
        os.path.basename(os.path.normpath(path))
    strategy = next((ld.strategy for ld in layers if ld.strategy), '') or 'unknown'
    versions = collector.versions | {ld.model_version for ld in layers}
    return BuildData(path=path, build_id=build_id, strategy=strategy, layers=layers,
                     model_versions=sorted(v for v in versions if v),
                     n_fallbacks=sum(ld.fallback_count for ld in layers),
                     diagnostics=collector.diagnostics, has_geometry='/bead_geometry' in ours,
                     notes=notes)

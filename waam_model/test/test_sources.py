"""Training-data sources: LayerRecord bags written with rosbags, folders of bags, CSV files."""

from pathlib import Path
import sys

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from rosbags.rosbag2 import StoragePlugin, Writer  # noqa: E402
from rosbags.typesys import get_types_from_msg, get_typestore, Stores  # noqa: E402
from waam_common.bag_types import waam_typestore  # noqa: E402

from waam_model.core import make_synthetic, write_csv  # noqa: E402
from waam_model.data import find_bags, load_sequences, read_bag_sequences  # noqa: E402

RECORD = 'waam_interfaces/msg/LayerRecord'


def layer_record(store, q, stamp_s=1):
    """LayerRecord message of the rosbags type store ``store`` for sequence ``q`` (SI)."""
    t = store.types
    n = len(q)
    nan = np.full(n, np.nan)
    stats = t['waam_interfaces/msg/LayerStats'](
        layer=q.layer, direction=q.direction, height_sd=0.0, width_sd=0.0, height_sd_ex=0.0,
        width_sd_ex=0.0, edge_exclusion=0.0, mean_layer_height=float(np.nanmean(q.y[:, 0])),
        mean_width=float(np.nanmean(q.y[:, 1])), dh_prediction_mae=np.nan,
        w_prediction_mae=np.nan, temperature_sd=np.nan, fallback_count=0, dwell=np.nan,
        start_temperature=np.nan)
    header = t['std_msgs/msg/Header'](
        stamp=t['builtin_interfaces/msg/Time'](sec=stamp_s, nanosec=0), frame_id='world')
    return t[RECORD](
        header=header, build_id=q.build, strategy='baseline', model_version=0, s=q.s.copy(),
        torch_speed=q.u[:, 0].copy(), wire_feed_rate=q.u[:, 1].copy(),
        layer_height=q.y[:, 0].copy(), width=q.y[:, 1].copy(), total_height=nan,
        predicted_layer_height=nan, predicted_width=nan, target_layer_height=nan,
        target_width=nan, temperature=nan, stats=stats)


def write_bag(path, seqs, topic='/layer_record', storage=StoragePlugin.SQLITE3, store=None,
              msgs=None):
    """Write ``seqs`` (or ready ``msgs``) as LayerRecords to a new bag folder ``path``.

    The bag also holds an unrelated ``/rosout``-like string topic, as real build bags do.
    """
    store = store or waam_typestore()
    msgs = msgs if msgs is not None else [layer_record(store, q, i + 1)
                                          for i, q in enumerate(seqs)]
    with Writer(Path(path), version=Writer.VERSION_LATEST, storage_plugin=storage) as w:
        other = w.add_connection('/chatter', 'std_msgs/msg/String', typestore=store)
        conn = w.add_connection(topic, RECORD, typestore=store)
        for i, msg in enumerate(msgs):
            stamp = (i + 1) * 10**9
            w.write(other, stamp - 1, store.serialize_cdr(
                store.types['std_msgs/msg/String'](data=f'layer {i}'), 'std_msgs/msg/String'))
            w.write(conn, stamp, store.serialize_cdr(msg, RECORD))
    return Path(path)


def build_seqs(build, n_layers=3, seed=0):
    """``n_layers`` synthetic layers (first-order nonlinear toy plant) of build ``build``."""
    seqs = make_synthetic(n_layers, 25, seed=seed, n_builds=1, nan_frac=0.1)
    for q in seqs:
        q.build = build
    return seqs


def _assert_same(a, b):
    assert a.key == b.key and a.direction == b.direction
    np.testing.assert_array_equal(a.s, b.s)
    np.testing.assert_array_equal(a.u, b.u)
    np.testing.assert_array_equal(a.y, b.y)


@pytest.mark.parametrize('storage', [StoragePlugin.SQLITE3, StoragePlugin.MCAP],
                         ids=['sqlite3', 'mcap'])
def test_bag_round_trip(tmp_path, storage):
    seqs = build_seqs('b07')
    store = waam_typestore()
    msgs = [layer_record(store, q) for q in seqs]
    # non-finite inputs / path position in layer 1 are dropped, inf outputs become missing
    msgs[1].torch_speed[3] = np.nan
    msgs[1].wire_feed_rate[5] = np.inf
    msgs[1].s[7] = np.nan
    msgs[1].width[9] = np.inf
    bag = write_bag(tmp_path / 'b07', seqs, storage=storage, msgs=msgs)
    got = read_bag_sequences(bag)
    assert [q.key for q in got] == [('b07', 0), ('b07', 1), ('b07', 2)]
    _assert_same(got[0], seqs[0])
    _assert_same(got[2], seqs[2])
    keep = np.ones(len(seqs[1]), bool)
    keep[[3, 5, 7]] = False
    ref = seqs[1]
    assert len(got[1]) == len(ref) - 3
    np.testing.assert_array_equal(got[1].u, ref.u[keep])
    np.testing.assert_array_equal(got[1].s, ref.s[keep])
    y = ref.y.copy()
    y[9, 1] = np.nan
    np.testing.assert_array_equal(got[1].y, y[keep])
    assert np.isnan(got[1].y).any() and np.all(np.isfinite(got[1].u))


def test_namespaced_topic_and_full_name(tmp_path):
    bag = write_bag(tmp_path / 'ns_build', build_seqs('ns_build', 2), topic='/cell1/layer_record')
    assert [q.key for q in read_bag_sequences(bag)] == [('ns_build', 0), ('ns_build', 1)]
    assert len(read_bag_sequences(bag, topic='/cell1/layer_record')) == 2


def test_bag_without_topic_is_refused(tmp_path):
    bag = write_bag(tmp_path / 'other', build_seqs('other', 1), topic='/layer_log')
    with pytest.raises(ValueError, match=r"has no topic 'layer_record'.*/chatter.*/layer_log"):
        read_bag_sequences(bag)
    with pytest.raises(ValueError, match=r'/chatter carries std_msgs/msg/String'):
        read_bag_sequences(bag, topic='chatter')


@pytest.mark.parametrize('damage', ['truncate', 'delete'])
def test_damaged_sqlite_bag_is_refused(tmp_path, damage):
    bag = write_bag(tmp_path / 'b1', build_seqs('b1', 3))
    db = next(bag.glob('*.db3'))
    if damage == 'delete':
        db.unlink()
    else:
        db.write_bytes(db.read_bytes()[:db.stat().st_size // 2])
    with pytest.raises(ValueError, match=r'cannot open bag .*b1 \(corrupt, truncated'):
        read_bag_sequences(bag)


def test_truncated_mcap_bag_is_refused(tmp_path):
    bag = write_bag(tmp_path / 'm1', build_seqs('m1', 3), storage=StoragePlugin.MCAP)
    f = next(bag.glob('*.mcap'))
    f.write_bytes(f.read_bytes()[:int(f.stat().st_size * 0.8)])
    with pytest.raises(ValueError, match=r'cannot open bag .*m1 \(corrupt, truncated'):
        read_bag_sequences(bag)


def test_garbage_messages_are_refused(tmp_path):
    store = waam_typestore()
    with Writer(tmp_path / 'g', version=Writer.VERSION_LATEST) as w:
        conn = w.add_connection('/layer_record', RECORD, typestore=store)
        w.write(conn, 1, b'\x00\x01\x00\x00garbage')
    with pytest.raises(ValueError, match=r'topic /layer_record: cannot read the messages'):
        read_bag_sequences(tmp_path / 'g')


def test_other_layer_record_schema_is_refused(tmp_path):
    # a bag recorded with an old LayerRecord definition (no inputs, no width)
    old = get_typestore(Stores.ROS2_JAZZY)
    stats_msg = (Path(__file__).resolve().parents[2] / 'waam_interfaces' / 'msg'
                 / 'LayerStats.msg').read_text()
    old.register(get_types_from_msg(stats_msg, 'waam_interfaces/msg/LayerStats'))
    old.register(get_types_from_msg('std_msgs/Header header\nfloat64[] s\n'
                                    'float64[] layer_height\nLayerStats stats\n', RECORD))
    new = layer_record(waam_typestore(), build_seqs('x', 1)[0])
    t = old.types
    stats = t['waam_interfaces/msg/LayerStats'](
        **{k: getattr(new.stats, k) for k in new.stats.__dataclass_fields__})
    header = t['std_msgs/msg/Header'](
        stamp=t['builtin_interfaces/msg/Time'](sec=1, nanosec=0), frame_id='')
    msg = t[RECORD](header=header, s=new.s, layer_height=new.layer_height, stats=stats)
    bag = write_bag(tmp_path / 'old', [], store=old, msgs=[msg])
    with pytest.raises(ValueError, match=r'lacks torch_speed, wire_feed_rate, width; this '
                                         r'schema is not supported'):
        read_bag_sequences(bag)


def test_unequal_array_lengths_are_refused(tmp_path):
    store = waam_typestore()
    msg = layer_record(store, build_seqs('u', 1)[0])
    msg.width = msg.width[:-2]
    bag = write_bag(tmp_path / 'u', [], msgs=[msg])
    with pytest.raises(ValueError, match=r'layer 0: LayerRecord arrays differ in length'):
        read_bag_sequences(bag)


def test_not_a_bag(tmp_path):
    with pytest.raises(ValueError, match='not a rosbag2 bag folder'):
        read_bag_sequences(tmp_path)


def test_load_sequences_bags_folders_and_csv(tmp_path):
    a = build_seqs('day1_a', 2, seed=1)
    b = build_seqs('day2_b', 3, seed=2)
    c = build_seqs('csv_c', 2, seed=3)
    write_bag(tmp_path / 'bags' / 'day1' / 'day1_a', a)
    write_bag(tmp_path / 'bags' / 'day2' / 'day2_b', b, storage=StoragePlugin.MCAP)
    csv = write_csv(tmp_path / 'c.csv', c)
    assert [p.name for p in find_bags(tmp_path / 'bags')] == ['day1_a', 'day2_b']
    got = load_sequences([str(csv), str(tmp_path / 'bags')])
    assert [q.key for q in got] == [q.key for q in c + a + b]
    for g, r in zip(got, c + a + b):
        _assert_same(g, r)
    # a bag folder given directly
    assert [q.key for q in load_sequences([tmp_path / 'bags' / 'day1' / 'day1_a'])] == \
        [q.key for q in a]


def test_load_sequences_refuses_duplicates_and_bad_inputs(tmp_path):
    a = build_seqs('dup', 2)
    bag = write_bag(tmp_path / 'dup', a)
    csv = write_csv(tmp_path / 'dup.csv', a[1:])
    with pytest.raises(ValueError, match=r"build 'dup' layer 1 appears twice: in .*dup and in "
                                         r'.*dup\.csv'):
        load_sequences([bag, csv])
    with pytest.raises(ValueError, match='does not exist'):
        load_sequences([tmp_path / 'nothing'])
    (tmp_path / 'empty').mkdir()
    with pytest.raises(ValueError, match='no rosbag2 bag'):
        load_sequences([tmp_path / 'empty'])
    (tmp_path / 'x.txt').write_text('hello')
    with pytest.raises(ValueError, match='expected a .csv file'):
        load_sequences([tmp_path / 'x.txt'])
    with pytest.raises(ValueError, match='no inputs'):
        load_sequences([])

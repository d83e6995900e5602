"""Offline evaluation (waam_tools.report) of small synthetic build bags.

The bags are written directly with rosbags, as another tool would, with height, width and
temperature profiles whose SDs are known by hand.
"""
import argparse
import logging
import math
import os
import shutil
import sys

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import get_types_from_msg, get_typestore, Stores

# Source checkout: make the package importable without an install.
PKG_ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), '..'))
sys.path.insert(0, PKG_ROOT)

from waam_common.bag_types import waam_typestore  # noqa: E402
from waam_tools.report.bags import BagError, load_build  # noqa: E402
from waam_tools.report.evaluate import add_evaluate_parser, evaluate, \
    write_report  # noqa: E402

L = 0.020                                          # m, wall length
S_MM = np.array([1.0, 3.0, 6.0, 8.0, 12.0, 14.0, 17.0, 19.0])   # inner (5..15 mm): 6..14
# SDs are taken along the path: each sample weighs half the distance to each neighbour, an
# end sample its one neighbour distance twice: [2, 2.5, 2.5, 3, 3, 2.5, 2.5, 2] mm (20 mm);
# inner [2, 3, 3, 2] mm
# height pattern (x 0.1 mm x (layer + 1)): inner [1, 3, 1, 3] -> SD 1; all eight: the 1s
# weigh 5.5 mm, the 3s 14.5 mm -> mean 2.45, variance (5.5 x 1.45^2 + 14.5 x 0.55^2) / 20
# = 0.7975
H_PAT = np.array([3.0, 3.0, 1.0, 3.0, 1.0, 3.0, 3.0, 3.0])
# width pattern (x 0.1 mm x (layer + 1)): inner [-2, 2, -2, 2] -> SD 2; all: mean 0,
# variance 4 x (2.5 + 3 + 3 + 2.5) / 20 = 2.2
W_PAT = np.array([0.0, 0.0, -2.0, 2.0, -2.0, 2.0, 0.0, 0.0])
# temperature: [100, 100 + 10 (layer + 1)] repeated -> SD 5 (layer + 1) degC
DH = 0.002                                         # m, layer height increment, constant
DH_OFFSET, W_OFFSET = 1e-4, -2e-4                  # m, recorded prediction - measurement


def hand_sds(layer):
    """(height_sd, width_sd, height_sd_ex, width_sd_ex) in m, from the comments above."""
    k = 1e-4 * (layer + 1)
    return math.sqrt(0.7975) * k, math.sqrt(2.2) * k, 1.0 * k, 2.0 * k


def msg(store, msgtype, /, **given):
    """A message of type ``msgtype`` with the fields ``given`` and defaults for the others."""
    fields = {}
    for fname, (node, spec) in store.fielddefs[msgtype][1]:
        if fname in given:
            fields[fname] = given[fname]
        elif node == 1:                              # base type
            typ = spec[0]
            fields[fname] = '' if typ in ('string', 'wstring') else \
                False if typ == 'bool' else 0.0 if typ.startswith('float') else 0
        elif node == 2:                              # nested message
            fields[fname] = msg(store, spec)
        else:                                        # fixed array (3) or sequence (4)
            sub, n = spec
            base = sub[1][0] if sub[0] == 1 else None
            if base in ('float32', 'float64'):
                fields[fname] = np.zeros(n, dtype=base)
            elif base is not None and base not in ('string', 'wstring', 'bool'):
                fields[fname] = np.zeros(n, dtype='uint8' if base in ('byte', 'char')
                                         else base)
            else:
                fields[fname] = [msg(store, sub[1]) if sub[0] == 2 else '' for _ in range(n)]
    return store.types[msgtype](**fields)


def stamp(store, t):
    return msg(store, 'std_msgs/msg/Header',
               stamp=msg(store, 'builtin_interfaces/msg/Time', sec=int(t),
                         nanosec=int(round((t - int(t)) * 1e9))))


def layer_arrays(layer, strategy):
    """The recorded arrays of one layer (travel order) and its hand-computed LayerStats."""
    direction = 1 if layer % 2 == 0 else -1
    order = slice(None) if direction > 0 else slice(None, None, -1)
    k = 1e-4 * (layer + 1)
    s = S_MM[order] * 1e-3
    h = (DH * (layer + 1) + k * H_PAT)[order]
    w = (0.0052 + k * W_PAT)[order]
    n = s.size
    dh = np.full(n, DH)
    closed = strategy != 'baseline'
    arrays = {
        's': s, 'torch_speed': 0.0075 + 0.0005 * np.sin(np.arange(n) + layer),
        'wire_feed_rate': 0.0635 + 0.002 * np.cos(np.arange(n)), 'layer_height': dh,
        'width': w, 'total_height': h,
        'predicted_layer_height': dh + DH_OFFSET if closed else np.full(n, np.nan),
        'predicted_width': w + W_OFFSET if closed else np.full(n, np.nan),
        'target_layer_height': np.full(n, 0.0018), 'target_width': np.full(n, 0.0052),
        'temperature': np.tile([100.0, 100.0 + 10.0 * (layer + 1)], n // 2)}
    hs, ws, hx, wx = hand_sds(layer)
    stats = dict(layer=layer, direction=direction, height_sd=hs, width_sd=ws, height_sd_ex=hx,
                 width_sd_ex=wx, edge_exclusion=0.005, mean_layer_height=DH, mean_width=0.0052,
                 dh_prediction_mae=DH_OFFSET if closed else math.nan,
                 w_prediction_mae=-W_OFFSET if closed else math.nan,
                 temperature_sd=5.0 * (layer + 1), fallback_count=layer % 2)
    return direction, arrays, stats


def write_build(path, strategy, n_layers=2, storage='sqlite3', build_id=None, stats_edit=None,
                extra_topics=()):
    """Write a build bag as the recorder would and return its path.

    Plan, control steps, geometry, temperature, records, model info and diagnostics, in SI
    units; ``stats_edit(layer, stats)`` may falsify the recorded LayerStats.
    """
    store = waam_typestore()
    plugin = StoragePlugin.MCAP if storage == 'mcap' else StoragePlugin.SQLITE3
    with Writer(path, version=Writer.VERSION_LATEST, storage_plugin=plugin) as w:
        c = {t: w.add_connection(t, typ, typestore=store) for t, typ in (
            ('/layer_plan', 'waam_interfaces/msg/LayerPlan'),
            ('/control_step', 'waam_interfaces/msg/ControlStep'),
            ('/bead_geometry', 'waam_interfaces/msg/BeadGeometry'),
            ('/temperature_proxy', 'sensor_msgs/msg/Temperature'),
            ('/layer_record', 'waam_interfaces/msg/LayerRecord'),
            ('/active_model', 'waam_interfaces/msg/ModelInfo'),
            ('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray'),
            ('/clock', 'rosgraph_msgs/msg/Clock')) + tuple(extra_topics)}

        def put(topic, t, msgtype, /, **fields):
            if 'header' in dict(store.fielddefs[msgtype][1]):
                fields['header'] = stamp(store, t)
            m = msg(store, msgtype, **fields)
            w.write(c[topic], int(round(t * 1e9)), store.serialize_cdr(m, msgtype))

        closed = strategy != 'baseline'
        if closed:
            put('/active_model', 0.5, 'waam_interfaces/msg/ModelInfo', version=1,
                parent_version=1, structure='rnn', size=4)
        for i in range(n_layers):
            t0 = 100.0 * i
            direction, a, stats = layer_arrays(i, strategy)
            if stats_edit:
                stats_edit(i, stats)
            version = i + 1 if strategy == 'rnn_adaptive' else int(closed)
            put('/layer_plan', t0 + 1, 'waam_interfaces/msg/LayerPlan',
                build_id=build_id or 'b-' + strategy, strategy=strategy, layer=i,
                n_layers=n_layers, direction=direction, path_length=L, target_width=0.0052,
                active=True)
            for k in range(a['s'].size):
                t = t0 + 2 + 0.1 * k
                put('/control_step', t, 'waam_interfaces/msg/ControlStep', layer=i, period=k,
                    strategy=strategy, s=float(a['s'][k]),
                    input=np.array([a['torch_speed'][k], a['wire_feed_rate'][k]]),
                    target=np.array([0.0018, 0.0052]),
                    predicted=np.array([a['predicted_layer_height'][k],
                                        a['predicted_width'][k]]),
                    fallback_reason='model stale' if (i % 2 and k == 3) else '',
                    model_version=version)
                put('/bead_geometry', t + 0.01, 'waam_interfaces/msg/BeadGeometry', layer=i,
                    direction=direction, s=float(a['s'][k]), layer_height=float(DH),
                    width=float(a['width'][k]), total_height=float(a['total_height'][k]),
                    valid=True, n_profiles=25)
                put('/temperature_proxy', t + 0.02, 'sensor_msgs/msg/Temperature',
                    temperature=float(a['temperature'][k]))
            # invalid measurements and a stray sample of another layer are not statistics
            put('/bead_geometry', t0 + 3, 'waam_interfaces/msg/BeadGeometry', layer=i,
                s=0.01, layer_height=math.nan, width=math.nan, total_height=math.nan,
                valid=False, reason='only 0 of 24 lines readable')
            put('/bead_geometry', t0 + 3.1, 'waam_interfaces/msg/BeadGeometry', layer=99,
                s=0.01, layer_height=1.0, width=1.0, total_height=1.0, valid=True)
            status = msg(store, 'diagnostic_msgs/msg/DiagnosticStatus', level=1,
                         name='profile_processor', message='invalid bead geometry')
            put('/diagnostics', t0 + 3.2, 'diagnostic_msgs/msg/DiagnosticArray',
                status=[status])
            put('/clock', t0 + 3.3, 'rosgraph_msgs/msg/Clock')
            record = {f: np.ascontiguousarray(v, dtype=float) for f, v in a.items()}
            put('/layer_record', t0 + 50, 'waam_interfaces/msg/LayerRecord',
                strategy=strategy, model_version=version,
                stats=msg(store, 'waam_interfaces/msg/LayerStats', **stats), **record)
            if strategy == 'rnn_adaptive':
                put('/active_model', t0 + 60, 'waam_interfaces/msg/ModelInfo',
                    version=i + 2, parent_version=i + 1, structure='rnn', size=4)
    return str(path)


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp('bags')
    return {s: write_build(root / ('%02d-%s' % (i, s)), s)
            for i, s in enumerate(('baseline', 'loglog', 'rnn', 'rnn_adaptive'))}


@pytest.fixture(scope='module')
def models(tmp_path_factory):
    """A small RNN as the original model (its fine-tuned copy is not needed offline)."""
    from waam_model.core.io import save_model
    from waam_model.core.models import make_model
    norm = {'u_mean': [0.0075, 0.0635], 'u_std': [0.002, 0.01],
            'y_mean': [0.0018, 0.0052], 'y_std': [0.0005, 0.0005]}
    path = tmp_path_factory.mktemp('models') / 'rnn4'
    save_model(make_model('rnn', 4, norm=norm, seed=3), path,
               {'created': '2025-01-01T00:00:00+00:00'})
    return str(path) + '.pt'


@pytest.mark.parametrize('storage', ['sqlite3', 'mcap'])
def test_hand_computed_sds(tmp_path, storage):
    """Bags written with rosbags directly are accepted; the SDs are the hand values."""
    a = load_build(write_build(tmp_path / 'a', 'baseline', storage=storage, build_id='wall-a'))
    b = load_build(write_build(tmp_path / 'b', 'rnn', storage=storage))
    assert (a.build_id, a.strategy, [ld.layer for ld in a.layers]) == ('wall-a', 'baseline',
                                                                       [0, 1])
    assert a.n_fallbacks == 1 and b.model_versions == [1] and len(a.diagnostics) == 2
    assert a.layers[0].geometry['s'].size == S_MM.size            # invalid/stray ones left out
    assert a.layers[1].temperature.size == S_MM.size
    rep = evaluate([b, a])
    rows = {r['strategy']: r for r in rep['sd_table']}
    assert [r['strategy'] for r in rep['sd_table']] == ['baseline', 'rnn']
    for row in rows.values():
        mean = [0.5 * (x + y) for x, y in zip(hand_sds(0), hand_sds(1))]
        got = [row[k] for k in ('height_sd', 'width_sd', 'height_sd_ex', 'width_sd_ex')]
        assert got == pytest.approx(mean, rel=1e-9)
        assert row['layers'] == 2
        # the width pattern averages out: every layer's mean width is w* = 5.2 mm
        assert [row['mean_width'], row['last_width']] == pytest.approx([0.0052] * 2, rel=1e-9)
    assert rows['baseline']['height_sd_ex'] == pytest.approx(1.5e-4, rel=1e-9)
    assert [r['temperature_sd'] for r in rep['thermal_table']] == pytest.approx([7.5, 7.5])
    for entry in rep['builds']:
        assert entry['stats_check'] == {'checked': True, 'layers': 2, 'mismatches': []}
        # by edge: all eight samples; 2 mm leaves 3..17 mm, heights [3, 1, 3, 1, 3, 3]
        # weighing [3, 2.5, 3, 3, 2.5, 3] mm: the 1s 5.5 mm, the 3s 11.5 mm -> mean 40/17,
        # variance (5.5 x 23^2 + 11.5 x 11^2) / 17^3 = 4301/4913; 5 mm is the EX value
        by_edge = {r['edge']: r['height_sd'] for r in entry['height_sd_by_edge']}
        assert sorted(by_edge) == [0.0, 0.001, 0.002, 0.003, 0.005]
        assert by_edge[0.0] == pytest.approx(entry['summary']['mean_height_sd'], rel=1e-9)
        assert by_edge[0.002] == pytest.approx(math.sqrt(4301.0 / 4913.0) * 1.5e-4, rel=1e-9)
        assert by_edge[0.005] == pytest.approx(1.5e-4, rel=1e-9)
        layer1 = entry['layers'][1]
        assert layer1['height_sd'] == pytest.approx(hand_sds(1)[0], rel=1e-9)
        assert layer1['fallback_count'] == 1
    rnn = rep['builds'][0]['layers'][0]
    assert rnn['dh_prediction_mae'] == pytest.approx(DH_OFFSET, rel=1e-9)
    assert rnn['w_prediction_mae'] == pytest.approx(-W_OFFSET, rel=1e-9)
    lp = rep['layer_profiles']
    assert lp['build_id'] == 'b-rnn' and [p['layer'] for p in lp['layers']] == [1, 1]
    assert 'layer 21 (index 20) is not in build b-rnn' in lp['layers'][1]['note']
    assert lp['layers'][0]['dh_target_mae'] == pytest.approx(DH - 0.0018, rel=1e-9)
    walls = {w['build_id']: w for w in rep['walls']}
    assert walls['wall-a']['peak_to_valley'] == pytest.approx(4e-4, rel=1e-9)
    # a 20 mm wall has no middle 10 mm from both ends: its end steps are not numbers
    assert all(math.isnan(v) for v in walls['wall-a']['end_steps'])
    assert not rep['model_analysis']['available']
    assert rep['prediction_error']['reason'] == 'no rnn_adaptive build'


def test_mismatch_with_recorded_stats_is_reported(tmp_path):
    def falsify(layer, stats):
        if layer == 1:
            stats['width_sd_ex'] *= 2.0

    rep = evaluate([load_build(write_build(tmp_path / 'x', 'loglog', stats_edit=falsify))])
    mism = rep['builds'][0]['stats_check']['mismatches']
    assert [(m['layer'], m['field']) for m in mism] == [(1, 'width_sd_ex')]
    assert mism[0]['recomputed'] == pytest.approx(hand_sds(1)[3], rel=1e-9)
    assert any('width_sd_ex' in w for w in rep['warnings'])


def test_bad_bags_raise_bag_error(tmp_path, caplog):
    store = waam_typestore()
    # truncated storage files: refused on opening (header/footer gone) or while reading
    for storage, ext, frac in (('sqlite3', 'db3', 0.5), ('sqlite3', 'db3', 0.99),
                               ('mcap', 'mcap', 0.9)):
        trunc = tmp_path / ('trunc-%s-%s' % (storage, frac))
        write_build(trunc, 'baseline', storage=storage)
        data = next(trunc.glob('*.' + ext))
        data.write_bytes(data.read_bytes()[:int(data.stat().st_size * frac)])
        with pytest.raises(BagError, match=r'bag .*%s.*(truncated|corrupt)' % trunc.name):
            load_build(trunc)
    # a foreign type on /layer_record
    with Writer(tmp_path / 'foreign', version=Writer.VERSION_LATEST) as w:
        conn = w.add_connection('/layer_record', 'std_msgs/msg/String', typestore=store)
        w.write(conn, 1, store.serialize_cdr(store.types['std_msgs/msg/String'](data='x'),
                                             'std_msgs/msg/String'))
    with pytest.raises(BagError, match=r'/layer_record carries std_msgs/msg/String'):
        load_build(tmp_path / 'foreign')
    # another (older) LayerRecord schema: no widths, stats without the edge-excluded SDs
    old = get_typestore(Stores.ROS2_JAZZY)
    old.register(get_types_from_msg('uint32 layer\nint8 direction\nfloat64 height_sd\n',
                                    'waam_interfaces/msg/LayerStats'))
    old.register(get_types_from_msg('float64[] s\nfloat64[] layer_height\n'
                                    'waam_interfaces/msg/LayerStats stats\n',
                                    'waam_interfaces/msg/LayerRecord'))
    with Writer(tmp_path / 'schema', version=Writer.VERSION_LATEST) as w:
        conn = w.add_connection('/layer_record', 'waam_interfaces/msg/LayerRecord',
                                typestore=old)
        m = old.types['waam_interfaces/msg/LayerRecord'](
            s=np.zeros(1), layer_height=np.zeros(1),
            stats=old.types['waam_interfaces/msg/LayerStats'](layer=0, direction=1,
                                                              height_sd=0.0))
        w.write(conn, 1, old.serialize_cdr(m, 'waam_interfaces/msg/LayerRecord'))
    with pytest.raises(BagError, match=r'definition in the bag lacks .*width.*stats\.width_sd'):
        load_build(tmp_path / 'schema')
    # none of our topics
    with Writer(tmp_path / 'chatter', version=Writer.VERSION_LATEST) as w:
        conn = w.add_connection('/chatter', 'std_msgs/msg/String', typestore=store)
    with pytest.raises(BagError, match=r'none of the topics of a build.*/chatter'):
        load_build(tmp_path / 'chatter')
    with pytest.raises(BagError, match='not a rosbag2 bag folder'):
        load_build(tmp_path)
    # an unknown extra topic is skipped with a warning
    with caplog.at_level(logging.WARNING, logger='waam_tools.report'):
        build = load_build(write_build(tmp_path / 'extra', 'baseline', extra_topics=[
            ('/vendor/spatter', 'std_msgs/msg/String')]))
    assert len(build.layers) == 2
    assert 'skipping unknown topic /vendor/spatter' in caplog.text
    assert '/clock' not in caplog.text


def test_report_is_deterministic_and_reproducible(tmp_path, bags, models):
    builds = [load_build(p) for p in bags.values()]
    one = write_report(builds, tmp_path / 'one', model_path=models, base_model_path=models)
    two = write_report(builds, tmp_path / 'two', model_path=models, base_model_path=models)
    files = sorted(os.listdir(tmp_path / 'one'))
    assert files == sorted(os.listdir(tmp_path / 'two'))
    assert sorted(one['files']['figures'].values()) == sorted(
        f for f in files if f.endswith('.png'))
    assert len(one['files']['figures']) == 10
    for f in files:
        assert (tmp_path / 'one' / f).read_bytes() == (tmp_path / 'two' / f).read_bytes(), f
    assert one == two
    saved = {f: (tmp_path / 'one' / f).read_bytes() for f in ('report.md', 'report.json')}
    shutil.rmtree(tmp_path / 'one')
    write_report(builds, tmp_path / 'one', model_path=models, base_model_path=models)
    for f, data in saved.items():
        assert (tmp_path / 'one' / f).read_bytes() == data, f
    # model analyses on the RNN build, prediction error on the rnn_adaptive one
    ma, pe = one['model_analysis'], one['prediction_error']
    assert ma['available'] and ma['build_id'] == 'b-rnn'
    assert [r['layer'] for r in ma['state_norm']] == [0, 1]
    assert ma['constant_input']['n_steps'] == 200 and ma['spectral_radius']['layer'] == 1
    assert pe['available'] and pe['build_id'] == 'b-rnn_adaptive'
    assert [r['model_version'] for r in pe['layers']] == [1, 2]
    assert pe['adapted_layers'] == 1   # layer 1 was printed with the fine-tuned version 2
    tuned = pe['layers'][1]
    assert pe['adapted_better_share']['dh'] == float(
        tuned['adapted_dh_mae'] < tuned['original_dh_mae'])
    from waam_model.core.fastpath import OnlinePredictor
    from waam_model.core.io import load_model
    predictor = OnlinePredictor.from_model(load_model(models)[0])
    for row in pe['layers']:
        _, a, _ = layer_arrays(row['layer'], 'rnn_adaptive')
        yhat = predictor.simulate(np.column_stack([a['torch_speed'], a['wire_feed_rate']]))
        assert row['original_dh_mae'] == pytest.approx(
            np.mean(np.abs(yhat[:, 0] - a['layer_height'])), rel=1e-9)
        assert row['original_w_mae'] == pytest.approx(
            np.mean(np.abs(yhat[:, 1] - a['width'])), rel=1e-9)
        assert row['adapted_dh_mae'] == pytest.approx(DH_OFFSET, rel=1e-9)
        assert row['adapted_w_mae'] == pytest.approx(-W_OFFSET, rel=1e-9)
    md = saved['report.md'].decode()
    for text in ('| Baseline', '| RNN-Adaptive', '0.150', 'state norm', 'spectral radius',
                 '![walls](walls.png)', 'Prediction error of the original', '## Wall ends',
                 '![wall ends](wall_ends.png)'):
        assert text in md, text
    assert b'Software' not in (tmp_path / 'two' / 'walls.png').read_bytes()
    assert (tmp_path / 'two' / 'wall_ends.png').read_bytes().startswith(b'\x89PNG')


def test_cli(tmp_path, bags, capsys):
    parser = argparse.ArgumentParser(prog='waam')
    add_evaluate_parser(parser.add_subparsers(dest='job'))
    folder = os.path.dirname(bags['baseline'])
    args = parser.parse_args(['evaluate', folder, '--out', str(tmp_path / 'rep'),
                              '--json', str(tmp_path / 'r.json')])
    assert args.func(args) == 0
    out = capsys.readouterr()
    assert '| Log-log' in out.out and 'height (EX) [mm]' in out.out
    assert (tmp_path / 'r.json').read_bytes() == (tmp_path / 'rep' / 'report.json').read_bytes()
    assert 'Not evaluated: no model given' in (tmp_path / 'rep' / 'report.md').read_text()
    (tmp_path / 'empty').mkdir()
    for bad in (str(tmp_path / 'empty'), str(tmp_path / 'missing')):
        args = parser.parse_args(['evaluate', bad, '--out', str(tmp_path / 'x')])
        assert args.func(args) == 1
        assert 'waam evaluate: ' in capsys.readouterr().err
    args = parser.parse_args(['evaluate', bags['rnn'], '--out', str(tmp_path / 'y'),
                              '--model', str(tmp_path / 'nomodel.pt')])
    assert args.func(args) == 1
    assert 'nomodel' in capsys.readouterr().err


def test_build_summary_reports_the_width_level_the_sds_miss():
    """Three layers of uniform width 5.2, 6.0 and 7.8 mm: every width SD is 0, the mean
    width is 6.333 mm and the last layer's 7.8 mm."""
    from waam_controller.core.stats import build_summary, layer_statistics
    s = np.linspace(0.0, L, 21)
    layers = [layer_statistics(i, 1, L, s, np.full(s.size, 0.002 * (i + 1)),
                               np.full(s.size, w)) for i, w in enumerate((0.0052, 0.006, 0.0078))]
    out = build_summary(layers)
    assert out['mean_width_sd'] < 1e-15 and out['layers'] == 3
    assert out['mean_width'] == pytest.approx(0.019 / 3, rel=1e-12)
    assert out['last_width'] == pytest.approx(0.0078, rel=1e-12)
    assert math.isnan(build_summary([])['last_width'])

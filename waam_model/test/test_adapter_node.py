"""model_adapter through its real topic and service: hostile layer records are refused
with a reason, nothing is saved or announced, and the node answers the next request."""
import math

import numpy as np
import pytest

pytest.importorskip('rclpy')
from waam_common import qos  # noqa: E402
from waam_interfaces.msg import LayerRecord, LayerStats, ModelInfo  # noqa: E402
from waam_interfaces.srv import FineTune  # noqa: E402
from waam_model.model_adapter import ModelAdapter  # noqa: E402

N = 140  # 0.1 s periods at 7.5 mm/s: 105 mm


def _record(layer=0, **arrays):
    s = 0.00075 * np.arange(1, N + 1)
    base = dict(s=s, torch_speed=np.full(N, 0.0075), wire_feed_rate=np.full(N, 0.0635),
                layer_height=np.full(N, 0.0018), width=np.full(N, 0.0052),
                total_height=np.full(N, 0.0018), predicted_layer_height=np.full(N, 0.0018),
                predicted_width=np.full(N, 0.0052), target_layer_height=np.full(N, 0.0018),
                target_width=np.full(N, 0.0052), temperature=np.full(N, 300.0))
    base.update(arrays)
    return LayerRecord(build_id='t', strategy='rnn_adaptive', model_version=1,
                       stats=LayerStats(layer=layer, direction=1),
                       **{k: [float(x) for x in v] for k, v in base.items()})


@pytest.fixture
def rig(ros, tmp_path):
    node = ros.make(ModelAdapter, {'use_sim_time': False, 'version_dir': str(tmp_path / 'v')})
    fake = ros.fake()
    pub = fake.create_publisher(LayerRecord, 'layer_record', qos.RECORD)
    updates = []
    fake.create_subscription(ModelInfo, 'model_update', updates.append, qos.LATCHED)
    client = fake.create_client(FineTune, 'fine_tune')
    assert ros.spin_until(lambda: client.service_is_ready()
                          and pub.get_subscription_count() > 0, 10.0)
    return ros, node, pub, client, updates, tmp_path / 'v'


def _ask(ros, client, layer=0, **kw):
    fut = client.call_async(FineTune.Request(layer=layer, activate=True, **kw))
    assert ros.spin_until(fut.done, 30.0)
    return fut.result()


@pytest.mark.parametrize('arrays, word', [
    ({'width': np.full(N - 3, 0.005)}, 'differ'),
    ({'torch_speed': np.full(N, -0.0075)}, 'v_T'),
    ({'wire_feed_rate': np.full(N, 1e-300)}, 'v_W'),
    ({'layer_height': np.full(N, -1.0)}, 'dh'),
    ({'layer_height': np.full(N, 1e300)}, 'dh'),
    ({'width': np.full(N, math.inf)}, 'w'),
    ({'s': np.linspace(0.0, 0.11, 50001)}, 'more than'),
])
def test_hostile_record_is_refused_on_arrival_and_poisons_nothing(rig, arrays, word):
    ros, node, pub, client, updates, vdir = rig
    pub.publish(_record())                       # layer 0, good
    assert ros.spin_until(lambda: 0 in node.records, 5.0)
    pub.publish(_record(layer=1, **arrays))      # layer 1, hostile
    assert ros.spin_until(lambda: node.refused_records == 1, 5.0)
    assert 1 not in node.records
    res = _ask(ros, client, layer=1)
    assert not res.accepted and 'no layer record for layer 1' in res.message
    assert res.version == res.previous_version
    ros.spin_for(0.2)
    assert not updates and not (vdir.exists() and any(vdir.iterdir()))
    # the good record is still usable: the fine-tuning runs (accepted or not on its merits)
    res = _ask(ros, client, layer=0, epochs=2)
    assert 'impossible' not in res.message and res.message


def test_non_finite_regularisation_is_refused(rig):
    ros, node, pub, client, updates, _ = rig
    pub.publish(_record())
    assert ros.spin_until(lambda: 0 in node.records, 5.0)
    res = _ask(ros, client, regularisation=math.inf)
    assert not res.accepted and 'regularisation' in res.message and not updates

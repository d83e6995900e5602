"""A bag written directly with rosbags (as another tool would) replays through our nodes on
its own clock: the prediction node, started with use_sim_time, predicts again for every
recorded control period. Unknown types are skipped with a warning, broken bags refused."""
import os
import sys
import threading
import time

import pytest

rclpy = pytest.importorskip('rclpy')
from rclpy.node import Node  # noqa: E402
from rosbags.rosbag2 import Writer  # noqa: E402
from rosbags.typesys import get_types_from_msg  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, 'helpers'))
from procs import Proc, ros_env  # noqa: E402
from test_executables import _command  # noqa: E402

from conftest import next_domain_id  # noqa: E402
from waam_common import qos  # noqa: E402
from waam_common.bag_types import waam_typestore  # noqa: E402
from waam_tools.replay import (  # noqa: E402
    BagError, DEFAULT_NAMESPACE, plan_replay, replay, wait_for_subscribers)
from waam_interfaces.msg import ModelPrediction  # noqa: E402

N = 12


def _write_bag(path, with_unknown=False, storage=None):
    store = waam_typestore()
    if with_unknown:
        store.register(get_types_from_msg('float64 x\n', 'other_msgs/msg/Thing'))
    T = store.types
    Header, Time = T['std_msgs/msg/Header'], T['builtin_interfaces/msg/Time']

    def hdr(t):
        return Header(stamp=Time(sec=int(t), nanosec=int(round((t % 1) * 1e9))), frame_id='')
    extra = {} if storage is None else {'storage_plugin': storage}
    with Writer(path, version=Writer.VERSION_LATEST, **extra) as w:
        feed = w.add_connection('/wire_feed_state', 'waam_interfaces/msg/WireFeedState',
                                typestore=store)
        cmd = w.add_connection('/process_command', 'waam_interfaces/msg/ProcessCommand',
                               typestore=store)
        other = w.add_connection('/thing', 'other_msgs/msg/Thing', typestore=store) \
            if with_unknown else None
        for k in range(N):
            t = 100.0 + 0.1 * k
            m = T['waam_interfaces/msg/WireFeedState'](
                header=hdr(t), layer=0, period=k, commanded=0.06, applied=0.06, clipped=False,
                arc_on=True)
            w.write(feed, int(t * 1e9), store.serialize_cdr(m, feed.msgtype))
            c = T['waam_interfaces/msg/ProcessCommand'](
                header=hdr(t), torch_speed=0.007, wire_feed_rate=0.06, arc_on=True, layer=0,
                direction=1, period=k, mode=0)
            w.write(cmd, int(t * 1e9) + 1000, store.serialize_cdr(c, cmd.msgtype))
            if other is not None:
                w.write(other, int(t * 1e9) + 2000,
                        store.serialize_cdr(T['other_msgs/msg/Thing'](x=1.0), other.msgtype))


@pytest.fixture
def model_path(tmp_path):
    from waam_model.core.io import save_model
    from waam_model.core.models import make_model
    return str(save_model(make_model('rnn', 4, seed=1), str(tmp_path / 'm'), {'version': 3}))


def test_foreign_bag_replays_through_the_prediction_node(tmp_path, model_path):
    """Played under the replay's own namespace (the default of `waam replay`) into a
    prediction node started in it; a probe on the recorded names hears nothing."""
    bag = str(tmp_path / 'foreign')
    _write_bag(bag, with_unknown=True)
    domain = next_domain_id()
    ns = DEFAULT_NAMESPACE
    proc = Proc(_command('waam_model', 'rnn_prediction',
                         ['-p', 'model_path:=' + model_path, '-r', '__ns:=' + ns,
                          '-r', '/clock:=%s/clock' % ns]),
                domain, str(tmp_path / 'pred.log'))
    assert proc.wait_for('ready', 60.0), proc.output()
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = Node('replay_probe', context=ctx, namespace=ns)
    got, root = [], []
    sub = node.create_subscription(ModelPrediction, 'prediction', got.append, qos.CONTROL)
    # what a graph on the recorded names would receive: nothing
    node.create_subscription(type(_feed_state()), '/wire_feed_state', root.append,
                             qos.RELIABLE_SENSOR)
    ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    # The predictions are volatile: the probe must have matched the node's publisher
    # before the replay makes it publish (the replay itself waits for the node's
    # subscriptions).
    end = time.monotonic() + 30.0
    while sub.get_publisher_count() < 1 and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.05)
    assert sub.get_publisher_count() >= 1, proc.output()
    logs = []
    old = os.environ.get('ROS_DOMAIN_ID')
    os.environ.update(ros_env(domain))
    try:
        t = threading.Thread(target=lambda: logs.append(
            replay(bag, rate=2.0, start_delay=1.5, log=logs.append, namespace=ns)))
        t.start()
        end = time.monotonic() + 30.0
        while t.is_alive() and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        t.join(10.0)
        # the node answers each replayed period; on a loaded machine the last ones late
        end = time.monotonic() + 20.0
        while len(got) < N and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
    finally:
        if old is None:
            os.environ.pop('ROS_DOMAIN_ID', None)
        else:
            os.environ['ROS_DOMAIN_ID'] = old
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        status = proc.interrupt()
    assert any('skipping /thing' in str(x) for x in logs), logs
    assert logs[-1] == 2 * N  # every known message published
    assert [p.period for p in got] == list(range(N)), [p.period for p in got]
    assert all(p.valid and p.model_version == 3 for p in got)
    assert got[0].header.stamp.sec == 100
    assert root == []
    assert status == 0


def _feed_state():
    from waam_interfaces.msg import WireFeedState
    return WireFeedState()


def test_waam_replay_plays_under_its_own_namespace_unless_told():
    from waam_tools.cli import make_parser
    parser = make_parser()
    assert parser.parse_args(['replay', 'b']).namespace == DEFAULT_NAMESPACE == '/replay'
    assert parser.parse_args(['replay', 'b', '--namespace', '/']).namespace == '/'
    args = parser.parse_args(['replay', 'b', '--namespace', '1bad'])
    assert args.func(args) == 2


class _Pub:
    """Stands in for an rclpy publisher: matched after `after` polls."""

    def __init__(self, after):
        self.after, self.polls = after, 0

    def get_subscription_count(self):
        self.polls += 1
        return 1 if self.after is not None and self.polls > self.after else 0


def test_replay_waits_for_subscribers_then_gives_up_naming_the_topic():
    logs = []
    t0 = time.monotonic()
    missing = wait_for_subscribers({'/a': _Pub(3), '/b': _Pub(5)}, 0.0, 5.0,
                                   logs.append, poll=0.01)
    assert missing == [] and logs == []
    assert time.monotonic() - t0 < 4.0     # returned once matched, not at the timeout
    pubs = {'/a': _Pub(0), '/never': _Pub(None)}
    missing = wait_for_subscribers(pubs, 0.0, 0.3, logs.append, poll=0.01)
    assert missing == ['/never']
    assert len(logs) == 1 and '/never' in logs[0] and '/a' not in logs[0]
    # the start delay is kept even when everything matched at once
    t0 = time.monotonic()
    wait_for_subscribers({'/a': _Pub(0)}, 0.3, 5.0, logs.append, poll=0.01)
    assert time.monotonic() - t0 >= 0.3


def test_broken_bags_are_refused(tmp_path):
    with pytest.raises(BagError, match='cannot open bag'):
        plan_replay(str(tmp_path / 'nothing-here'))
    bag = str(tmp_path / 'trunc')
    _write_bag(bag)
    db = [f for f in os.listdir(bag) if f.endswith('.db3')][0]
    with open(os.path.join(bag, db), 'r+b') as f:
        f.truncate(1000)
    with pytest.raises(BagError, match='cannot open bag'):
        plan_replay(bag)
    # an mcap cut short (a recorder killed before it wrote the summary and footer)
    from rosbags.rosbag2 import StoragePlugin
    bag = str(tmp_path / 'trunc-mcap')
    _write_bag(bag, storage=StoragePlugin.MCAP)
    mcap = os.path.join(bag, [f for f in os.listdir(bag) if f.endswith('.mcap')][0])
    with open(mcap, 'r+b') as f:
        f.truncate(os.path.getsize(mcap) // 2)
    with pytest.raises(BagError, match='cannot open bag'):
        plan_replay(bag)


def test_replay_into_a_graph_with_a_build_running_is_refused_unless_told(tmp_path,
                                                                        monkeypatch):
    """A sequencer's latched plan says a build runs: the replay refuses to play into it
    (it would drive the live cell with old data) and names the build; --into-live plays."""
    from waam_interfaces.msg import LayerPlan
    from waam_tools.replay import LiveBuildError
    bag = str(tmp_path / 'old')
    _write_bag(bag)
    domain = next_domain_id()
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = Node('build_sequencer', context=ctx)
    plan = node.create_publisher(LayerPlan, 'layer_plan', qos.LATCHED)
    plan.publish(LayerPlan(build_id='live-1', layer=3, active=True))
    for key in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE'):   # restored after
        monkeypatch.setenv(key, ros_env(domain)[key])
    ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    stop = threading.Event()
    spinner = threading.Thread(target=lambda: [ex.spin_once(timeout_sec=0.05)
                                               for _ in iter(stop.is_set, True)])
    spinner.start()
    try:
        with pytest.raises(LiveBuildError, match='build live-1 is running'):
            replay(bag, rate=50.0, start_delay=0.0, match_timeout=0.0, log=lambda *_: None)
        assert replay(bag, rate=50.0, start_delay=0.0, match_timeout=0.0,
                      log=lambda *_: None, into_live=True) == 2 * N
        plan.publish(LayerPlan(build_id='live-1', active=False))   # the build ended
        assert replay(bag, rate=50.0, start_delay=0.0, match_timeout=0.0,
                      log=lambda *_: None) == 2 * N
    finally:
        stop.set()
        spinner.join(5.0)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)

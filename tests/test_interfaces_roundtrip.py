"""Every message, service and action type of waam_interfaces round-trips between two
processes over DDS with its field values intact."""
import importlib
import os
import random
import sys
import time
import zlib

import pytest

rclpy = pytest.importorskip('rclpy')
from rclpy.action import ActionClient  # noqa: E402
from rclpy.node import Node  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, 'helpers'))
from echo_server import seed_of  # noqa: E402
from filler import fill  # noqa: E402
from procs import Proc  # noqa: E402


def _names(kind):
    from ament_index_python.packages import get_package_share_directory
    folder = os.path.join(get_package_share_directory('waam_interfaces'), kind)
    ext = '.' + kind
    return sorted(f[:-len(ext)] for f in os.listdir(folder) if f.endswith(ext))


MSGS, SRVS, ACTIONS = _names('msg'), _names('srv'), _names('action')


def test_interface_set_is_complete():
    for name in ('ProcessCommand', 'LineProfile', 'BeadGeometry', 'ModelPrediction',
                 'LayerRecord', 'TorchState', 'WireFeedState'):
        assert name in MSGS
    assert SRVS == ['FineTune'] and ACTIONS == ['BuildPart']


@pytest.fixture(scope='module')
def echo(tmp_path_factory):
    from conftest import next_domain_id
    domain = next_domain_id()
    log = str(tmp_path_factory.mktemp('echo') / 'echo.log')
    proc = Proc([sys.executable, os.path.join(HERE, 'helpers', 'echo_server.py'),
                 ','.join(MSGS), ','.join(SRVS), ','.join(ACTIONS)], domain, log)
    assert proc.wait_for('ready', 30.0), proc.output()
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = Node('roundtrip_test', context=ctx)
    executor = rclpy.executors.SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    yield node, executor
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    assert proc.interrupt() == 0


def _spin_until(executor, predicate, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end and not predicate():
        executor.spin_once(timeout_sec=0.05)
    return predicate()


@pytest.mark.parametrize('name', MSGS)
def test_message_round_trip(echo, name):
    node, executor = echo
    t = getattr(importlib.import_module('waam_interfaces.msg'), name)
    sent = fill(t(), random.Random(zlib.crc32(name.encode())))
    got = []
    sub = node.create_subscription(t, 'echo_out/' + name, got.append, 10)
    pub = node.create_publisher(t, 'echo_in/' + name, 10)
    try:
        assert _spin_until(executor, lambda: pub.get_subscription_count() > 0
                           and sub.get_publisher_count() > 0, 20.0)
        deadline = time.monotonic() + 20.0
        while not got and time.monotonic() < deadline:
            pub.publish(sent)
            _spin_until(executor, lambda: bool(got), 0.5)
        assert got, 'no echo of %s' % name
        assert got[0] == sent
    finally:
        node.destroy_subscription(sub)
        node.destroy_publisher(pub)


@pytest.mark.parametrize('name', SRVS)
def test_service_round_trip(echo, name):
    node, executor = echo
    t = getattr(importlib.import_module('waam_interfaces.srv'), name)
    request = fill(t.Request(), random.Random(7))
    expected = fill(t.Response(), random.Random(seed_of(request)))
    client = node.create_client(t, 'echo_srv/' + name)
    try:
        assert _spin_until(executor, client.service_is_ready, 20.0)
        future = client.call_async(request)
        assert _spin_until(executor, future.done, 20.0)
        assert future.result() == expected
    finally:
        node.destroy_client(client)


@pytest.mark.parametrize('name', ACTIONS)
def test_action_round_trip(echo, name):
    node, executor = echo
    t = getattr(importlib.import_module('waam_interfaces.action'), name)
    goal = fill(t.Goal(), random.Random(11))
    seed = seed_of(goal)
    client = ActionClient(node, t, 'echo_action/' + name)
    feedback = []
    try:
        assert _spin_until(executor, client.server_is_ready, 20.0)
        future = client.send_goal_async(goal, feedback_callback=lambda m: feedback.append(
            m.feedback))
        assert _spin_until(executor, future.done, 20.0)
        handle = future.result()
        assert handle.accepted
        result = handle.get_result_async()
        assert _spin_until(executor, result.done, 20.0)
        assert result.result().result == fill(t.Result(), random.Random(seed))
        _spin_until(executor, lambda: bool(feedback), 2.0)
        assert feedback and feedback[0] == fill(t.Feedback(), random.Random(seed + 1))
    finally:
        client.destroy()

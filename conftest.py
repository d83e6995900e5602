"""Test isolation shared by every test folder: each pytest run gets DDS domains of its own
and discovery limited to this host, so runs side by side never hear each other."""
import collections
import fcntl
import itertools
import os
import tempfile
import time

import pytest

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
# Domains 1..100 are drawn per pytest run from the process id; each request takes the next
# one that no other run holds: a run holds a lock on each of its last HELD domains (its
# lingering processes may still be on them), so two runs side by side never share one.
_BASE = 1 + (os.getpid() * 7) % 90
_COUNTER = itertools.count()
_LOCKS = os.path.join(tempfile.gettempdir(), 'waam-ros-domains')
HELD = 4
_HELD = collections.deque()


def next_domain_id(wait_s: float = 30.0) -> int:
    """The next domain no other run holds; while every one is held (another run's test of
    this very rule holds them all for a moment), look again for up to `wait_s`."""
    os.makedirs(_LOCKS, exist_ok=True)
    deadline = time.monotonic() + wait_s
    while True:
        for _ in range(100):
            domain = 1 + (_BASE + next(_COUNTER)) % 100
            f = open(os.path.join(_LOCKS, '%d.lock' % domain), 'w')
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                f.close()       # another run is on it
                continue
            _HELD.append(f)
            while len(_HELD) > HELD:
                _HELD.popleft().close()
            return domain
        if time.monotonic() >= deadline:
            raise RuntimeError('no free ROS domain in 1..100 (%s): too many test runs side '
                               'by side' % _LOCKS)
        time.sleep(0.05)


_BASELINE_BUILD = []


@pytest.fixture(scope='module')
def baseline_build(tmp_path_factory):
    """A 2-layer constant-input build through the graph (tests/test_graph_build.run_build:
    dwell 5 s, the shipped parameters), run once per pytest run for every test that reads
    it."""
    if not _BASELINE_BUILD:
        from test_graph_build import run_build
        _BASELINE_BUILD.append(run_build(tmp_path_factory.mktemp('graph'), 'baseline'))
    return _BASELINE_BUILD[0]


@pytest.fixture
def domain_id():
    return next_domain_id()


@pytest.fixture
def ros_context(domain_id):
    """An rclpy Context of its own on a fresh domain (ros2/rclpy test_executor.py style)."""
    rclpy = pytest.importorskip('rclpy')
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    yield ctx
    rclpy.try_shutdown(context=ctx)


class RosHarness:
    """Nodes under test and fake publishers in one executor on a context of its own."""

    def __init__(self, ctx):
        import rclpy
        import rclpy.executors
        self.rclpy = rclpy
        self.ctx = ctx
        self.executor = rclpy.executors.SingleThreadedExecutor(context=ctx)
        self.nodes = []

    def add(self, node):
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def make(self, cls, params=None, **kwargs):
        """Instantiate the real node class with parameter overrides {name: value}."""
        from rclpy.parameter import Parameter
        overrides = [Parameter(k, value=v) for k, v in (params or {}).items()]
        return self.add(cls(context=self.ctx, parameter_overrides=overrides, **kwargs))

    def fake(self, name='fake_io'):
        from rclpy.node import Node
        return self.add(Node(name, context=self.ctx))

    def spin_until(self, predicate, timeout=10.0):
        import time
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return predicate()

    def spin_for(self, seconds):
        import time
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.01)

    def close(self):
        for node in self.nodes:
            self.executor.remove_node(node)
            node.destroy_node()
        self.executor.shutdown()


@pytest.fixture
def ros(ros_context):
    h = RosHarness(ros_context)
    yield h
    h.close()

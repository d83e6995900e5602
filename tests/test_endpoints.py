"""publisher_names: the nodes on a topic by their full names, an endpoint whose node the
graph does not name yet marked as such, and a bounded wait for the name."""
import time
from types import SimpleNamespace

import pytest

rclpy = pytest.importorskip('rclpy')
from std_msgs.msg import Empty  # noqa: E402

from waam_common.endpoints import UNKNOWN, UNNAMED, publisher_names  # noqa: E402
from conftest import next_domain_id  # noqa: E402


class Graph:
    """The two calls publisher_names makes of a node, answering from a script."""

    def __init__(self, answers):
        self.answers = list(answers)
        self.asked = []

    def resolve_topic_name(self, topic):
        return '/ns/' + topic

    def get_publishers_info_by_topic(self, topic):
        self.asked.append(topic)
        names = self.answers.pop(0) if len(self.answers) > 1 else self.answers[0]
        return [SimpleNamespace(node_name=n, node_namespace='/ns') for n in names]


def test_an_unnamed_endpoint_is_marked_without_waiting():
    g = Graph([[UNKNOWN, 'controller'], ['intruder', 'controller']])
    t0 = time.monotonic()
    assert publisher_names(g, 'cmd') == ['/ns/controller', UNNAMED]
    assert time.monotonic() - t0 < 0.5 and g.asked == ['/ns/cmd']


def test_the_wait_ends_when_the_graph_names_the_node():
    g = Graph([[UNKNOWN, 'controller'], [UNKNOWN, 'controller'], ['intruder', 'controller']])
    assert publisher_names(g, 'cmd', wait_s=30.0) == ['/ns/controller', '/ns/intruder']
    assert len(g.asked) == 3


def test_the_wait_is_bounded():
    g = Graph([[UNKNOWN]])
    t0 = time.monotonic()
    assert publisher_names(g, 'cmd', wait_s=0.2) == [UNNAMED]
    assert 0.2 <= time.monotonic() - t0 < 5.0


def test_a_real_publisher_is_named_in_its_namespace():
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=next_domain_id())
    try:
        node = rclpy.create_node('endpoint_probe', namespace='/cell', context=ctx)
        node.create_publisher(Empty, 'ping', 1)
        deadline = time.monotonic() + 30.0
        while node.count_publishers('ping') < 1 and time.monotonic() < deadline:
            time.sleep(0.02)
        assert publisher_names(node, 'ping', wait_s=30.0) == ['/cell/endpoint_probe']
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)

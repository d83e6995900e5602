"""The echo node of `waam bench`'s e2e section: every WireFeedState on ``ping`` goes back
on ``pong`` unchanged (QoS CONTROL, the executor and spin loop of every node of the
graph), so that the cost of one DDS hop between two Python nodes on this machine is
measured beside the boundary -> command path. ``python -m waam_tools.bench.echo``."""
from rclpy.node import Node

from waam_common import qos
from waam_common.node_main import run_node
from waam_interfaces.msg import WireFeedState


class Echo(Node):
    def __init__(self, **kwargs):
        super().__init__('waam_bench_echo', **kwargs)
        self._pub = self.create_publisher(WireFeedState, 'pong', qos.CONTROL)
        self.create_subscription(WireFeedState, 'ping', self._pub.publish, qos.CONTROL)


def main(args=None):
    raise SystemExit(run_node(Echo, args))


if __name__ == '__main__':
    main()

"""A separate process for the interface round-trip test.

Messages: what arrives on `echo_in/<Name>` goes back unchanged on `echo_out/<Name>`.
Services and actions: the answer is filled with random values seeded by the CRC of the
request/goal's field values, so the test can compute the expected answer only if the request
arrived intact, and checks that the answer did too.
"""
import importlib
import random
import sys
import zlib

import rclpy
from rclpy.action import ActionServer
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

sys.path.insert(0, __file__.rsplit('/', 1)[0])
from filler import fill  # noqa: E402


def seed_of(msg) -> int:
    """CRC of the field values (CDR bytes carry undefined padding, so not those)."""
    return zlib.crc32(repr(msg).encode())


def load(kind, name):
    return getattr(importlib.import_module('waam_interfaces.%s' % kind), name)


class Echo(Node):

    def __init__(self, msgs, srvs, actions):
        super().__init__('interface_echo')
        self._pubs = {}
        for name in msgs:
            t = load('msg', name)
            pub = self.create_publisher(t, 'echo_out/' + name, 10)
            self.create_subscription(t, 'echo_in/' + name, lambda m, p=pub: p.publish(m), 10)
        for name in srvs:
            t = load('srv', name)
            self.create_service(t, 'echo_srv/' + name, self._answer)
        self._servers = [ActionServer(self, load('action', name), 'echo_action/' + name,
                                      self._execute) for name in actions]

    def _answer(self, request, response):
        return fill(response, random.Random(seed_of(request)))

    def _execute(self, goal_handle):
        seed = seed_of(goal_handle.request)
        t = type(goal_handle.request)
        action = importlib.import_module(t.__module__)
        base = t.__name__[:-len('_Goal')]
        fb = fill(getattr(action, base + '_Feedback')(), random.Random(seed + 1))
        goal_handle.publish_feedback(fb)
        goal_handle.succeed()
        return fill(getattr(action, base + '_Result')(), random.Random(seed))


def main():
    msgs, srvs, actions = (a.split(',') if a else [] for a in sys.argv[1:4])
    rclpy.init()
    node = Echo(msgs, srvs, actions)
    node.get_logger().info('ready')
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()

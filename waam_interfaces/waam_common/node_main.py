"""The Jazzy main(): init, spin, clean shutdown on SIGINT, clear exit on a bad parameter."""
import sys

import rclpy
from rclpy.executors import ExternalShutdownException

from waam_common.params import ParameterError


def run_node(factory, args=None, executor=None) -> int:
    """Create the node with `factory()`, spin it, and return the process exit status.

    A ParameterError (bad YAML or command-line value) stops the node before it spins, with
    the message on stderr and exit status 2.
    """
    rclpy.init(args=args)
    node = None
    try:
        node = factory()
        node.get_logger().info('ready')
        if executor is None:
            rclpy.spin(node)
        else:
            executor.add_node(node)
            executor.spin()
    except ParameterError as err:
        print('[ERROR] %s' % err, file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0

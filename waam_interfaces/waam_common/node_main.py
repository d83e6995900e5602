"""The Jazzy main(): init, spin, clean shutdown on SIGINT, clear exit on a bad parameter."""
import sys

import rclpy
from rclpy.executors import ExternalShutdownException

from waam_common.params import ParameterError


def run_node(factory, args=None, executor_factory=None) -> int:
    """Create the node with `factory()`, spin it, and return the process exit status.

    A ParameterError (bad YAML or command-line value) stops the node before it spins, with
    the message on stderr and exit status 2.
    """
    rclpy.init(args=args)
    node = None
    try:
        node = factory()
        node.get_logger().info('ready')
        if executor_factory is None:
            rclpy.spin(node)
        else:
            executor = executor_factory()
            executor.add_node(node)
            executor.spin()
    except ParameterError as err:
        print('[ERROR] %s' % err, file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        # A message taken while SIGINT shuts the context down fails to convert; only a
        # failure while the context is still up is a real error.
        if rclpy.ok():
            raise
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0

"""The Jazzy main(): init, spin, clean shutdown on SIGINT, clear exit on a bad parameter."""
import sys
import time
from typing import Optional

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

from waam_common.params import ParameterError

#: s, longest wait for a shutdown in progress to show in rclpy.ok()
SHUTDOWN_GRACE_S = 2.0


def shutting_down(ok=rclpy.ok, grace: Optional[float] = None, poll: float = 0.01) -> bool:
    """True if the context is shut down now or within `grace` seconds (default
    SHUTDOWN_GRACE_S).

    rclpy shuts the contexts down on SIGINT in a thread of its own, and rcl shuts the
    middleware down before it marks the context invalid: in between, a publish or a take
    fails with an RCLError while rclpy.ok() still answers True. An error raised by a
    shutdown in progress is told from a real one by waiting for the context to follow.
    """
    end = time.monotonic() + (SHUTDOWN_GRACE_S if grace is None else grace)
    while ok():
        if time.monotonic() >= end:
            return False
        time.sleep(poll)
    return True


def run_node(factory, args=None, executor_factory=None) -> int:
    """Create the node with `factory()`, spin it, and return the process exit status.

    A node that hosts others in its process lists them in a `children` attribute: they
    are spun in the same executor and destroyed before it. A ParameterError (bad YAML or
    command-line value) stops the node before it spins, with the message on stderr and
    exit status 2.
    """
    rclpy.init(args=args)
    node = None
    try:
        node = factory()
        nodes = [node] + list(getattr(node, 'children', ()))
        node.get_logger().info('ready')
        if executor_factory is None and len(nodes) == 1:
            rclpy.spin(node)
        else:
            executor = (executor_factory or SingleThreadedExecutor)()
            for n in nodes:
                executor.add_node(n)
            executor.spin()
    except ParameterError as err:
        print('[ERROR] %s' % err, file=sys.stderr, flush=True)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except RuntimeError:
        # SIGINT shuts the context down while a callback takes a message or a timer
        # publishes (rclpy's RCLError, "the publisher's context is invalid"): only a
        # failure while the context stays up is a real error.
        if not shutting_down():
            raise
    finally:
        if node is not None:
            for n in list(getattr(node, 'children', ())) + [node]:
                n.destroy_node()
        try:
            rclpy.try_shutdown()
        except RuntimeError:
            # rclpy's SIGINT thread and this one both found the context up and both
            # called rcl_shutdown ("rcl_shutdown already called", ros2/rclpy#1352)
            if not shutting_down():
                raise
    return 0

"""run_node, the main() of every node: a RuntimeError raised by a shutdown in progress
ends the node cleanly (status 0); the same error while the context stays up is raised."""
import threading

import pytest

rclpy = pytest.importorskip('rclpy')
from rclpy.node import Node  # noqa: E402

from waam_common import node_main  # noqa: E402
from waam_common.node_main import run_node, shutting_down  # noqa: E402


def test_shutting_down_waits_for_the_context_to_follow():
    answers = iter([True, True, True, False])
    calls = []

    def ok():
        calls.append(1)
        return next(answers)
    assert shutting_down(ok, grace=30.0)
    assert len(calls) == 4          # returned when the context followed, not at the grace
    assert not shutting_down(lambda: True, grace=0.2)
    assert shutting_down(lambda: False, grace=0.0)


class Failing(Node):
    """Raises a RuntimeError from its first timer callback; with `shutdown_after`, a
    thread shuts the context down that many seconds later (rclpy's SIGINT thread)."""

    def __init__(self, shutdown_after=None, on_tick=None):
        super().__init__('run_node_probe')
        self.shutdown_after = shutdown_after
        self.on_tick = on_tick
        self.create_timer(0.05, self._tick)

    def _tick(self):
        if self.on_tick is not None:
            self.on_tick()
            return
        if self.shutdown_after is not None:
            threading.Timer(self.shutdown_after, rclpy.try_shutdown).start()
        raise RuntimeError('publish failed: context is shutting down')


def test_error_during_a_shutdown_in_progress_ends_cleanly():
    assert run_node(lambda: Failing(shutdown_after=0.3), args=[]) == 0
    assert not rclpy.ok()


def test_error_while_the_context_stays_up_is_raised(monkeypatch):
    monkeypatch.setattr(node_main, 'SHUTDOWN_GRACE_S', 0.3)
    with pytest.raises(RuntimeError, match='context is shutting down'):
        run_node(Failing, args=[])
    assert not rclpy.ok()   # torn down all the same


def test_shutdown_raced_by_the_signal_thread_ends_cleanly(monkeypatch):
    """rclpy's SIGINT thread shuts the context down while run_node's own try_shutdown
    does: the loser gets "rcl_shutdown already called" (ros2/rclpy#1352)."""
    real = rclpy.try_shutdown

    def raced():
        real()
        raise RuntimeError('failed to shutdown: rcl_shutdown already called on the given '
                           'context')
    monkeypatch.setattr(node_main.rclpy, 'try_shutdown', raced)
    assert run_node(lambda: Failing(on_tick=real), args=[]) == 0
    assert not rclpy.ok()

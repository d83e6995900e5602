"""Take the messages already queued on a subscription inside its callback.

An rclpy executor runs one callback per executor round, and each round rebuilds the wait
set of every entity of the node in Python: for a stream that arrives in bursts (the 25
laser lines of one control period) the rounds cost more than the work on the lines.
:func:`take_queued` takes the next queued message of a subscription the way the executor
does (``Subscription.handle.take_message``), so a callback can work off a whole burst in one
round. Messages are taken in arrival order, none is lost or seen twice.
"""
from typing import Any, Iterator, Optional

from rclpy.subscription import Subscription


def take_queued(sub: Subscription) -> Optional[Any]:
    """The next message queued on `sub`, or None when its queue is empty."""
    with sub.handle:
        info = sub.handle.take_message(sub.msg_type, sub.raw)
    return None if info is None else info[0]


def drain(sub: Subscription, limit: int) -> Iterator[Any]:
    """Yield up to `limit` messages already queued on `sub` (stops at the first empty take)."""
    for _ in range(limit):
        msg = take_queued(sub)
        if msg is None:
            return
        yield msg

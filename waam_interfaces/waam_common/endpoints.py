"""Who publishes on a topic, as the graph shows it.

DDS discovers a new endpoint before the ROS layer tells which node owns it; for that
moment rmw names it `_NODE_NAME_UNKNOWN_`. `publisher_names` can wait a bounded time for
the names (never on a path that turns the arc off) and marks a still-unnamed one."""
import time

UNKNOWN = '_NODE_NAME_UNKNOWN_'
UNNAMED = 'a node not yet named'


def publisher_names(node, topic: str, wait_s: float = 0.0) -> list:
    """Sorted fully qualified names of the nodes publishing on `topic` (resolved as
    `node` resolves it), waiting up to `wait_s` s of wall time for unnamed ones."""
    resolved = node.resolve_topic_name(topic)
    deadline = time.monotonic() + wait_s
    while True:
        infos = node.get_publishers_info_by_topic(resolved)
        unnamed = any(i.node_name == UNKNOWN for i in infos)
        if not unnamed or time.monotonic() >= deadline:
            break
        time.sleep(0.02)
    return sorted(UNNAMED if i.node_name == UNKNOWN else
                  '%s/%s' % (i.node_namespace.rstrip('/'), i.node_name) for i in infos)

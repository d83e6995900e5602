"""`waam replay`: play a recorded rosbag2 bag into the graph on its own clock.

Publishes the bag's messages (serialized, unchanged) on their topics at the recorded
pace times `--rate`, with `/clock` driven from the bag's timestamps, so nodes running with
use_sim_time (the prediction node, the controller, ...) run again on recorded data:
open-loop re-prediction with another model, a fine-tuning schedule tried offline. Any
rosbag2 bag with our message types works, including one recorded with `ros2 bag record`
on a real cell. Topics whose type this installation does not know are skipped with a
warning; a bag that cannot be read is refused with a clear error.

By default the bag plays under a namespace of its own (`/replay`: /replay/bead_geometry,
/replay/clock), so a replay never reaches a live graph by mistake: run the nodes it feeds
in that namespace (`--ros-args -r __ns:=/replay -r /clock:=/replay/clock`), or pass
`--namespace /` to play on the recorded names.
"""
import importlib
import sys
import time


from waam_common.bags import open_bag, READ_ERRORS

# Not replayed by default: the clock is regenerated, and these are the graph's own (also
# under a namespace: /cellA/clock).
DEFAULT_EXCLUDE = ('/clock', '/rosout', '/parameter_events')


#: the namespace `waam replay` plays under unless told otherwise
DEFAULT_NAMESPACE = '/replay'


def replay_namespace(namespace: str) -> str:
    """'' for the recorded names ('' or '/'), else the absolute namespace; ValueError
    naming what is allowed."""
    from waam_tools.graph import check_namespace
    return '' if namespace in ('', '/') else check_namespace(namespace)


class BagError(ValueError):
    """The bag cannot be replayed (missing, truncated, no messages)."""


def message_class(type_name: str):
    pkg, kind, name = type_name.split('/')
    return getattr(importlib.import_module('%s.%s' % (pkg, kind)), name)


def plan_replay(path: str, topics=None, exclude=DEFAULT_EXCLUDE, remaps=None,
                namespace: str = ''):
    """Open the bag; return (reader, {topic: (out_topic, class, type)}, skipped dict);
    `namespace` (absolute, or '') goes in front of every topic not remapped."""
    try:
        reader = open_bag(path)
    except READ_ERRORS as err:
        raise BagError('cannot open bag %s: %s' % (path, err))
    remaps = remaps or {}
    plan, skipped = {}, {}
    for conn in reader.connections:
        name = conn.topic
        if name in plan or name in skipped:
            continue
        if (topics and name not in topics and name.lstrip('/') not in topics) or \
                any(name == e or name.endswith(e) for e in exclude):
            continue
        try:
            cls = message_class(conn.msgtype)
        except (ImportError, AttributeError, ValueError):
            skipped[name] = 'unknown message type %s' % conn.msgtype
            continue
        out = remaps.get(name, remaps.get(name.lstrip('/'), namespace + name))
        plan[name] = (out, cls, conn.msgtype)
    return reader, plan, skipped


def wait_for_subscribers(pubs: dict, start_delay: float, match_timeout: float,
                         log=print, poll: float = 0.05) -> list:
    """Wait at least `start_delay` s, then until every publisher in `pubs` ({topic:
    publisher}) has matched a subscription, for at most `match_timeout` s in all.

    Messages sent before discovery has matched a subscriber are lost for good (volatile
    topics), and discovery takes longer on a loaded machine, so a fixed delay alone drops
    the start of the bag there. Returns the topics still without a subscriber (logged);
    the replay goes on without them.
    """
    t0 = time.monotonic()
    deadline = t0 + max(start_delay, match_timeout)
    while True:
        missing = sorted(t for t, pub in pubs.items() if pub.get_subscription_count() < 1)
        now = time.monotonic()
        if (not missing and now - t0 >= start_delay) or now >= deadline:
            break
        time.sleep(poll)
    if missing:
        log('replay: no subscriber after %.1f s on %s; replaying without one'
            % (time.monotonic() - t0, ', '.join(missing)))
    return missing


class LiveBuildError(RuntimeError):
    """A build is running in the graph the replay would play into."""


#: s to wait for the latched layer plan of a sequencer found in the graph
LIVE_CHECK_S = 3.0


def running_build(node, spin, timeout: float = LIVE_CHECK_S) -> str:
    """The id of the build running in `node`'s graph (its sequencer's latched layer
    plan is active, or the arc is on), '' when none: a replay into it would drive a live
    cell with old data. `spin(dt)` spins the node."""
    from waam_common import qos
    from waam_interfaces.msg import ArcState, LayerPlan
    plans, arcs = [], []
    node.create_subscription(LayerPlan, 'layer_plan', plans.append, qos.LATCHED)
    node.create_subscription(ArcState, 'arc_state', arcs.append, qos.LATCHED)
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        spin(0.05)
        if plans or arcs:
            spin(0.2)       # the other latched topic, matched at about the same time
            break
        if time.monotonic() > end - timeout + 0.5 and \
                not node.count_publishers('layer_plan') and \
                not node.count_publishers('arc_state'):
            break           # no sequencer and no cell in this graph
    if plans and plans[-1].active:
        return plans[-1].build_id or '(no id)'
    if arcs and arcs[-1].arc_on:
        return '(arc on)'
    return ''


ACK_TIMEOUT_S = 5.0   # s, longest wait for the subscribers to acknowledge the last messages


def replay(path: str, rate: float = 1.0, topics=None, remaps=None, loop: bool = False,
           clock: bool = True, start_delay: float = 1.0, log=print,
           match_timeout: float = 10.0, into_live: bool = False,
           namespace: str = '') -> int:
    """Play the bag; returns the number of messages published.

    `namespace` ('' or '/': the recorded names) is put in front of every recorded topic
    and of /clock; a relative `remaps` target resolves under it, an absolute one is
    taken as it is. The check for a running build looks in that namespace.

    Playback starts after `start_delay` s, or later, once every replayed topic has
    matched a subscriber, waiting at most `match_timeout` s for them
    (:func:`wait_for_subscribers`).
    """
    import rclpy
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from waam_common import qos
    from waam_common.stamps import to_stamp
    ns = replay_namespace(namespace)
    reader, plan, skipped = plan_replay(path, topics, remaps=remaps, namespace=ns)
    for name, why in sorted(skipped.items()):
        log('replay: skipping %s (%s)' % (name, why))
    if not plan:
        reader.close()
        raise BagError('bag %s has no topic this installation can replay' % path)
    rclpy.init()
    node = Node('bag_replay', namespace=ns or None)
    if not into_live:
        build = running_build(node, lambda dt: rclpy.spin_once(node, timeout_sec=dt))
        if build:
            reader.close()
            node.destroy_node()
            rclpy.try_shutdown()
            raise LiveBuildError(
                'build %s is running in this graph: a replay would drive it with old data '
                '(pass --into-live to play into it anyway, or run the replay in another '
                'ROS domain or namespace)' % build)
    pubs = {t: node.create_publisher(cls, out, _qos_of(reader, t))
            for t, (out, cls, _) in plan.items()}
    clock_pub = node.create_publisher(Clock, ns + '/clock', qos.CLOCK) if clock else None
    conns = [c for c in reader.connections if c.topic in plan]
    sent = 0
    try:
        wait_for_subscribers({out: pubs[t] for t, (out, _, _) in plan.items()},
                             start_delay, match_timeout, log)
        while True:
            wall0 = bag0 = None
            for conn, stamp, raw in reader.messages(connections=conns):
                if bag0 is None:
                    wall0, bag0 = time.monotonic(), stamp
                due = wall0 + (stamp - bag0) * 1e-9 / rate
                delay = due - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                if clock_pub is not None:
                    clock_pub.publish(Clock(clock=to_stamp(stamp * 1e-9)))
                pubs[conn.topic].publish(bytes(raw))
                sent += 1
            if not loop:
                break
        # a reliable sample not yet acknowledged when its publisher goes is lost: the
        # last messages of the bag would be
        from rclpy.duration import Duration
        for pub in pubs.values():
            if not pub.wait_for_all_acked(Duration(seconds=ACK_TIMEOUT_S)):
                log('replay: %s: not every subscriber acknowledged the last messages '
                    'within %.0f s' % (pub.topic_name, ACK_TIMEOUT_S))
    except KeyboardInterrupt:
        pass
    finally:
        reader.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return sent


def _qos_of(reader, topic):
    """Latched topics stay latched in the replay; the rest reliable, deep enough."""
    from waam_common import qos
    names = ('layer_plan', 'layer_record', 'active_model', 'model_update', 'arc_state')
    return qos.LATCHED if topic.lstrip('/') in names else qos.RELIABLE_SENSOR


def add_replay_parser(sub):
    p = sub.add_parser('replay', help='play a recorded bag into the graph on its own clock')
    p.add_argument('bag', help='rosbag2 bag folder')
    p.add_argument('--rate', type=float, default=1.0, help='playback speed factor')
    p.add_argument('--topics', nargs='*', default=None, help='only these topics')
    p.add_argument('--remap', nargs='*', default=[], metavar='FROM:=TO',
                   help='publish topic FROM as TO')
    p.add_argument('--loop', action='store_true', help='start over at the end')
    p.add_argument('--no-clock', action='store_true', help='do not publish /clock')
    p.add_argument('--match-timeout', type=float, default=10.0,
                   help='s to wait for a subscriber on every replayed topic before playing')
    p.add_argument('--namespace', default=DEFAULT_NAMESPACE,
                   help='namespace put in front of every recorded topic and of /clock '
                   '(default %s; "/": the recorded names, into the graph itself)'
                   % DEFAULT_NAMESPACE)
    p.add_argument('--into-live', action='store_true',
                   help='play even though a build is running in the graph (refused '
                   'without it)')
    p.set_defaults(func=cmd_replay)
    return p


def cmd_replay(args) -> int:
    remaps = {}
    for r in args.remap:
        src, sep, dst = r.partition(':=')
        if not sep or not src or not dst:
            print('waam replay: bad remap %r (FROM:=TO)' % r, file=sys.stderr)
            return 2
        remaps[src] = dst
    if args.rate <= 0:
        print('waam replay: --rate must be > 0', file=sys.stderr)
        return 2
    if not args.match_timeout >= 0:
        print('waam replay: --match-timeout must be >= 0 s', file=sys.stderr)
        return 2
    try:
        ns = replay_namespace(args.namespace)
    except ValueError as err:
        print('waam replay: --namespace: %s' % err, file=sys.stderr)
        return 2
    try:
        n = replay(args.bag, args.rate, args.topics, remaps, args.loop, not args.no_clock,
                   match_timeout=args.match_timeout, into_live=args.into_live,
                   namespace=ns)
    except LiveBuildError as err:
        print('waam replay: %s' % err, file=sys.stderr)
        return 1
    except BagError as err:
        print('waam replay: %s' % err, file=sys.stderr)
        return 1
    print('replayed %d messages from %s%s' % (n, args.bag, ' under %s' % ns if ns else ''))
    return 0

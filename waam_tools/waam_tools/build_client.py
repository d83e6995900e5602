"""The client of the ``build_part`` action: build goals one after the other, with progress.

:func:`run_build_goal` sends the goals of `waam build`, `waam campaign` and `waam experiment`
(:mod:`waam_tools.cli`) and of the short run of `waam bench`'s memory section, printing
one line per finished layer (SDs in mm, wall time in s); :func:`wait_recorder` blocks until
the bag recorder has matched every publisher of the control-path topics. rclpy and the
action types are imported when called.
"""
import math
import sys
import time

MM = 1e3


def _fmt(v, scale=MM, digits=3):
    return '   nan' if v is None or not math.isfinite(v) else ('%.*f' % (digits, v * scale))


def run_build_goal(args, goals=None):
    """Send build_part goals one after the other; return the result dicts (or the single
    result for `waam build`), printing progress. None if the server or a goal failed."""
    import rclpy
    from rclpy.action import ActionClient
    from rclpy.node import Node
    from waam_interfaces.action import BuildPart
    rclpy.init()
    # under the graph's namespace (`--namespace`), where its build_part server is
    from waam_tools.graph import check_namespace
    node = Node('waam_build_client',
                namespace=check_namespace(getattr(args, 'namespace', '') or '') or None)
    client = ActionClient(node, BuildPart, 'build_part')
    try:
        if not client.wait_for_server(timeout_sec=args.startup_timeout):
            print('build_part action server not available', file=sys.stderr)
            return None
        recording = getattr(args, 'bag', None) is not None
        status = RecorderStatus(node) if recording else None
        if recording and not wait_recorder(node, 30.0, status=status):
            print('bag_recorder did not subscribe to the graph in time', file=sys.stderr)
            return None
        base = status.layer_records() if recording else 0
        single = goals is None
        if single:
            goals = [BuildPart.Goal(build_id=args.build_id or '', strategy=args.strategy,
                                    n_layers=args.layers, dwell=args.dwell)]
        results = []
        for goal in goals:
            r = _one_goal(node, client, goal, args)
            if r is None:
                return None
            results.append(r)
        if recording:
            # the last layer record is on its way to the recorder: the graph is stopped
            # once the recorder has counted it (or after RECORDS_WAIT_S)
            n = base + sum(r['layers_done'] for r in results)
            if not _spin_until(node, lambda: status.layer_records() >= n, RECORDS_WAIT_S):
                print('bag_recorder counted %d of the %d layer records after %.0f s'
                      % (status.layer_records() - base, n - base, RECORDS_WAIT_S),
                      file=sys.stderr)
        return results[0] if single else results
    finally:
        if status is not None:
            status.close()
        node.destroy_node()
        rclpy.try_shutdown()


SETTLE_S = 1.0
RECORDS_WAIT_S = 5.0      # s, longest wait for the recorder to count the last layer record
RECORDED = ('/process_command', '/wire_feed_state', '/control_step', '/bead_geometry',
            '/line_profile', '/torch_state', '/prediction')


class RecorderStatus:
    """The recorder's latched `recorder_status`, as last received while `node` is spun."""

    def __init__(self, node):
        from diagnostic_msgs.msg import DiagnosticStatus
        from waam_common import qos
        from waam_controller.bag_recorder import RECORDS_KEY
        self.node, self.state, self._records_key = node, {}, RECORDS_KEY
        self.sub = node.create_subscription(DiagnosticStatus, 'recorder_status', self._on,
                                            qos.LATCHED)

    def _on(self, msg) -> None:
        self.state = {kv.key: kv.value for kv in msg.values}

    def matched_all(self) -> bool:
        """Every control-path topic has a publisher and the recorder matched them all."""
        for topic in RECORDED:
            matched, _, known = self.state.get(topic, '0/0').partition('/')
            if not (matched.isdigit() and known.isdigit()):
                return False
            if int(known) < 1 or int(matched) < int(known):
                return False
        return True

    def layer_records(self) -> int:
        value = self.state.get(self._records_key, '0')
        return int(value) if value.isdigit() else 0

    def close(self) -> None:
        self.node.destroy_subscription(self.sub)


def _spin_until(node, predicate, timeout: float, spin_once=None) -> bool:
    import rclpy
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() >= end:
            return False
        if spin_once is None:
            rclpy.spin_once(node, timeout_sec=0.1)
        else:
            spin_once()
    return True


def wait_recorder(node, timeout: float, spin_once=None, status=None) -> bool:
    """Block until the recorder has matched every publisher of the control-path topics.

    The recorder says so on its latched `recorder_status` (matched/known per topic); the
    graph alone cannot tell whether the middleware has connected a publisher to it yet.
    `spin_once()` spins the executor `node` is in (default: rclpy.spin_once(node));
    `status` a RecorderStatus to use (default: one of its own, for the wait).
    """
    own = status is None
    status = RecorderStatus(node) if own else status
    try:
        if not _spin_until(node, status.matched_all, timeout, spin_once):
            return False
        # The recorder sees its side of each match; the publisher's side (which decides
        # whether it sends) completes moments later and cannot be seen from here: give it
        # a second.
        _spin_until(node, lambda: False, SETTLE_S, spin_once)
        return True
    finally:
        if own:
            status.close()


def _one_goal(node, client, goal, args):
    import rclpy
    t0 = time.monotonic()

    def feedback(msg):
        fb = msg.feedback
        print('%slayer %2d/%d done  height SD %s mm  width SD %s mm  (%.1f s)'
              % (goal.build_id + ' ' if goal.build_id else '', fb.layer + 1, fb.n_layers,
                 _fmt(fb.stats.height_sd), _fmt(fb.stats.width_sd),
                 time.monotonic() - t0), flush=True)
    future = client.send_goal_async(goal, feedback_callback=feedback)
    rclpy.spin_until_future_complete(node, future, timeout_sec=30.0)
    handle = future.result()
    if handle is None or not handle.accepted:
        print('build goal rejected', file=sys.stderr)
        return None
    res_future = handle.get_result_async()
    end = time.monotonic() + args.timeout
    while not res_future.done() and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.1)
    if not res_future.done():
        handle.cancel_goal_async()
        print('build did not finish within %.0f s' % args.timeout, file=sys.stderr)
        return None
    r = res_future.result().result
    fields = [f for f in r.layers[0].get_fields_and_field_types()] if r.layers else []
    return {
        'success': r.success, 'message': r.message, 'layers_done': r.layers_done,
        'build_id': goal.build_id, 'strategy': goal.strategy,
        'wall_time': time.monotonic() - t0,
        'mean_height_sd': r.mean_height_sd, 'mean_width_sd': r.mean_width_sd,
        'mean_height_sd_ex': r.mean_height_sd_ex, 'mean_width_sd_ex': r.mean_width_sd_ex,
        'build_time': r.build_time,
        'layers': [{f: getattr(st, f) for f in fields} for st in r.layers],
    }

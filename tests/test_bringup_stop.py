"""`waam bringup` stops the graph safely whatever stops it: with a client's build running,
the arc goes off and the goal ends with a reason before any node is killed."""
import os
import signal
import sys
import time

import psutil
import pytest

rclpy = pytest.importorskip('rclpy')
from rclpy.action import ActionClient  # noqa: E402
from rclpy.node import Node  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(__file__), 'helpers'))
from procs import alive as proc_alive, Proc  # noqa: E402

pytestmark = pytest.mark.slow


def _node_process(bringup, name):
    for q in psutil.Process(bringup.proc.pid).children(recursive=True):
        try:
            cmd = q.cmdline()
        except psutil.Error:
            continue
        if any(os.path.basename(a) == name for a in cmd[:2]):
            return q
    raise AssertionError('no %s process under bringup' % name)


@pytest.mark.parametrize('stop', ['kill_controller', 'sigint_bringup'])
def test_bringup_turns_the_arc_off_and_ends_the_goal_before_it_kills(domain_id, tmp_path,
                                                                     stop):
    from waam_common import qos
    from waam_interfaces.action import BuildPart
    from waam_interfaces.msg import ArcState, ControlStep
    # the Ctrl-C case starts bringup with SIGINT ignored, as a background job of a script
    # is: waam must take it anyway
    ignore = (lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)) \
        if stop == 'sigint_bringup' else None
    p = Proc([sys.executable, '-m', 'waam_tools.cli', 'bringup', '--out',
              str(tmp_path / 'run')], domain_id, str(tmp_path / 'bringup.log'),
             preexec_fn=ignore)
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    node = Node('bringup_client', context=ctx)
    ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
    ex.add_node(node)

    def spin_until(predicate, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end and not predicate():
            ex.spin_once(timeout_sec=0.05)
        return predicate()
    try:
        assert p.wait_for('node graph up', 120.0), p.output()[-3000:]
        sequencer = _node_process(p, 'build_sequencer')
        arcs, periods = [], []
        node.create_subscription(ArcState, 'arc_state', arcs.append, qos.LATCHED)
        steps = node.create_subscription(ControlStep, 'control_step',
                                         lambda m: periods.append((m.layer, m.period)),
                                         qos.CONTROL)
        client = ActionClient(node, BuildPart, 'build_part')
        assert spin_until(lambda: client.server_is_ready() and arcs
                          and steps.get_publisher_count() > 0, 60.0)
        spin_until(lambda: False, 1.0)   # the publishers' side of the matches completes
        sent = client.send_goal_async(BuildPart.Goal(build_id='stop-' + stop,
                                                     strategy='baseline', n_layers=5,
                                                     dwell=5.0))
        assert spin_until(sent.done, 60.0) and sent.result().accepted
        result = sent.result().get_result_async()
        assert spin_until(lambda: any(layer == 0 and k >= 5 for layer, k in periods), 120.0)
        assert arcs[-1].arc_on
        t0 = time.monotonic()
        if stop == 'kill_controller':
            _node_process(p, 'geometry_controller').kill()
        else:
            os.killpg(p.proc.pid, signal.SIGINT)
        assert spin_until(result.done, 20.0), 'no result:\n' + p.output()[-3000:]
        assert spin_until(lambda: not arcs[-1].arc_on, 10.0), 'the arc stayed on'
        r = result.result()
        assert r.status == 6, r.status          # GoalStatus.STATUS_ABORTED
        assert not r.result.success and r.result.message, r.result.message
        assert 'shutdown' in r.result.message or 'watchdog' in r.result.message, \
            r.result.message
        took = time.monotonic() - t0
        assert took < 10.0, took
        code = p.proc.wait(60.0)
        assert code == (1 if stop == 'kill_controller' else 0), (code, p.output()[-3000:])
        # the sequencer ended on its own, after its goodbye, not by SIGKILL
        assert not proc_alive(sequencer)
        assert 'build_sequencer with status -9' not in p.output()
        assert "'build_sequencer': -9" not in p.output(), p.output()[-3000:]
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        p.close()

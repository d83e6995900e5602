"""An idle graph idles: with no build the sim clock runs at real time (no busy /clock)."""
import os
import sys
import time

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), 'helpers'))
from procs import Proc  # noqa: E402

pytestmark = pytest.mark.slow


def test_idle_graph_publishes_clock_at_real_time(domain_id, tmp_path):
    import psutil
    import rclpy
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock
    from waam_common import qos
    p = Proc([sys.executable, '-m', 'waam_tools.cli', 'bringup', '--out',
              str(tmp_path / 'run')], domain_id, str(tmp_path / 'bringup.log'))
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain_id)
    node = Node('clock_probe', context=ctx)
    ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    stamps = []
    node.create_subscription(Clock, '/clock', lambda m: stamps.append(
        (time.monotonic(), m.clock.sec + m.clock.nanosec * 1e-9)), qos.CLOCK)
    try:
        assert p.wait_for('node graph up', 90.0), p.output()[-3000:]
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        stamps.clear()
        sim = [c for c in psutil.Process(p.proc.pid).children(recursive=True)
               if any('cell_sim' in part for part in c.cmdline())]
        cpu0 = [c.cpu_times() for c in sim]
        end = time.monotonic() + 5.0
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        used = sum((b.user + b.system) - (a.user + a.system)
                   for a, b in zip(cpu0, [c.cpu_times() for c in sim]))
        assert len(stamps) <= 12, len(stamps)           # about 1 Hz, not hundreds
        assert stamps, 'the clock stopped'
        wall = stamps[-1][0] - stamps[0][0]
        simt = stamps[-1][1] - stamps[0][1]
        assert simt <= wall + 2.5, (simt, wall)          # real time, not faster
        print('\n[idle] cell_sim used %.1f %% of a core, /clock %d messages in 5 s'
              % (100 * used / 5.0, len(stamps)))
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        p.interrupt()

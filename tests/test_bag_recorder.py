"""The recorder writes real rosbag2 bags that rosbags' AnyReader reads with every message
intact, and a recorder killed with SIGKILL leaves a bag that opens and holds everything but
at most the last second."""
import os
import signal
import sys
import time

import pytest

rclpy = pytest.importorskip('rclpy')
from rclpy.duration import Duration  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rosbags.highlevel import AnyReader  # noqa: E402
from pathlib import Path  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, 'helpers'))
from procs import Proc  # noqa: E402
from test_executables import _command  # noqa: E402

from conftest import next_domain_id  # noqa: E402
from waam_common import qos  # noqa: E402
from waam_common.bag_types import waam_typestore  # noqa: E402
from waam_interfaces.msg import LayerPlan, ProcessCommand  # noqa: E402


def _recorder(bag, domain, log, extra=()):
    args = ['-p', 'use_sim_time:=false', '-p', 'bag_path:=%s' % bag,
            '-p', 'discovery_period:=0.1', '-p', 'checkpoint_period:=0.5'] + list(extra)
    proc = Proc(_command('waam_controller', 'bag_recorder', args), domain, log)
    assert proc.wait_for('ready', 60.0), proc.output()
    return proc


def _source(domain, command_qos, layer=0):
    """A node publishing commands and the latched plan of build b1, once the recorder
    subscribed to the commands and to the plan (with split_by_build a command that
    arrives before the first plan has no bag): (context, node, command publisher, plan
    publisher)."""
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = Node('bag_source', context=ctx)
    pub = node.create_publisher(ProcessCommand, 'process_command', command_qos)
    plan = node.create_publisher(LayerPlan, 'layer_plan', qos.LATCHED)
    plan.publish(LayerPlan(build_id='b1', layer=layer, s=[0.0, 0.11], active=True))
    end = time.monotonic() + 20.0
    while ((pub.get_subscription_count() == 0 or plan.get_subscription_count() == 0)
           and time.monotonic() < end):
        time.sleep(0.02)
    assert pub.get_subscription_count() > 0, 'recorder never subscribed'
    assert plan.get_subscription_count() > 0, 'recorder never subscribed to the plan'
    return ctx, node, pub, plan


def _publish(domain, duration, rate=100.0):
    """Publish numbered ProcessCommands (and one latched plan); return (stamp, msg) sent."""
    ctx, node, pub, _ = _source(domain, qos.CONTROL, layer=3)
    sent = []
    t_end = time.monotonic() + duration
    i = 0
    while time.monotonic() < t_end:
        m = ProcessCommand(torch_speed=0.001 * (i % 13), wire_feed_rate=0.05, layer=i,
                           period=i, arc_on=True, direction=-1)
        pub.publish(m)
        sent.append((time.monotonic(), m))
        i += 1
        time.sleep(1.0 / rate)
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    return sent


def _read(bag):
    out = {}
    with AnyReader([Path(bag)], default_typestore=waam_typestore()) as reader:
        for conn, _, raw in reader.messages():
            out.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    return out


def test_recorded_bag_reads_back_intact(tmp_path):
    domain = next_domain_id()
    bag = str(tmp_path / 'bag')
    rec = _recorder(bag, domain, str(tmp_path / 'rec.log'))
    sent = _publish(domain, 1.5)
    time.sleep(0.5)
    assert rec.interrupt() == 0, rec.output()
    got = _read(bag)
    cmds = got['/process_command']
    assert len(cmds) == len(sent)
    for (_, m), r in zip(sent, cmds):
        assert (r.torch_speed, r.wire_feed_rate, r.layer, r.period, r.arc_on, r.direction) == \
            (m.torch_speed, m.wire_feed_rate, m.layer, m.period, m.arc_on, m.direction)
    plan = got['/layer_plan'][0]
    assert plan.build_id == 'b1' and list(plan.s) == [0.0, 0.11]


def test_sigkill_leaves_a_readable_bag(tmp_path):
    domain = next_domain_id()
    bag = str(tmp_path / 'bag')
    rec = _recorder(bag, domain, str(tmp_path / 'rec.log'))
    sent = _publish(domain, 3.0)
    killed_at = time.monotonic()
    os.killpg(rec.proc.pid, signal.SIGKILL)
    rec.proc.wait(10.0)
    rec.close()
    got = _read(bag)['/process_command']
    # everything published more than 1 s before the kill is in the bag
    due = [m for t, m in sent if t < killed_at - 1.0]
    assert len(got) >= len(due) > 100
    assert [m.period for m in got[:len(due)]] == [m.period for m in due]


def test_split_by_build_keeps_a_backlog_in_the_bag_of_its_build(tmp_path):
    """A burst of build b1 still queued at the recorder when the plan of build b2 arrives
    goes into b1's bag, not b2's (the recorder handles the plan ahead of the backlog)."""
    domain = next_domain_id()
    folder = tmp_path / 'bags'
    rec = _recorder(str(folder), domain, str(tmp_path / 'rec.log'),
                    ['-p', 'split_by_build:=true'])
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    big = QoSProfile(depth=5000, reliability=ReliabilityPolicy.RELIABLE,
                     durability=DurabilityPolicy.VOLATILE)
    ctx, node, pub, plan = _source(domain, big)
    try:
        time.sleep(0.5)
        n1 = 800                     # within the recorder's queue depth (1000)
        for i in range(n1):          # as fast as it goes: a backlog at the recorder
            pub.publish(ProcessCommand(layer=1, period=i, arc_on=True))
        # the whole burst in the recorder's queue before the plan (a sample a loaded
        # machine drops on the wire comes at the middleware's next heartbeat, after the
        # plan: that is the late-message case of the next test, with its stamp)
        assert pub.wait_for_all_acked(Duration(seconds=30)), 'the burst never arrived'
        plan.publish(LayerPlan(build_id='b2', layer=0, s=[0.0, 0.11], active=True))
        assert plan.wait_for_all_acked(Duration(seconds=30))
        for i in range(50):
            pub.publish(ProcessCommand(layer=2, period=i, arc_on=True))
            time.sleep(0.01)
        assert pub.wait_for_all_acked(Duration(seconds=30))
        time.sleep(2.0)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    assert rec.interrupt() == 0, rec.output()
    b1 = _read(str(folder / 'b1'))['/process_command']
    b2 = _read(str(folder / 'b2'))['/process_command']
    # every message of b1 in b1's bag, in order; b2's bag holds nothing of b1 (messages
    # of b2 received before its plan may sit at the end of b1's bag: topics are not
    # ordered against each other)
    assert [m.period for m in b1 if m.layer == 1] == list(range(n1))
    assert {m.layer for m in b2} == {2}
    assert [m.period for m in b1 + b2 if m.layer == 2] == list(range(50))


def test_split_by_build_puts_a_late_message_of_a_build_in_its_bag(tmp_path):
    """A message stamped before the plan of build b2 that reaches the recorder after that
    plan (a reliable sample resent after a loss) goes into b1's bag; one stamped after it,
    and one without a stamp, into b2's."""
    domain = next_domain_id()
    folder = tmp_path / 'bags'
    rec = _recorder(str(folder), domain, str(tmp_path / 'rec.log'),
                    ['-p', 'split_by_build:=true', '-p', 'late_window:=3.0'])
    ctx, node, pub, plan = _source(domain, qos.CONTROL_RECORD)

    def cmd(period, sec):
        m = ProcessCommand(layer=period, period=period, arc_on=True)
        m.header.stamp.sec = sec
        return m

    try:
        end = time.monotonic() + 20.0          # b1's bag is open once its plan arrived
        while not (folder / 'b1').exists() and time.monotonic() < end:
            time.sleep(0.02)
        assert (folder / 'b1').exists(), rec.output()
        pub.publish(cmd(0, 100))
        time.sleep(0.5)
        b2 = LayerPlan(build_id='b2', layer=0, s=[0.0, 0.11], active=True)
        b2.header.stamp.sec = 200
        plan.publish(b2)
        time.sleep(0.5)
        pub.publish(cmd(1, 150))   # late: stamped before b2's plan
        pub.publish(cmd(2, 250))   # b2's own
        pub.publish(cmd(3, 0))     # no stamp: the current bag
        time.sleep(1.0)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    assert rec.interrupt() == 0, rec.output()
    b1 = [m.period for m in _read(str(folder / 'b1'))['/process_command']]
    b2 = [m.period for m in _read(str(folder / 'b2'))['/process_command']]
    assert (b1, b2) == ([0, 1], [2, 3])


def test_sigint_right_after_a_burst_keeps_every_message(tmp_path):
    """SIGINT while a burst is still queued at the recorder (the end of a build, stopped
    at once): the recorder writes every queued message before it closes the bag. The
    burst is acknowledged by the recorder's subscription before the SIGINT, so it is in
    the recorder's queue: a sample a loaded machine drops on the wire is resent only at
    the writer's next heartbeat (seconds later), which is the middleware's time, not the
    recorder's. A recorder that closed with its queue full lost hundreds."""
    domain = next_domain_id()
    bag = str(tmp_path / 'bag')
    rec = _recorder(bag, domain, str(tmp_path / 'rec.log'))
    ctx, node, pub, _ = _source(domain, qos.CONTROL_RECORD)
    try:
        time.sleep(0.5)
        n = 900                      # within both ends' depth (1000)
        for i in range(n):           # as fast as it goes: a backlog at the recorder
            pub.publish(ProcessCommand(layer=1, period=i, arc_on=True))
        assert pub.wait_for_all_acked(Duration(seconds=30)), 'the burst never arrived'
        assert rec.interrupt(10.0) == 0, rec.output()
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    got = [m.period for m in _read(bag)['/process_command']]
    assert got == list(range(n)), (len(got), n)


def _publish_until(pub, done, sent, timeout=30.0, rate=100.0):
    """Publish numbered commands until done() (checked between them); appends to sent."""
    end = time.monotonic() + timeout
    while not done() and time.monotonic() < end:
        i = len(sent)
        m = ProcessCommand(torch_speed=0.001, wire_feed_rate=0.05, layer=0, period=i,
                           arc_on=True, direction=1)
        pub.publish(m)
        sent.append(m)
        time.sleep(1.0 / rate)
    return done()


def test_recorder_survives_its_folder_removed_and_records_on_when_it_is_back(tmp_path):
    """The bag's folder removed while recording: the recorder says so and stays up; once
    the folder is there again it records into a new bag beside the lost one, which reads
    back; SIGINT still ends it cleanly."""
    import shutil
    domain = next_domain_id()
    run = tmp_path / 'run'
    run.mkdir()
    bag = str(run / 'bag')
    rec = _recorder(bag, domain, str(tmp_path / 'rec.log'))
    ctx, node, pub, _ = _source(domain, qos.CONTROL)
    sent = []
    assert _publish_until(pub, lambda: os.path.exists(os.path.join(bag, 'metadata.yaml')),
                          sent)
    shutil.rmtree(run)
    assert _publish_until(pub, lambda: 'write failed' in rec.output(), sent), rec.output()
    assert rec.proc.poll() is None, rec.output()
    run.mkdir()
    assert _publish_until(pub, lambda: 'recording again, into' in rec.output(), sent), \
        rec.output()
    first_new = len(sent)
    _publish_until(pub, lambda: len(sent) > first_new + 50, sent)
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    assert rec.interrupt(15.0) == 0, rec.output()
    got = _read(bag + '_2')['/process_command']
    periods = [m.period for m in got]
    assert periods == sorted(periods) and periods[-1] == sent[-1].period
    assert len(got) >= 50


def test_recorder_on_a_full_disk_keeps_what_it_wrote_readable(tmp_path):
    """A file size limit (the disk full, as sqlite sees it): the write error is reported,
    the recorder stays up, and the bag holds the messages before it, intact and in order."""
    import resource
    domain = next_domain_id()
    bag = str(tmp_path / 'bag')

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (96 * 1024, 96 * 1024))
    args = ['-p', 'use_sim_time:=false', '-p', 'bag_path:=%s' % bag,
            '-p', 'discovery_period:=0.1', '-p', 'checkpoint_period:=0.2']
    rec = Proc(_command('waam_controller', 'bag_recorder', args), domain,
               str(tmp_path / 'rec.log'), preexec_fn=limit)
    assert rec.wait_for('ready', 60.0), rec.output()
    ctx, node, pub, _ = _source(domain, qos.CONTROL)
    sent = []
    assert _publish_until(pub, lambda: 'write failed' in rec.output(), sent, timeout=60.0), \
        rec.output()
    assert rec.proc.poll() is None, rec.output()
    node.destroy_node()
    rclpy.try_shutdown(context=ctx)
    assert rec.interrupt(15.0) == 0, rec.output()
    got = _read(bag)['/process_command']
    assert len(got) > 100
    periods = [m.period for m in got]
    assert periods == sorted(periods) and set(periods) <= {m.period for m in sent}


def test_recorder_status_counts_the_layer_records_it_received(tmp_path):
    """`recorder_status` counts the layer records: what `waam build` waits for before it
    stops the graph (waam_tools.build_client.RecorderStatus)."""
    from rclpy.executors import SingleThreadedExecutor
    from waam_interfaces.msg import LayerRecord
    from waam_tools.build_client import RecorderStatus, _spin_until
    domain = next_domain_id()
    bag = str(tmp_path / 'bag')
    rec = _recorder(bag, domain, str(tmp_path / 'rec.log'))
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain)
    try:
        node = Node('record_source', context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        spin = lambda: ex.spin_once(timeout_sec=0.05)  # noqa: E731
        status = RecorderStatus(node)
        pub = node.create_publisher(LayerRecord, 'layer_record', qos.RECORD)
        assert _spin_until(node, lambda: pub.get_subscription_count() > 0, 20.0, spin)
        assert _spin_until(node, lambda: 'layer_records' in status.state, 20.0, spin)
        assert status.layer_records() == 0
        for layer in range(3):
            pub.publish(LayerRecord(build_id='b1', s=[0.01 * layer]))
        assert _spin_until(node, lambda: status.layer_records() == 3, 20.0, spin), status.state
        status.close()
    finally:
        rclpy.try_shutdown(context=ctx)
    assert rec.interrupt() == 0, rec.output()
    assert [list(r.s) for r in _read(bag)['/layer_record']] == [[0.0], [0.01], [0.02]]

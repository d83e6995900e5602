"""Fault injection through the real node graph on sim time. Each test runs a short build,
injects one fault, and checks that every command stays within the bounds and the rate
limits, that the build completes or stops safely with the arc off, that the bag holds
what happened, and that a diagnostic or the result names it."""
import os
import shutil
import sys
import time

import numpy as np
import pytest
import yaml

rclpy = pytest.importorskip('rclpy')
from rclpy.action import ActionClient  # noqa: E402
from rclpy.node import Node  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, 'helpers'))
sys.path.insert(0, HERE)
from procs import ros_env  # noqa: E402
from test_graph_build import check_commands, read_bag, run_build  # noqa: E402

from conftest import next_domain_id  # noqa: E402
from waam_tools.graph import default_graph, Graph  # noqa: E402
from waam_interfaces.action import BuildPart  # noqa: E402
from waam_common.endpoints import UNNAMED  # noqa: E402


def params_dir(tmp_path, package, name, **changes):
    """A --params-dir holding the installed YAML of one node with some values changed."""
    from ament_index_python.packages import get_package_share_directory
    d = tmp_path / 'params'
    d.mkdir(exist_ok=True)
    src = os.path.join(get_package_share_directory(package), 'config', name + '.yaml')
    data = yaml.safe_load(open(src))
    data['/**/' + name]['ros__parameters'].update(changes)
    with open(d / (name + '.yaml'), 'w') as f:
        yaml.safe_dump(data, f)
    return str(d)


def diagnostics(topics):
    return [s.message for _, d in topics.get('/diagnostics', []) for s in d.status]


def test_qp_not_solved_falls_back_and_says_so(tmp_path):
    pdir = params_dir(tmp_path, 'waam_controller', 'geometry_controller', qp_max_iterations=1)
    result, _, _ = run_build(tmp_path, 'rnn', layers=1, dwell=1.0, extra=['--params-dir', pdir])
    assert result['success']
    topics = read_bag(result['bag'])
    ms = check_commands(topics, 'rnn')[0]
    assert result['layers'][0]['fallback_count'] == len(ms)
    assert all(m.mode == m.MODE_FALLBACK_HOLD for m in ms)
    assert any('qp_failed' in d for d in diagnostics(topics))
    steps = [m for _, m in topics['/control_step']]
    assert steps and all(s.fallback_reason for s in steps)
    # every QP that ran ended unsolved; on a loaded machine a prediction may also come
    # late now and then (a 'missing_prediction' fallback, no QP run)
    assert all(s.qp_status == 'maximum iterations reached' for s in steps
               if s.fallback_reason == 'qp_failed')
    assert all(s.fallback_reason in ('qp_failed', 'missing_prediction') for s in steps)
    assert np.mean([s.fallback_reason == 'qp_failed' for s in steps]) > 0.9


def test_corrupt_model_file_at_startup(tmp_path):
    bad = tmp_path / 'corrupt'
    shutil.copy(os.path.join(HERE, '..', 'waam_model', 'models', 'rnn16.json'),
                str(bad) + '.json')
    with open(str(bad) + '.pt', 'wb') as f:
        f.write(b'this is not a torch file' * 100)
    result, out, _ = run_build(tmp_path, 'rnn', layers=1, dwell=1.0,
                               extra=['--model', str(bad) + '.pt'])
    assert result['success']
    topics = read_bag(result['bag'])
    ms = check_commands(topics, 'rnn')[0]
    assert result['layers'][0]['fallback_count'] == len(ms)
    assert '/prediction' not in topics or not topics['/prediction']
    log = open(os.path.join(out, 'logs', 'rnn_prediction.log')).read()
    assert 'model not loaded' in log
    # the prediction node says it has no model (version 0), so the controller does not
    # wait for predictions that cannot come: every period falls back at once, and says why
    assert [m.version for _, m in topics['/active_model']] == [0]
    steps = [m for _, m in topics['/control_step']]
    assert steps and {m.fallback_reason for m in steps} == {'model_unavailable'}


def test_worse_fine_tuned_model_is_rejected(tmp_path):
    """An adapter set to produce a bad update (every weight, Adam at lr 1.0): the update
    fails the hold-out test, the old version stays active, and the build goes on with it."""
    pdir = params_dir(tmp_path, 'waam_model', 'model_adapter', scope='all', learning_rate=1.0,
                      epochs=60)
    result, out, _ = run_build(tmp_path, 'rnn_adaptive', layers=2, dwell=5.0,
                               extra=['--params-dir', pdir])
    assert result['success'], result['message']
    topics = read_bag(result['bag'])
    check_commands(topics, 'rnn_adaptive')
    versions = {m.layer: m.model_version for _, m in topics['/control_step']}
    assert versions == {0: 1, 1: 1}
    assert result['layers'][1]['fallback_count'] == 0
    assert not topics.get('/model_update')
    log = open(os.path.join(out, 'logs', 'model_adapter.log')).read()
    assert 'rejected' in log
    seq = open(os.path.join(out, 'logs', 'build_sequencer.log')).read()
    assert 'fine-tuning after layer 0 rejected' in seq


def test_power_source_refusing_arc_stops_the_build_safely(tmp_path):
    pdir = params_dir(tmp_path, 'waam_sim_hw', 'power_source', fault=True)
    import json
    import subprocess
    out = tmp_path / 'refused'
    cmd = [sys.executable, '-m', 'waam_tools.cli', 'build', '--strategy', 'baseline',
           '--layers', '1', '--dwell', '1', '--out', str(out), '--json', str(out) + '.json',
           '--domain-id', str(next_domain_id()), '--params-dir', pdir]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1
    result = json.load(open(str(out) + '.json'))
    assert not result['success'] and 'fault active' in result['message']
    topics = read_bag(result['bag'])
    assert not topics.get('/process_command')
    assert not any(m.arc_on for _, m in topics['/arc_state'])


#: scanner fault -> (a diagnostic that must name it, invalid geometries expected)
SCANNER_FAULTS = {
    'blackout': ('no laser lines for', False),
    'nan_heights': ('invalid bead geometry', True),
    'inf_points': (None, False),   # half the points are readable: a valid measurement
    'empty': ('invalid bead geometry', True),
    'unsorted': (None, False),     # sorted by the extractor: still a valid measurement
    'oversized': ('invalid bead geometry', True),
    'duplicate': ('dropped a duplicated laser line', False),
    'reorder': ('dropped a out-of-order laser line', False),
}


def _check_scanner_fault(fault, geoms, steps, fallbacks):
    """The checks of one layer with `fault` injected 3 s in for 1 s: what its geometries,
    its control steps and its fallback count must show."""
    expected, invalid = SCANNER_FAULTS[fault]
    valid = [g for g in geoms if g.valid]
    # nothing unreadable is reported as a measurement, and the measurements are plausible
    assert valid and all(np.isfinite([g.layer_height, g.width, g.total_height]).all()
                         for g in valid)
    assert all(0.0 < g.layer_height < 0.005 and 0.002 < g.width < 0.012 for g in valid)
    assert all(not np.isfinite(g.layer_height) for g in geoms if not g.valid)
    stamps = np.array([g.header.stamp.sec + g.header.stamp.nanosec * 1e-9 for g in geoms])
    t0 = stamps.min()
    window = (stamps > t0 + 3.2) & (stamps < t0 + 3.9)
    after = stamps > t0 + 5.0
    bad = [not g.valid for g, w in zip(geoms, window) if w]
    if fault == 'blackout':
        assert not window.any(), 'geometry while the scanner was dark'
        assert np.diff(np.sort(stamps)).max() > 0.9
    elif invalid:
        assert bad and all(bad)
    else:
        assert window.any() and not any(bad)
    later = [g.valid for g, a in zip(geoms, after) if a]
    assert later and np.mean(later) > 0.9, 'the measurement recovers after the fault'
    if fault == 'oversized':
        # 1 s of lines 100 times too long (128 kB each, 250 per s) is 20 times heavier at
        # the simulator's 20x real time: on 2 cores a prediction can miss its 50 ms
        # deadline while the flood lasts. The controller must then fall back safely (the
        # commands are checked for the whole build), and only then.
        assert all(s.fallback_reason == 'missing_prediction' and 28 <= s.period <= 45
                   for s in steps), [(s.period, s.fallback_reason) for s in steps]
    else:
        assert fallbacks == 0, [(s.period, s.fallback_reason) for s in steps]


def test_scanner_faults_mid_layer_one_per_layer(tmp_path):
    """One build, one scanner fault per layer (`fault_sequence`): the scanner misbehaves for
    1 s, 3 s into the layer, then recovers; every other layer of the build is clean of it."""
    faults = sorted(SCANNER_FAULTS)
    pdir = params_dir(tmp_path, 'waam_scanner', 'line_scanner',
                      fault_sequence=','.join(faults), fault_layer=0, fault_start=3.0,
                      fault_duration=1.0)
    result, _, _ = run_build(tmp_path, 'rnn', layers=len(faults), dwell=45.0,
                             extra=['--params-dir', pdir])
    assert result['success'], result['message']
    topics = read_bag(result['bag'])
    check_commands(topics, 'rnn')
    msgs = diagnostics(topics)
    failed = {}
    for layer, fault in enumerate(faults):
        geoms = [m for _, m in topics['/bead_geometry'] if m.layer == layer]
        steps = [m for _, m in topics['/control_step']
                 if m.layer == layer and m.fallback_reason]
        try:
            _check_scanner_fault(fault, geoms, steps,
                                 result['layers'][layer]['fallback_count'])
            expected = SCANNER_FAULTS[fault][0]
            assert not expected or any(expected in m for m in msgs), msgs
        except AssertionError as err:
            failed[fault] = str(err)[:2000]
    assert not failed, failed


def _uses_applied_feed(topics):
    """The controller's u_{k-1} (control_step.input_previous) holds the feed the feeder
    applied in the period before, not the one it asked for."""
    applied = {(m.layer, m.period): m.applied for _, m in topics['/wire_feed_state']
               if m.arc_on}
    steps = [m for _, m in topics['/control_step'] if m.period > 0]
    assert steps
    for st in steps:
        assert st.input_previous[1] == pytest.approx(applied[(st.layer, st.period)], abs=1e-9)


def test_feeder_clipping_commands(tmp_path):
    """A feeder whose top speed (50 mm/s) is below the nominal 63.5 mm/s clips."""
    pdir = params_dir(tmp_path, 'waam_sim_hw', 'wire_feed_driver', max_rate=0.05)
    result, _, _ = run_build(tmp_path, 'rnn', layers=1, dwell=1.0, extra=['--params-dir', pdir])
    assert result['success'], result['message']
    topics = read_bag(result['bag'])
    feeds = [m for _, m in topics['/wire_feed_state'] if m.arc_on and m.period > 0]
    assert feeds and all(m.applied <= 0.05 + 1e-9 for m in feeds)
    assert any(m.clipped for m in feeds)
    check_commands(topics, 'rnn')
    _uses_applied_feed(topics)
    assert any('clipped to 50.0 mm/s' in d for d in diagnostics(topics))


def test_feeder_rejecting_commands(tmp_path):
    pdir = params_dir(tmp_path, 'waam_sim_hw', 'wire_feed_driver', reject_commands=True)
    result, _, _ = run_build(tmp_path, 'rnn', layers=1, dwell=1.0, extra=['--params-dir', pdir])
    assert result['success'], result['message']
    topics = read_bag(result['bag'])
    feeds = [m.applied for _, m in topics['/wire_feed_state'] if m.arc_on and m.period > 0]
    assert feeds and np.ptp(feeds) == 0.0       # it holds one feed whatever is commanded
    check_commands(topics, 'rnn')
    _uses_applied_feed(topics)
    assert any('ignored (the feeder rejects commands)' in d for d in diagnostics(topics))


class GraphRun:
    """The graph of `waam build`, driven by an action client in this process."""

    def __init__(self, tmp_path, extra=None):
        self.domain = next_domain_id()
        run = str(tmp_path / 'run')
        self.bag = os.path.join(run, 'bag')
        overrides = {'cell_sim': {'seed': 0}, 'profile_processor': {'reliable_input': True},
                     'geometry_controller': {'prediction_timeout': 0.5,
                                             'first_prediction_timeout': 1.5},
                     'bag_recorder': {'bag_path': self.bag},
                     'model_adapter': {'version_dir': os.path.join(run, 'models')},
                     'build_sequencer': {'state_file': os.path.join(run, 'state.json')}}
        for node, values in (extra or {}).items():
            overrides.setdefault(node, {}).update(values)
        self.graph = Graph(default_graph(record=True), os.path.join(run, 'logs'),
                           ros_env(self.domain), overrides=overrides)
        self.graph.start()
        self.graph.wait_ready(120.0)
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx, domain_id=self.domain)
        self.node = Node('fault_client', context=self.ctx)
        self.client = ActionClient(self.node, BuildPart, 'build_part')
        self.ex = rclpy.executors.SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.feedback = []

    def spin_until(self, predicate, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end and not predicate():
            self.ex.spin_once(timeout_sec=0.05)
        return predicate()

    def send(self, **goal):
        from waam_tools.cli import wait_recorder
        assert self.spin_until(self.client.server_is_ready, 60.0)
        assert wait_recorder(self.node, 30.0, lambda: self.ex.spin_once(timeout_sec=0.05))
        future = self.client.send_goal_async(BuildPart.Goal(**goal), feedback_callback=lambda
                                             m: self.feedback.append(m.feedback))
        # A killed server's endpoints linger in discovery for a while; the new one answers.
        assert self.spin_until(future.done, 90.0)
        handle = future.result()
        assert handle.accepted
        return handle.get_result_async()

    def build_and_close(self, timeout=400.0, **goal):
        """Send the goal, wait up to `timeout` s for its result, check that the build
        succeeded and return the result; the graph is closed whatever happened."""
        try:
            result = self.send(**goal)
            assert self.spin_until(result.done, timeout), 'the goal got no result'
            res = result.result().result
            assert res.success, res.message
            return res
        finally:
            self.close()

    def print_layer0(self, build_id):
        """A 2-layer baseline goal, returned once layer 0 has printed 5 periods with the
        arc on; also the arc_state messages seen (growing)."""
        from waam_common import qos
        from waam_interfaces.msg import ArcState, ControlStep
        periods, arcs = [], []
        steps = self.node.create_subscription(ControlStep, 'control_step',
                                              lambda m: periods.append((m.layer, m.period)),
                                              qos.CONTROL)
        self.node.create_subscription(ArcState, 'arc_state', arcs.append, qos.LATCHED)
        # a baseline build starts at once and runs fast: be matched before it does
        assert self.spin_until(lambda: steps.get_publisher_count() > 0 and arcs, 60.0)
        self.spin_until(lambda: False, 1.5)  # the publishers' side of the match completes
        result = self.send(build_id=build_id, strategy='baseline', n_layers=2, dwell=5.0)
        assert self.spin_until(lambda: any(layer == 0 and k >= 5 for layer, k in periods),
                               120.0)
        assert arcs and arcs[-1].arc_on
        return result, arcs

    def close(self):
        """Stop the client and the graph (once; the fixture calls it again)."""
        if self.node is None:
            return self.codes
        self.node.destroy_node()
        self.node = None
        rclpy.try_shutdown(context=self.ctx)
        # 15 s for every node to exit on SIGINT: in the full suite on 2 cores the restarted
        # sequencer once took longer than the default 5 s and was killed (-9)
        self.codes = self.graph.stop(timeout=15.0)
        return self.codes


@pytest.fixture
def graph_run(tmp_path):
    g = GraphRun(tmp_path)
    yield g
    g.close()


def test_sequencer_killed_between_layers_resumes_the_build(graph_run):
    g = graph_run
    g.send(build_id='resume', strategy='baseline', n_layers=2, dwell=30.0)
    assert g.spin_until(lambda: g.feedback, 120.0), 'layer 0 never finished'
    g.graph.kill('build_sequencer')
    g.graph.restart('build_sequencer')
    time.sleep(2.0)
    g.client.destroy()
    g.client = ActionClient(g.node, BuildPart, 'build_part')
    result = g.send(build_id='resume', strategy='baseline', n_layers=2, dwell=30.0)
    assert g.spin_until(result.done, 240.0)
    r = result.result().result
    assert r.success and r.layers_done == 2, r.message
    assert [st.layer for st in r.layers] == [0, 1]
    assert 'resuming after layer 0' in g.graph.read_log('build_sequencer')
    time.sleep(2.0)  # the last layer record reaches the recorder
    codes = g.close()
    topics = read_bag(g.bag)
    check_commands(topics, 'baseline')
    layers = sorted(m.stats.layer for _, m in topics['/layer_record'])
    assert layers == [0, 1]
    assert codes['build_sequencer'] == 0, g.graph.read_log('build_sequencer')[-4000:]


def test_prediction_node_killed_mid_layer_and_restarted(graph_run):
    g = graph_run
    from waam_common import qos
    from waam_interfaces.msg import ControlStep
    from std_srvs.srv import SetBool
    periods, fallbacks = [], []
    g.node.create_subscription(
        ControlStep, 'control_step',
        lambda m: (periods.append((m.layer, m.period)),
                   m.fallback_reason and fallbacks.append(m.layer)), qos.CONTROL)
    pause = g.node.create_client(SetBool, 'pause_simulation')
    from waam_interfaces.msg import ModelInfo
    models = []
    g.node.create_subscription(ModelInfo, 'active_model', models.append, qos.LATCHED)

    def set_pause(on):
        future = pause.call_async(SetBool.Request(data=on))
        assert g.spin_until(future.done, 30.0) and future.result().success
    result = g.send(build_id='kill-pred', strategy='rnn', n_layers=2, dwell=5.0)
    # well into layer 0 (a layer takes a few seconds of wall time)
    assert g.spin_until(lambda: (0, 20) in periods, 120.0)
    g.graph.kill('rnn_prediction')
    assert g.spin_until(lambda: len(fallbacks) >= 3, 60.0), 'no fallback without predictions'
    # The sim clock waits while the node restarts (seconds of wall time: torch import), so
    # the rest of layer 0 and layer 1 see it back.
    set_pause(True)
    announced = len(models)
    g.graph.restart('rnn_prediction')
    # its model is announced again and its endpoints are matched before the clock runs on
    assert g.spin_until(lambda: len(models) > announced, 60.0), 'no model announced'
    assert g.spin_until(lambda: {'geometry_controller'} <= {
        i.node_name for i in g.node.get_subscriptions_info_by_topic('prediction')} and {
        'rnn_prediction'} <= {i.node_name for i in g.node.get_publishers_info_by_topic(
            'prediction')} and {'rnn_prediction'} <= {
        i.node_name for i in g.node.get_subscriptions_info_by_topic('wire_feed_state')}, 30.0)
    g.spin_until(lambda: False, 1.5)  # the publishers' side of each match completes
    set_pause(False)
    assert g.spin_until(result.done, 300.0)
    r = result.result().result
    assert r.success, r.message
    assert r.layers[0].fallback_count > 0       # while it was down
    time.sleep(2.0)
    g.close()
    topics = read_bag(g.bag)
    by_layer = check_commands(topics, 'rnn')
    steps = [m for _, m in topics['/control_step'] if m.layer == 0 and m.fallback_reason]
    assert steps and all(s.fallback_reason in ('missing_prediction', 'model_unavailable',
                                               'stale_prediction') for s in steps)
    assert np.isfinite([m.torch_speed for m in by_layer[0]]).all()
    # back in the next layer: its periods run on predictions (on a loaded machine one may
    # still miss its 0.5 s deadline, so nearly all, not every one)
    layer1 = [m for _, m in topics['/control_step'] if m.layer == 1]
    assert len(layer1) > 50
    assert sum(bool(m.fallback_reason) for m in layer1) <= 0.03 * len(layer1), \
        [m.fallback_reason for m in layer1 if m.fallback_reason]


def test_controller_killed_mid_layer_turns_the_arc_off_and_aborts_the_goal(graph_run):
    """SIGKILL of geometry_controller with the arc on: no command arrives any more, the
    cell's watchdog turns the arc off and stops the torch within `command_watchdog`
    periods (5, each waiting `lockstep_timeout` = 2 s for its command), and the sequencer
    aborts the goal with the reason."""
    g = graph_run
    result, arcs = g.print_layer0('kill-ctl')
    g.graph.kill('geometry_controller')
    t_kill = time.monotonic()
    assert g.spin_until(lambda: arcs and not arcs[-1].arc_on, 30.0), 'the arc stayed on'
    off_after = time.monotonic() - t_kill
    assert off_after < 5 * 2.0 + 5.0, off_after
    assert 'watchdog' in arcs[-1].reason
    assert g.spin_until(result.done, 60.0), 'the goal got no result'
    r = result.result()
    assert r.status == 6, r.status          # GoalStatus.STATUS_ABORTED
    assert not r.result.success and 'watchdog' in r.result.message
    assert r.result.layers_done == 0


def test_sequencer_stopped_mid_layer_turns_the_arc_off_and_aborts_the_goal(graph_run):
    """SIGINT of build_sequencer while a layer prints: before it exits it turns the arc off
    and aborts the goal with a reason (the client gets a result, not silence), then exits
    0."""
    import signal
    g = graph_run
    result, arcs = g.print_layer0('stop-seq')
    proc = g.graph.procs['build_sequencer']
    os.killpg(proc.pid, signal.SIGINT)
    assert g.spin_until(result.done, 30.0), 'the goal got no result: ' + \
        g.graph.read_log('build_sequencer')[-3000:]
    r = result.result()
    assert r.status == 6, r.status          # GoalStatus.STATUS_ABORTED
    assert not r.result.success and 'shutdown' in r.result.message, r.result.message
    assert g.spin_until(lambda: arcs and not arcs[-1].arc_on, 15.0), 'the arc stayed on'
    assert proc.wait(15.0) == 0, g.graph.read_log('build_sequencer')[-3000:]


def test_a_flood_of_bead_geometry_from_a_second_publisher_stops_the_build(graph_run):
    """An intruder floods bead_geometry mid-layer with valid-looking, absurd geometry (dh
    0.5 m, w 0.3 m, thousands per second): the sequencer turns the arc off naming the
    publishers and aborts the goal with that reason; the commands stayed in bounds."""
    from waam_common import qos
    from waam_interfaces.msg import BeadGeometry
    g = graph_run
    result, arcs = g.print_layer0('flood')
    intruder = g.node.create_publisher(BeadGeometry, 'bead_geometry', qos.CONTROL)
    t0 = time.monotonic()
    sent = 0
    while not (arcs and not arcs[-1].arc_on) and time.monotonic() - t0 < 30.0:
        for _ in range(50):
            m = BeadGeometry(layer=0, valid=True, layer_height=0.5, width=0.3,
                             total_height=0.5, s=0.05, n_profiles=25)
            m.header.stamp.sec = 1000 + sent
            intruder.publish(m)
            sent += 1
        g.ex.spin_once(timeout_sec=0.005)
    assert arcs and not arcs[-1].arc_on, 'the arc stayed on'
    assert g.spin_until(result.done, 60.0), 'the goal got no result'
    r = result.result()
    assert r.status == 6, r.status          # GoalStatus.STATUS_ABORTED
    assert 'more than one publisher on bead_geometry' in r.result.message, r.result.message
    assert 'fault_client' in r.result.message, r.result.message
    g.node.destroy_publisher(intruder)
    print('goal aborted %.2f s after the flood began (%d sent)' % (time.monotonic() - t0,
                                                                  sent))
    g.close()
    check_commands(read_bag(g.bag), 'baseline')


def test_a_recorder_write_error_stops_the_build_when_told(tmp_path):
    """With stop_on_recorder_error, the bag folder removed mid-layer: the recorder reports
    the write error (and stays up), the sequencer turns the arc off and aborts the goal
    with it."""
    import shutil
    g = GraphRun(tmp_path, {'build_sequencer': {'stop_on_recorder_error': True}})
    try:
        result, arcs = g.print_layer0('disk')
        shutil.rmtree(g.bag)
        assert g.spin_until(result.done, 60.0), 'the goal got no result'
        r = result.result()
        assert r.status == 6, r.status          # GoalStatus.STATUS_ABORTED
        assert 'bag recorder: bag %s: write failed' % g.bag in r.result.message, \
            r.result.message
        assert g.spin_until(lambda: arcs and not arcs[-1].arc_on, 15.0), 'the arc stayed on'
        assert g.graph.failed() == {}, g.graph.failed()      # the recorder is still up
    finally:
        g.close()


def test_a_second_publisher_on_process_command_stops_the_build_with_the_reason(graph_run):
    """An intruder starts publishing process_command mid-layer (it never even has to send
    a command): within one period the cell turns the arc off naming the publishers, and
    the sequencer aborts the goal with that reason."""
    from waam_common import qos
    from waam_interfaces.msg import ProcessCommand
    g = graph_run
    result, arcs = g.print_layer0('intruder')
    intruder = g.node.create_publisher(ProcessCommand, 'process_command', qos.CONTROL)
    t0 = time.monotonic()
    assert g.spin_until(lambda: arcs and not arcs[-1].arc_on, 30.0), 'the arc stayed on'
    reason = arcs[-1].reason
    assert 'more than one publisher on process_command' in reason, reason
    # The arc goes off at once, so the intruder is named if the graph already names it.
    assert 'geometry_controller' in reason and (
        'fault_client' in reason or UNNAMED in reason), reason
    assert g.spin_until(result.done, 60.0), 'the goal got no result'
    r = result.result()
    assert r.status == 6, r.status          # GoalStatus.STATUS_ABORTED
    assert 'more than one publisher' in r.result.message, r.result.message
    g.node.destroy_publisher(intruder)
    print('arc off %.2f s after the intruder appeared' % (time.monotonic() - t0))

"""Section 3 of `waam bench`, ``e2e``: period boundary to process command over DDS.

rnn_prediction and geometry_controller as real processes, driven by this process's period
boundaries at 10 Hz of wall time; latency and jitter. See :mod:`waam_tools.bench`.
"""
import os
import subprocess
import sys
import time

import numpy as np

from waam_tools.bench.common import _ms, _stat_row, _word, _yaml_params, Bench, \
    controller_config, PERIOD, stats

E2E_P99_TARGET = 2e-3

E2E_NOTE = ('In this architecture the command of period k is triggered by the period '
            'boundary (wire_feed_state stamped t_k) through the prediction: wire_feed_state '
            '-> rnn_prediction -> prediction -> geometry_controller -> process_command. It is '
            'not triggered by bead_geometry: the measured geometry arrives late in path '
            'position (the scanner trails the torch) and feeds the next layer\'s targets and '
            'the fine-tuning (docs/ARCHITECTURE.md). That boundary-to-command path '
            'is the end-to-end path measured here.')


def bench_e2e(b: Bench) -> dict:
    import rclpy
    from rclpy.duration import Duration
    from waam_common import qos
    from waam_common.stamps import to_ns, to_stamp
    from waam_tools.graph import Graph, NodeSpec
    from waam_interfaces.msg import (LayerPlan, ModelPrediction, ProcessCommand, TorchState,
                                     WireFeedState)
    _, info = b.model()
    seq = _yaml_params('waam_controller:build_sequencer.yaml')
    cfg = controller_config()
    length = 0.11
    model_extra = [] if info['source'] == 'shipped' else ['-p', 'model_path:=%s' % info['path']]
    specs = [
        NodeSpec('waam_model', 'rnn_prediction', ['waam_model:rnn_prediction.yaml'],
                 ['-p', 'use_sim_time:=false'] + model_extra),
        NodeSpec('waam_controller', 'geometry_controller',
                 ['waam_controller:geometry_controller.yaml'], ['-p', 'use_sim_time:=false']),
    ]
    warmup = 5
    periods = 20 if b.quick else 300
    n_total = warmup + periods
    graph = Graph(specs, os.path.join(b.out, 'e2e', 'logs'), b.ros_env())
    graph.start()
    ctx = None
    try:
        graph.wait_ready(120.0)
        ctx, node, ex = b.ros_node('waam_bench_e2e')
        plan_pub = node.create_publisher(LayerPlan, 'layer_plan', qos.LATCHED)
        wfs_pub = node.create_publisher(WireFeedState, 'wire_feed_state', qos.CONTROL)
        torch_pub = node.create_publisher(TorchState, 'torch_state', qos.STATE)
        cmd_recv, pred_recv = {}, {}
        pc = time.perf_counter

        def on_cmd(msg):
            t = pc()
            key = to_ns(msg.header.stamp)
            if key not in cmd_recv:
                cmd_recv[key] = (t, msg)

        def on_pred(msg):
            t = pc()
            pred_recv.setdefault(to_ns(msg.header.stamp), t)
        node.create_subscription(ProcessCommand, 'process_command', on_cmd, qos.CONTROL)
        node.create_subscription(ModelPrediction, 'prediction', on_pred, qos.CONTROL)
        end = time.monotonic() + 60.0
        while time.monotonic() < end and not (
                wfs_pub.get_subscription_count() >= 2 and plan_pub.get_subscription_count() >= 1
                and torch_pub.get_subscription_count() >= 1
                and node.count_publishers('/process_command') >= 1
                and node.count_publishers('/prediction') >= 1):
            ex.spin_once(timeout_sec=0.05)
        if wfs_pub.get_subscription_count() < 2:
            raise RuntimeError('the two nodes did not discover the bench within 60 s')
        plan = LayerPlan()
        plan.build_id, plan.strategy, plan.layer, plan.n_layers = 'bench', 'rnn', 0, 1
        plan.direction, plan.path_length = 1, length
        plan.target_width = float(seq.get('target_width', 0.0052))
        grid = np.arange(0.0, length + 1e-12, 0.0005)
        plan.s = grid.tolist()
        plan.target_height = [float(seq.get('layer_height', 0.0018))] * len(grid)
        plan.previous_height = [0.0] * len(grid)
        plan.start_time = 0.0
        plan.active = True
        plan_pub.publish(plan)
        plan_pub.wait_for_all_acked(Duration(seconds=5))

        def wait_until(t):
            while True:
                rem = t - pc()
                if rem <= 0.0:
                    return
                ex.spin_once(timeout_sec=rem)
        wait_until(pc() + 0.5)
        u_nom = np.array(cfg.u_nominal, dtype=float)
        s_pos = 0.0
        t_pub = {}
        pub_times = []
        t_start = pc() + 0.1
        last_u = u_nom.copy()
        for k in range(n_total):
            tb = t_start + k * PERIOD
            wait_until(tb)
            stamp_ns = int(round(k * PERIOD * 1e9))
            got = cmd_recv.get(int(round((k - 1) * PERIOD * 1e9)))
            if k > 0 and got is not None:
                last_u = np.array([got[1].torch_speed, got[1].wire_feed_rate])
            if k > 0:
                s_pos = min(s_pos + float(last_u[0]) * PERIOD, length)
            ts = TorchState()
            ts.header.stamp = to_stamp(k * PERIOD)
            ts.layer, ts.direction, ts.s = 0, 1, s_pos
            ts.speed = ts.commanded_speed = float(last_u[0])
            ts.path_length, ts.moving, ts.at_path_end = length, s_pos < length, s_pos >= length
            torch_pub.publish(ts)
            msg = WireFeedState()
            msg.header.stamp = to_stamp(k * PERIOD)
            msg.layer, msg.period = 0, k
            msg.commanded = msg.applied = float(last_u[1])
            msg.clipped, msg.arc_on = False, True
            t = pc()
            wfs_pub.publish(msg)
            t_pub[stamp_ns] = t
            pub_times.append(t - tb)
            for j in range(1, 5):  # torch_state at 50 Hz in between
                wait_until(tb + j * 0.02)
                ts.header.stamp = to_stamp(k * PERIOD + j * 0.02)
                ts.s = min(s_pos + float(last_u[0]) * j * 0.02, length)
                torch_pub.publish(ts)
        wait_until(pc() + 1.0)
        keys = sorted(t_pub)[warmup:]
        lat = [cmd_recv[k][0] - t_pub[k] for k in keys if k in cmd_recv]
        plat = [pred_recv[k] - t_pub[k] for k in keys if k in pred_recv]
        arr = [cmd_recv[k][0] for k in keys if k in cmd_recv]
        ia = np.diff(arr) if len(arr) > 1 else np.array([])
        dev = ia - PERIOD
        bl = np.array(pub_times[warmup:])
        missing = sum(1 for k in keys if k not in cmd_recv)
        fallbacks = sum(1 for k in keys if k in cmd_recv
                        and cmd_recv[k][1].mode != ProcessCommand.MODE_NOMINAL)
        node.destroy_node()
    finally:
        if ctx is not None:
            rclpy.try_shutdown(context=ctx)
        graph.stop()
    s_lat = stats(lat)
    floor = _dds_floor(b, 20 if b.quick else 300)
    ok = s_lat['p99'] < E2E_P99_TARGET and missing == 0
    out = {'domain_id': b.domain_id, 'periods': len(keys), 'warmup': warmup,
           'latency': s_lat, 'prediction_latency': stats(plat),
           'interarrival': {'n': int(ia.size),
                            'mean': float(ia.mean()) if ia.size else float('nan'),
                            'sd': float(ia.std()) if ia.size else float('nan'),
                            'max_dev': float(np.max(np.abs(dev))) if dev.size else float('nan')},
           'boundary_loop': {'n': int(bl.size), 'sd': float(bl.std()) if bl.size else None,
                             'max_dev': float(np.max(np.abs(bl))) if bl.size else None,
                             'late_20ms': int(np.sum(bl > 0.02))},
           'missing': missing, 'fallback_commands': fallbacks, 'model_path': info['path'],
           'note': E2E_NOTE, 'target_p99_s': E2E_P99_TARGET, 'pass': ok,
           'dds_floor': floor,
           'ratio_to_floor_p50': s_lat['p50'] / (HOPS / 2.0 * floor['round_trip']['p50'])}
    print('  %d periods (after %d warm-up): boundary -> prediction p50 %s ms; boundary -> '
          'command p50 %s ms, p99 %s ms, max %s ms; %d missing, %d fallback commands'
          % (len(keys), warmup, _ms(out['prediction_latency']['p50']), _ms(s_lat['p50']),
             _ms(s_lat['p99']), _ms(s_lat['max']), missing, fallbacks))
    print('  10 Hz loop: command inter-arrival SD %s ms, max deviation from 100 ms %s ms '
          '(boundary publishing: SD %s ms, max lateness %s ms)'
          % (_ms(out['interarrival']['sd']), _ms(out['interarrival']['max_dev']),
             _ms(out['boundary_loop']['sd']), _ms(out['boundary_loop']['max_dev'])))
    print('  DDS floor: a bare echo round trip between this process and a Python node '
          '(two hops) p50 %s ms, p99 %s ms; the path above has %d hops: %.1fx the floor '
          '(%s ms p50)' % (_ms(floor['round_trip']['p50']), _ms(floor['round_trip']['p99']),
                           HOPS, out['ratio_to_floor_p50'],
                           _ms(HOPS / 2.0 * floor['round_trip']['p50'])))
    print('  note: ' + E2E_NOTE)
    b.check('e2e', 'boundary -> process_command latency p99 over DDS', s_lat['p99'], 's',
            '< 2 ms, none missing', ok, shown='%s ms, %d missing' % (_ms(s_lat['p99']),
                                                                     missing))
    return out


#: DDS hops on the boundary -> command path: bench -> rnn_prediction -> geometry_controller
#: -> bench
HOPS = 3


def _dds_floor(b: Bench, n: int) -> dict:
    """Round trips through the echo node (its own process): the cost of two DDS hops
    between Python nodes with nothing computed, {'round_trip': stats, 'n_sent': n}."""
    import rclpy
    from waam_common import qos
    from waam_interfaces.msg import WireFeedState
    os.makedirs(os.path.join(b.out, 'e2e', 'logs'), exist_ok=True)
    log = open(os.path.join(b.out, 'e2e', 'logs', 'echo.log'), 'w')
    proc = subprocess.Popen([sys.executable, '-m', 'waam_tools.bench.echo'],
                            env=b.ros_env(), stdout=log, stderr=subprocess.STDOUT)
    ctx = None
    rtt = []
    try:
        ctx, node, ex = b.ros_node('waam_bench_ping')
        got = {}
        pub = node.create_publisher(WireFeedState, 'ping', qos.CONTROL)
        pc = time.perf_counter
        node.create_subscription(WireFeedState, 'pong',
                                 lambda m: got.setdefault(m.period, pc()), qos.CONTROL)
        end = time.monotonic() + 60.0
        while time.monotonic() < end and not (pub.get_subscription_count() >= 1
                                               and node.count_publishers('pong') >= 1):
            ex.spin_once(timeout_sec=0.05)
        t_settle = pc() + 1.0
        while pc() < t_settle:
            ex.spin_once(timeout_sec=0.05)
        for k in range(n + 5):
            t0 = pc()
            pub.publish(WireFeedState(period=k))
            while k not in got and pc() - t0 < 0.1:
                ex.spin_once(timeout_sec=0.01)
            if k >= 5 and k in got:
                rtt.append(got[k] - t0)
            while pc() - t0 < 0.05:        # 20 Hz, as a loop with room between periods
                ex.spin_once(timeout_sec=0.01)
        node.destroy_node()
    finally:
        if ctx is not None:
            rclpy.try_shutdown(context=ctx)
        proc.terminate()
        try:
            proc.wait(10.0)
        except subprocess.TimeoutExpired:
            proc.kill()
        log.close()
    return {'round_trip': stats(rtt), 'n_sent': n}


def _md_e2e(w, r):
    w('rnn_prediction and geometry_controller as processes (installed executables and '
      'YAML, `use_sim_time:=false`, ROS_DOMAIN_ID %d, discovery LOCALHOST); this process '
      'publishes the latched LayerPlan, then WireFeedState boundaries at 10 Hz of wall time '
      'and TorchState at 50 Hz. %d periods measured after %d warm-up periods.'
      % (r['domain_id'], r['periods'], r['warmup']))
    w('')
    w('| figure | mean [ms] | p50 [ms] | p99 [ms] | max [ms] |')
    w('|---|---|---|---|---|')
    for key, label in (('prediction_latency', 'boundary published -> prediction received'),
                       ('latency', 'boundary published -> process_command received')):
        w('| %s | %s | %s |' % (label, _stat_row(r[key]), _ms(r[key]['max'])))
    w('')
    ia = r['interarrival']
    w('10 Hz loop jitter: command inter-arrival mean %s ms, SD %s ms, largest deviation from '
      '100 ms %s ms (the boundary publishing itself: SD %s ms, largest lateness %s ms, %d '
      'boundaries published more than 20 ms late). Missing commands (no ProcessCommand '
      'stamped t_k received by 1 s after the last boundary): %d; fallback commands: %d. '
      'Target p99 < 2 ms (and no command missing): **%s**.'
      % (_ms(ia['mean']), _ms(ia['sd']), _ms(ia['max_dev']), _ms(r['boundary_loop']['sd']),
         _ms(r['boundary_loop']['max_dev']), r['boundary_loop'].get('late_20ms', 0),
         r['missing'], r['fallback_commands'], _word(r['pass'])))
    w('')
    fl = r.get('dds_floor')
    if fl:
        rt = fl['round_trip']
        w('The DDS floor on this machine: a bare round trip between this process and an '
          'echo node (`waam_tools.bench.echo`, same QoS and executor, nothing computed; '
          'two hops) takes p50 %s ms, p99 %s ms (%d round trips). The boundary -> command '
          'path has %d such hops, so its floor is about %s ms p50; it ran at %.1fx that.'
          % (_ms(rt['p50']), _ms(rt['p99']), rt['n'], HOPS,
             _ms(HOPS / 2.0 * rt['p50']), r['ratio_to_floor_p50']))
        w('')
    w(r['note'])

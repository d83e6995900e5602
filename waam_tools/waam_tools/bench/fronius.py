"""Section 7 of `waam bench`, ``fronius``: process command to power-source register.

The installed Fronius TPS/i driver (``fronius_power_source``, its installed YAML, wall
time) as a process, against the protocol-level fake (``fronius_fake.FroniusFake``, a
pymodbus server on the loopback) in this process. This process turns the arc on through
``arc_enable`` and publishes ProcessCommands at 10 Hz, each with a wire feed setpoint
differing from the one before; the latency of a command is the time from its publication
to the first Modbus write the fake receives holding its setpoint register value (both on
this machine's monotonic clock). See :mod:`waam_tools.bench`.
"""
import os
import time

from waam_tools.bench.common import _ms, _stat_row, _word, _yaml_params, Bench, \
    PERIOD, stats

#: s added to the driver's poll period for the p99 target: a DDS hop and a Modbus write
FRONIUS_SLACK_S = 5e-3
#: m/s, setpoints sent in turn (within the driver's installed min_rate..max_rate)
FEEDS = (0.030, 0.050, 0.070, 0.090, 0.040, 0.060, 0.080)


def bench_fronius(b: Bench) -> dict:
    import rclpy
    from std_srvs.srv import SetBool
    from waam_common import qos
    from waam_tools.graph import Graph, NodeSpec
    from waam_interfaces.msg import ProcessCommand, TorchState
    from waam_sim_hw.core.fronius_model import FakeParams
    from waam_sim_hw.fronius_fake import free_port, FroniusFake

    yaml = _yaml_params('waam_sim_hw:fronius_power_source.yaml')
    poll = float(yaml['poll_period'])
    n_cmd = 20 if b.quick else 300
    fake = FroniusFake(port=free_port(), params=FakeParams(arc_delay=0.1)).start()
    spec = NodeSpec('waam_sim_hw', 'fronius_power_source',
                    ['waam_sim_hw:fronius_power_source.yaml'],
                    ['-p', 'use_sim_time:=false', '-p', 'host:=127.0.0.1',
                     '-p', 'port:=%d' % fake.port])
    graph = Graph([spec], os.path.join(b.out, 'fronius', 'logs'), b.ros_env())
    ctx = None
    sent = []
    try:
        graph.start()
        graph.wait_ready(120.0)
        ctx, node, ex = b.ros_node('waam_bench_fronius')
        cmd = node.create_publisher(ProcessCommand, 'process_command', qos.CONTROL)
        torch = node.create_publisher(TorchState, 'torch_state', qos.STATE)
        client = node.create_client(SetBool, 'arc_enable')

        def spin_until(pred, timeout):
            end = time.monotonic() + timeout
            while not pred() and time.monotonic() < end:
                ex.spin_once(timeout_sec=0.01)
            return pred()
        if not spin_until(lambda: cmd.get_subscription_count() > 0
                          and torch.get_subscription_count() > 0
                          and client.service_is_ready(), 60.0):
            raise RuntimeError('the Fronius driver did not discover the bench within 60 s')
        torch.publish(TorchState(s=0.0, direction=1, path_length=0.1, moving=False))
        spin_until(lambda: fake.command().get('robot_ready', False), 10.0)

        def arc(on):
            future = client.call_async(SetBool.Request(data=on))
            if not spin_until(future.done, 10.0) or not future.result().success:
                raise RuntimeError('arc %s refused: %s' % (
                    'on' if on else 'off', future.result().message if future.done() else
                    'no answer'))
        arc(True)
        t_next = time.monotonic()
        for k in range(n_cmd):
            t_next += PERIOD
            v = FEEDS[k % len(FEEDS)]
            t = time.monotonic()
            cmd.publish(ProcessCommand(wire_feed_rate=v, torch_speed=0.008, arc_on=True,
                                       layer=0, period=k, direction=1))
            sent.append((t, v))
            while time.monotonic() < t_next:
                ex.spin_once(timeout_sec=max(0.0, t_next - time.monotonic()))
        arc(False)
        node.destroy_node()
        reg = fake.map.address('wire_feed_setpoint')
        scale = fake.map.to_raw
        writes = [(t, vals[reg - a]) for t, a, vals in fake.writes()
                  if a <= reg < a + len(vals)]
    finally:
        if ctx is not None:
            rclpy.try_shutdown(context=ctx)
        graph.stop()
        fake.close()
    lat, missing = [], 0
    for t_pub, v in sent:
        raw = scale('wire_feed_setpoint', v)
        first = next((t for t, w in writes if t >= t_pub and w == raw), None)
        if first is None:
            missing += 1
        else:
            lat.append(first - t_pub)
    s = stats(lat)
    target = poll + FRONIUS_SLACK_S
    ok = missing == 0 and s['p99'] < target
    out = {'domain_id': b.domain_id, 'commands': len(sent), 'latency': s, 'missing': missing,
           'poll_period_s': poll, 'target_p99_s': target, 'pass': ok}
    print('  %d commands at 10 Hz: process_command published -> setpoint register written '
          'p50 %s ms, p99 %s ms, max %s ms (driver poll period %s ms); %d never written'
          % (len(sent), _ms(s['p50']), _ms(s['p99']), _ms(s['max']), _ms(poll), missing))
    b.check('fronius', 'process_command -> setpoint register p99 (Modbus fake)', s['p99'],
            's', '< poll + 5 ms', ok, shown='%s ms, %d missing' % (_ms(s['p99']), missing))
    return out


def _md_fronius(w, r):
    w('The Fronius TPS/i driver (`fronius_power_source`, installed YAML, wall time, '
      'ROS_DOMAIN_ID %d) against `fronius_fake` on the loopback in the bench process: arc '
      'on through `arc_enable`, then %d ProcessCommands at 10 Hz, each with a new wire feed '
      'setpoint. Latency: publication of a command to the first Modbus write holding its '
      'setpoint register value, received by the fake.' % (r['domain_id'], r['commands']))
    w('')
    w('| figure | mean [ms] | p50 [ms] | p99 [ms] | max [ms] |')
    w('|---|---|---|---|---|')
    w('| process_command published -> setpoint register written | %s | %s |'
      % (_stat_row(r['latency']), _ms(r['latency']['max'])))
    w('')
    w('The driver writes the command image once per exchange cycle (`poll_period` %s ms), '
      'so a command waits up to one cycle. Commands never written: %d. Target p99 < '
      'poll period + 5 ms (%s ms): **%s**.'
      % (_ms(r['poll_period_s']), r['missing'], _ms(r['target_p99_s']), _word(r['pass'])))

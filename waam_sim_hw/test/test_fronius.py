"""The Fronius TPS/i driver: the register map (encode, decode, range refusal), the
stand-in model, and the driver node against the Modbus fake on the loopback with real
publishers, subscribers and service calls (a layer's register traffic, each fault, the
reconnection, the command watchdog)."""
import math
import time

import pytest

pytest.importorskip('pymodbus')
from waam_sim_hw.core.fronius import (check_setpoint, INPUT, OUTPUT, parse_overrides,  # noqa
                                      RangeError, RegisterMap, Signal)
from waam_sim_hw.core.fronius_model import FakeParams, FroniusModel  # noqa: E402
from waam_sim_hw.fronius_fake import free_port, FroniusFake  # noqa: E402

COUNTS_PER_M_S = 6000.0          # 0.01 m/min per count: 100 counts per m/min, 60 s/min


# --- the register map -----------------------------------------------------------------
def test_encode_puts_each_signal_in_its_word_and_bits_with_its_scaling():
    m = RegisterMap()
    words = m.encode(INPUT, {'welding_start': True, 'robot_ready': True, 'working_mode': 8,
                             'wire_forward': True, 'wire_feed_setpoint': 0.06,
                             'arc_length_correction': -1.5})
    assert words[0] == 0b1 | 0b10 | (8 << 2) | (1 << 9)
    assert words[2] == 360                      # 0.06 m/s = 3.6 m/min = 360 counts
    assert words[3] == (-15) & 0xFFFF           # signed, 0.1 per count
    assert m.decode(INPUT, words)['wire_feed_setpoint'] == pytest.approx(0.06)
    assert m.decode(INPUT, words)['arc_length_correction'] == pytest.approx(-1.5)
    assert m.decode(INPUT, words)['working_mode'] == 8
    assert m.decode(INPUT, words)['error_quit'] is False


def test_decode_converts_the_outputs_to_si():
    m = RegisterMap()
    words = [0] * m.count[OUTPUT]
    words[0] = (1 << 1) | (1 << 5)               # power source ready, arc stable
    words[1] = 1234                              # error number
    words[3] = 1850                              # 18.50 V
    words[4] = 1452                              # 145.2 A
    words[6] = (-120) & 0xFFFF                   # -1.20 m/min (wire backward)
    out = m.decode(OUTPUT, words)
    assert out['power_source_ready'] and out['arc_stable'] and not out['process_active']
    assert out['error_number'] == 1234 and isinstance(out['error_number'], int)
    assert out['welding_voltage'] == pytest.approx(18.5)
    assert out['welding_current'] == pytest.approx(145.2)
    assert out['wire_feed_actual'] == pytest.approx(-0.02)
    with pytest.raises(ValueError):
        m.decode(OUTPUT, words[:3])              # a short reply is not read


@pytest.mark.parametrize('name,value', [
    ('wire_feed_setpoint', float('nan')), ('wire_feed_setpoint', float('inf')),
    ('wire_feed_setpoint', 6.0),                 # 360 m/min: beyond the int16 register
    ('wire_feed_setpoint', -6.0), ('working_mode', 32), ('working_mode', -1),
    ('working_mode', 2.5), ('wire_feed_setpoint', 'fast'), ('arc_length_correction', None)])
def test_a_value_that_does_not_fit_is_refused_and_nothing_is_encoded(name, value):
    m = RegisterMap()
    with pytest.raises(RangeError):
        m.to_raw(name, value)
    with pytest.raises(RangeError):
        m.encode(INPUT, {'welding_start': True, name: value})


def test_setpoints_outside_the_configured_range_are_refused():
    assert check_setpoint('feed', 0.05, 0.0212, 0.1058) is None
    assert check_setpoint('feed', 0.0212, 0.0212, 0.1058) is None
    for bad in (0.2, 0.001, -0.05, float('nan'), float('-inf'), True):
        why = check_setpoint('feed', bad, 0.0212, 0.1058)
        assert why and why.startswith('feed'), bad
    assert 'not finite' in check_setpoint('feed', float('nan'), 0.0, 1.0)
    assert 'outside the configured range 0.0212-0.1058 m/s' in check_setpoint(
        'feed', 0.2, 0.0212, 0.1058)


def test_addresses_and_rows_are_configurable_and_checked():
    m = RegisterMap(input_start=1000, output_start=2000,
                    overrides=parse_overrides('wire_feed_setpoint=5; arc_stable=0.9'))
    assert m.address('welding_start') == 1000 and m.address('wire_feed_setpoint') == 1005
    assert m.address('error_number') == 2001 and m.signal('arc_stable').bit == 9
    assert m.count[INPUT] == 6
    assert m.encode(INPUT, {'wire_feed_setpoint': 0.05})[5] == 300
    assert 'wire_feed_setpoint' in m.table() and '1005' in m.table()
    for text, why in [('nope=3', 'unknown signal'), ('wire_feed_setpoint=0.3', 'takes name=word'),
                      ('arc_stable=4', 'takes name=word.bit'), ('arc_stable=0.1', 'overlap'),
                      ('wire_feed_setpoint=x', 'integers'), ('welding_start', 'expected'),
                      ('arc_stable=0.16', 'do not fit')]:
        with pytest.raises(ValueError, match=why):
            RegisterMap(overrides=parse_overrides(text))
    with pytest.raises(ValueError, match='overlap'):
        RegisterMap(signals=[Signal('a', INPUT, 0, None), Signal('b', INPUT, 0, 3)])
    with pytest.raises(ValueError, match='outside 0-65535'):
        RegisterMap(input_start=70000)


# --- the stand-in --------------------------------------------------------------------
def _run(model, seconds, dt=0.005):
    for _ in range(int(round(seconds / dt))):
        model.step(dt)


def test_model_strikes_the_arc_after_its_delay_and_tracks_the_feed():
    m = RegisterMap()
    model = FroniusModel(m, FakeParams(arc_delay=0.1, feed_time_constant=0.05))
    model.write_inputs(0, m.encode(INPUT, {'welding_start': True, 'wire_feed_setpoint': 0.06}))
    _run(model, 0.5)
    assert not model.arc and not model.active           # no Robot ready: nothing
    model.write_inputs(0, m.encode(INPUT, {'welding_start': True, 'robot_ready': True,
                                           'wire_feed_setpoint': 0.06}))
    _run(model, 0.09)
    out = m.decode(OUTPUT, model.outputs)
    assert out['process_active'] and not out['arc_stable'] and out['wire_feed_actual'] == 0.0
    _run(model, 0.02)
    assert m.decode(OUTPUT, model.outputs)['arc_stable']
    _run(model, 0.02)
    rising = m.decode(OUTPUT, model.outputs)['wire_feed_actual']
    assert 0.0 < rising < 0.06 * 0.8                     # first order, ramp-limited
    _run(model, 0.5)
    out = m.decode(OUTPUT, model.outputs)
    assert out['wire_feed_actual'] == pytest.approx(0.06, abs=1.0 / COUNTS_PER_M_S)
    assert out['welding_current'] == pytest.approx(20.0 + 2000.0 * 0.06, abs=0.1)
    assert out['welding_voltage'] == pytest.approx(12.0 + 0.04 * 140.0, abs=0.01)
    model.write_inputs(0, m.encode(INPUT, {'robot_ready': True}))
    _run(model, 0.5)
    out = m.decode(OUTPUT, model.outputs)
    assert not out['arc_stable'] and out['wire_feed_actual'] == 0.0
    assert out['welding_current'] == 0.0 and model.arc_starts == 1


def test_model_faults_error_quit_refused_arc_and_frozen_image():
    m = RegisterMap()
    model = FroniusModel(m)
    on = m.encode(INPUT, {'welding_start': True, 'robot_ready': True,
                          'wire_feed_setpoint': 0.05})
    model.write_inputs(0, on)
    _run(model, 0.3)
    assert model.arc
    model.inject_error(509)
    _run(model, 0.02)
    out = m.decode(OUTPUT, model.outputs)
    assert out['error_number'] == 509 and not out['power_source_ready'] and not model.arc
    model.inject_error(0)                                  # still latched
    _run(model, 0.02)
    assert m.decode(OUTPUT, model.outputs)['error_number'] == 509
    model.write_inputs(0, m.encode(INPUT, {'robot_ready': True, 'error_quit': True}))
    _run(model, 0.02)
    assert m.decode(OUTPUT, model.outputs)['error_number'] == 0
    model.refuse_arc = True
    model.write_inputs(0, on)
    _run(model, 1.0)
    out = m.decode(OUTPUT, model.outputs)
    assert out['process_active'] and not out['arc_stable']
    model.refuse_arc = False
    _run(model, 0.3)
    frozen = list(model.outputs)
    model.frozen = True
    _run(model, 1.5)                                       # the heartbeat would toggle
    assert model.outputs == frozen


# --- the driver against the fake ------------------------------------------------------
pytest.importorskip('rclpy')
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from std_msgs.msg import Header  # noqa: E402
from std_srvs.srv import SetBool  # noqa: E402
from waam_common import qos  # noqa: E402
from waam_interfaces.msg import (ArcState, ProcessCommand, TorchState,  # noqa: E402
                                 WireFeedState)
from waam_sim_hw.fronius_power_source import FroniusPowerSource  # noqa: E402

#: s, the reply timeout of the tests (a loaded 2-core machine stalls a thread for 0.1 s)
RESPONSE_S = 0.3
FAST = {'use_sim_time': False, 'poll_period': 0.02, 'response_timeout': RESPONSE_S,
        'connect_timeout': 0.2, 'reconnect_min': 0.1, 'reconnect_max': 0.4,
        'arc_timeout': 0.5, 'control_rate': 10.0, 'command_watchdog': 5, 'state_rate': 20.0}
#: s (wall), slack for a loaded machine
SLACK_S = 2.0


@pytest.fixture
def fake():
    f = FroniusFake(port=free_port(), params=FakeParams(arc_delay=0.1)).start()
    yield f
    f.close()


class Cell:
    """The driver with fake publishers, subscribers and a service client."""

    def __init__(self, ros, fake, **params):
        self.ros, self.fake = ros, fake
        self.node = ros.make(FroniusPowerSource, dict(FAST, host='127.0.0.1',
                                                      port=fake.port, **params))
        io = ros.fake()
        self.states, self.feeds, self.diags = [], [], []
        io.create_subscription(ArcState, 'arc_state', self.states.append, qos.LATCHED)
        io.create_subscription(WireFeedState, 'wire_feed_state', self.feeds.append,
                               qos.CONTROL_RECORD)
        io.create_subscription(DiagnosticArray, 'diagnostics',
                               lambda d: self.diags.extend(d.status), qos.CONTROL)
        self.cmd = io.create_publisher(ProcessCommand, 'process_command', qos.CONTROL)
        self.torch = io.create_publisher(TorchState, 'torch_state', qos.STATE)
        self.client = io.create_client(SetBool, 'arc_enable')
        assert ros.spin_until(lambda: self.cmd.get_subscription_count() > 0
                              and self.torch.get_subscription_count() > 0, 10.0)
        assert ros.spin_until(self.client.service_is_ready, 10.0)
        self.torch.publish(TorchState(s=0.0, direction=1, path_length=0.1, moving=False))

    def ready(self, timeout=10.0):
        return self.ros.spin_until(lambda: self.node.state() == 'ready' and self.states
                                   and not self.states[-1].fault, timeout)

    def arc(self, on: bool, timeout=10.0):
        future = self.client.call_async(SetBool.Request(data=on))
        assert self.ros.spin_until(future.done, timeout)
        return future.result()

    def command(self, feed, seconds, layer=0):
        """process_command at 10 Hz for `seconds` of wall time."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.cmd.publish(ProcessCommand(wire_feed_rate=feed, torch_speed=0.008,
                                            arc_on=True, layer=layer, direction=1))
            self.ros.spin_for(0.1)

    def errors(self, text='', wait=0.0):
        """The ERRORs on diagnostics whose message holds `text` (waiting up to `wait` s
        for one)."""
        def found():
            return [s for s in self.diags
                    if s.level == DiagnosticStatus.ERROR and text in s.message]
        if wait:
            self.ros.spin_until(found, wait)
        return found()

    def fake_welding(self) -> bool:
        return bool(self.fake.command()['welding_start'])

    def off_with(self, prefix, timeout=SLACK_S):
        """arc_state turns to arc_on false with a reason starting `prefix`."""
        return self.ros.spin_until(lambda: self.states and not self.states[-1].arc_on
                                   and self.states[-1].reason.startswith(prefix), timeout)


def test_a_layer_arc_on_setpoints_at_10_hz_reach_the_register_feed_reported_arc_off(ros,
                                                                                     fake):
    cell = Cell(ros, fake)
    assert cell.ready()
    assert ros.spin_until(lambda: fake.command()['robot_ready'], SLACK_S)
    assert not cell.fake_welding()
    t_request = time.monotonic()
    answer = cell.arc(True)
    assert answer.success and answer.message == 'arc on', answer.message
    assert time.monotonic() - t_request >= 0.1 - 0.02        # it waited for Arc stable
    assert cell.states[-1].arc_on and fake.model.arc and cell.fake_welding()
    assert cell.states[-1].header.frame_id == 'waam_path'
    t0 = time.monotonic()
    feeds = [0.03, 0.05, 0.07, 0.09, 0.04]
    for v in feeds:
        cell.command(v, 0.6)
    # every setpoint reached the wire feed register with 100 counts per m/min
    reg = fake.map.address('wire_feed_setpoint')
    raws = {vals[reg - a] for t, a, vals in fake.writes() if t > t0 and a <= reg < a + len(vals)}
    assert {round(v * COUNTS_PER_M_S) for v in feeds} <= raws, raws
    assert raws <= {round(v * COUNTS_PER_M_S) for v in feeds} | {round(0.0212 * 6000)}
    written = [v for t, v in fake.writes('wire_feed_setpoint') if t > t0]
    assert written[-1] == pytest.approx(0.04, abs=0.5 / COUNTS_PER_M_S)
    # the feed the power source measured comes back on wire_feed_state at 10 Hz
    on = [m for m in cell.feeds if m.arc_on]
    assert all(m.header.frame_id == 'waam_path' for m in on)
    assert len(on) >= 25 and [m.period for m in on[:5]] == list(range(on[0].period,
                                                                      on[0].period + 5))
    for v in feeds:
        settled = [m for m in on if m.commanded == v]
        assert len(settled) >= 4, (v, [(m.commanded, m.applied) for m in on])
        assert settled[-1].applied == pytest.approx(v, abs=0.002), v
        assert not any(m.clipped for m in settled)
    assert abs(on[-1].header.stamp.sec + on[-1].header.stamp.nanosec * 1e-9 -
               on[-11].header.stamp.sec - on[-11].header.stamp.nanosec * 1e-9 - 1.0) < 0.3
    # arc off
    assert cell.arc(False).success
    assert ros.spin_until(lambda: not fake.model.arc and not cell.fake_welding(), SLACK_S)
    assert not cell.states[-1].arc_on and not cell.states[-1].fault
    assert ros.spin_until(lambda: cell.feeds[-1].applied == 0.0 and not cell.feeds[-1].arc_on,
                          SLACK_S)
    assert fake.command()['wire_feed_setpoint'] == 0.0 and not cell.errors()


def test_setpoints_out_of_range_or_not_finite_are_refused_never_sent(ros, fake):
    cell = Cell(ros, fake)
    assert cell.ready() and cell.arc(True).success
    cell.command(0.05, 0.5)
    t0 = time.monotonic()
    for bad in (float('nan'), 0.2, 0.001, -0.05, float('inf')):
        cell.command(bad, 0.3)
    written = {round(v, 6) for t, v in fake.writes('wire_feed_setpoint') if t > t0}
    assert written == {0.05}, written                        # the last good one, only
    assert any(m.clipped and math.isnan(m.commanded) for m in cell.feeds)
    assert any(m.clipped and m.commanded == 0.2 for m in cell.feeds)
    warns = [s for s in cell.diags if s.level == DiagnosticStatus.WARN]
    assert len(warns) == 1 and 'refused, not sent' in warns[0].message, warns
    assert 'keeps 50.0 mm/s' in warns[0].message
    cell.command(0.07, 0.3)
    assert fake.command()['wire_feed_setpoint'] == pytest.approx(0.07, abs=1e-4)
    assert cell.states[-1].arc_on


def test_refused_arc_no_arc_stable_within_the_timeout(ros, fake):
    fake.model.refuse_arc = True
    cell = Cell(ros, fake)
    assert cell.ready()
    t0 = time.monotonic()
    answer = cell.arc(True)
    took = time.monotonic() - t0
    assert not answer.success
    assert answer.message == 'no arc stable within 0.50 s of Welding Start', answer.message
    assert 0.5 - 0.02 <= took <= 0.5 + SLACK_S, took
    assert ros.spin_until(lambda: not cell.fake_welding(), SLACK_S)      # cleared
    assert not cell.states[-1].arc_on and cell.states[-1].reason == answer.message
    assert cell.errors('arc on refused: no arc stable', SLACK_S)
    fake.model.refuse_arc = False                            # the next try strikes
    assert cell.arc(True).success


def test_power_source_error_turns_the_arc_off_and_blocks_arc_on(ros, fake):
    cell = Cell(ros, fake)
    assert cell.ready() and cell.arc(True).success
    cell.command(0.06, 0.3)
    fake.inject_error(1234)
    assert cell.off_with('power source error 1234')
    assert cell.states[-1].fault and cell.node.state() == 'fault'
    assert ros.spin_until(lambda: not cell.fake_welding(), SLACK_S)      # written off
    assert len(cell.errors('power source error 1234: arc off', SLACK_S)) == 1
    answer = cell.arc(True)
    assert not answer.success and answer.message == 'power source error 1234'
    assert not cell.fake_welding()
    fake.clear_error()                                       # acknowledged on the unit
    assert cell.ready()
    assert any(s.level == DiagnosticStatus.OK for s in cell.diags)
    assert cell.arc(True).success


def test_arc_lost_while_welding(ros, fake):
    cell = Cell(ros, fake, arc_loss_timeout=0.1)
    assert cell.ready() and cell.arc(True).success
    cell.command(0.06, 0.3)
    fake.model.refuse_arc = True                             # the arc goes out
    assert cell.off_with('arc lost (Arc stable low for')
    assert ros.spin_until(lambda: not cell.fake_welding(), SLACK_S)
    assert cell.errors('arc lost', SLACK_S) and not cell.states[-1].fault
    fake.model.refuse_arc = False
    assert cell.arc(True).success


def test_connection_dropped_arc_off_reconnects_and_writes_the_safe_image_first(ros, fake):
    cell = Cell(ros, fake)
    assert cell.ready() and cell.arc(True).success
    cell.command(0.06, 0.3)
    fake.drop_connections()                                  # returns once closed:
    n_before = len(fake.writes())                            # later writes are the new link's
    assert cell.off_with('power source link: connection lost')
    assert cell.errors('power source link: connection lost', SLACK_S)
    assert cell.ready(5.0)                                   # connected again
    first = fake.writes()[n_before:]
    first = [vals for t, a, vals in first]
    assert first and fake.map.decode(INPUT, first[0])['welding_start'] is False
    assert all(not fake.map.decode(INPUT, w)['welding_start'] for w in first)
    cell.command(0.06, 0.3)                                  # commands: no arc without
    assert not cell.fake_welding() and not cell.states[-1].arc_on       # arc_enable
    assert cell.arc(True).success


def test_no_answer_within_the_timeout_is_a_stale_link(ros, fake):
    cell = Cell(ros, fake)
    assert cell.ready() and cell.arc(True).success
    cell.command(0.06, 0.2)
    fake.silent = True
    t0 = time.monotonic()
    assert cell.off_with('power source link: no answer within 0.3 s')
    assert time.monotonic() - t0 < RESPONSE_S + SLACK_S
    assert cell.states[-1].fault
    cell.command(0.06, 1.0)                                  # reconnects, still silent:
    assert len(cell.errors('no answer within')) == 1        # reported once
    answer = cell.arc(True)
    assert not answer.success and 'no answer within 0.3 s' in answer.message
    fake.silent = False
    assert cell.ready(5.0)
    # the silent unit applied nothing; the first word written after it is the safe image
    assert ros.spin_until(lambda: not cell.fake_welding(), SLACK_S)
    assert cell.arc(True).success


def test_stale_registers_heartbeat_stands_still(ros):
    f = FroniusFake(port=free_port(), params=FakeParams(arc_delay=0.1,
                                                        heartbeat_half_period=0.05)).start()
    try:
        cell = Cell(ros, f, heartbeat_timeout=0.3)
        assert cell.ready() and cell.arc(True).success
        cell.command(0.06, 0.3)
        f.model.frozen = True                                # answers, outputs frozen
        assert cell.off_with('process image stale: Heartbeat Powersource unchanged')
        assert ros.spin_until(lambda: not cell.fake_welding(), SLACK_S)  # still writes
        assert cell.states[-1].fault
        f.model.frozen = False
        assert cell.ready()
        assert cell.arc(True).success
    finally:
        f.close()


def test_fake_restarted_the_driver_reconnects_with_back_off(ros, fake):
    cell = Cell(ros, fake)
    assert cell.ready() and cell.arc(True).success
    fake.stop()
    assert cell.off_with('power source link: connection lost')
    answer = cell.arc(True)
    assert not answer.success and answer.message.startswith('no connection to the power '
                                                            'source')
    ros.spin_for(1.0)                                        # attempts, with back-off
    assert cell.node.link.snapshot().attempts >= 2
    assert len(cell.errors('cannot connect')) == 1
    fake.start()                                             # the same port again
    t0 = time.monotonic()
    assert cell.ready(5.0)
    assert time.monotonic() - t0 < 0.4 + SLACK_S             # within reconnect_max
    assert cell.node.link.snapshot().epoch == 2
    assert not cell.fake_welding() and cell.arc(True).success


def test_no_power_source_at_all_arc_on_refused(ros):
    port = free_port()                                       # nobody listens
    cell = Cell(ros, FroniusFake(port=port), reconnect_min=0.05)
    ros.spin_for(0.5)
    assert cell.node.state() == 'disconnected' and cell.states[-1].fault
    answer = cell.arc(True)
    assert not answer.success
    assert answer.message == 'no connection to the power source (cannot connect to ' \
        '127.0.0.1:%d)' % port


def test_watchdog_no_process_command_with_the_arc_on_turns_it_off(ros, fake):
    cell = Cell(ros, fake)
    assert cell.ready() and cell.arc(True).success
    cell.command(0.06, 1.0)
    assert cell.states[-1].arc_on and cell.fake_welding()
    last = time.monotonic()
    assert cell.off_with('watchdog:', 0.5 + SLACK_S)
    assert time.monotonic() - last >= 0.5 - 0.12             # 5 periods of 10 Hz
    assert cell.states[-1].reason == 'watchdog: no process_command for 5 periods with ' \
        'the arc on'
    assert ros.spin_until(lambda: not cell.fake_welding(), SLACK_S)
    assert fake.command()['wire_feed_setpoint'] == 0.0
    assert cell.errors('watchdog: no process_command for 5 periods', SLACK_S)
    assert not cell.states[-1].fault                          # not a power source fault
    assert cell.arc(True).success                             # the next layer


def test_path_end_and_torch_interlock(ros, fake):
    cell = Cell(ros, fake)
    assert cell.ready()
    cell.torch.publish(TorchState(s=0.03, direction=1, path_length=0.1, moving=True))
    ros.spin_for(0.1)
    answer = cell.arc(True)
    assert not answer.success and answer.message.startswith('torch not at a layer start')
    assert not cell.fake_welding()
    cell.torch.publish(TorchState(s=0.1, direction=-1, path_length=0.1, moving=False))
    ros.spin_for(0.1)
    assert cell.arc(True).success
    cell.command(0.05, 0.3)
    cell.torch.publish(TorchState(s=0.0, direction=-1, path_length=0.1, moving=True,
                                  at_path_end=True))
    assert cell.off_with('path end')
    assert ros.spin_until(lambda: not cell.fake_welding(), SLACK_S) and not cell.errors()


def test_lockstep_one_boundary_per_command_after_its_window(ros, fake):
    """`lockstep` (a simulated cell): at arc on the boundary of period 0, on the clock's
    period grid and naming the torch's layer; for the command stamped t_k one boundary
    stamped t_k + T once the command has been in force `lockstep_window` s, its feed the
    fake's over that window; none from the timer while the arc burns."""
    from rclpy.time import Time
    from waam_common.stamps import to_ns
    period = 100_000_000
    cell = Cell(ros, fake, lockstep=True, lockstep_window=0.1)
    cell.torch.publish(TorchState(s=0.0, direction=1, path_length=0.1, moving=False,
                                  layer=3))
    assert cell.ready()
    ros.spin_for(0.2)

    def on():
        return [m for m in cell.feeds if m.arc_on]
    assert cell.arc(True).success
    assert ros.spin_until(lambda: on(), SLACK_S)
    first = on()
    assert len(first) == 1 and first[0].period == 0 and first[0].layer == 3
    t0 = to_ns(first[0].header.stamp)
    assert t0 % period == 0
    for k in range(5):
        n, sent = len(on()), time.monotonic()
        cell.cmd.publish(ProcessCommand(wire_feed_rate=0.06, torch_speed=0.008, arc_on=True,
                                        layer=3, period=k, direction=1,
                                        header=Header(stamp=Time(
                                            nanoseconds=t0 + k * period).to_msg())))
        assert ros.spin_until(lambda: len(on()) > n, SLACK_S), k
        assert time.monotonic() - sent >= 0.1 - 0.02
        b = on()[-1]
        assert to_ns(b.header.stamp) == t0 + (k + 1) * period and b.period == k + 1
        assert b.commanded == 0.06 and b.layer == 3 and not b.clipped
    ros.spin_for(0.3)
    assert len(on()) == 6                     # the timer publishes none while it burns
    applied = [m.applied for m in on()[1:]]
    assert 0.0 < applied[0] < 0.06 and applied[-1] == pytest.approx(0.06, abs=0.002), applied
    assert cell.arc(False).success
    assert ros.spin_until(lambda: not cell.feeds[-1].arc_on and cell.feeds[-1].period == 0,
                          SLACK_S)

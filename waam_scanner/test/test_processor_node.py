"""The profile processing node, fed synthetic laser lines of known height and width by a
fake scanner on its real topic."""
import math
import time

import numpy as np
import pytest

pytest.importorskip('rclpy')
from waam_common import qos  # noqa: E402
from waam_common.stamps import to_stamp  # noqa: E402
from waam_interfaces.msg import BeadGeometry, LineProfile  # noqa: E402
from waam_scanner.conversions import to_float32_array  # noqa: E402
from waam_scanner.core.profile import lateral_grid, render_profile, ScannerParams  # noqa
from waam_scanner.profile_processor import ProfileProcessor  # noqa: E402

PARAMS = ScannerParams()
Y = lateral_grid(PARAMS)


_T0 = [0.0]


@pytest.fixture(autouse=True)
def _stamp_base():
    """Stamp the lines on a whole second 2 s ahead of the node's (wall) clock: the node
    publishes a period's geometry `flush_delay` after the period ends by its clock, so
    lines stamped in its past let the flush timer cut a period that is still arriving.
    1 ms past the second keeps every line clear of a period boundary in float seconds."""
    _T0[0] = float(int(time.time()) + 2) + 0.001


def _line(t, layer, s, top, width, prev, rng, z=None, y=None):
    m = LineProfile()
    m.header.stamp = to_stamp(_T0[0] + t)
    m.layer, m.direction, m.s, m.torch_s = layer, 1, s, s + 0.015
    if z is None:
        _, z = render_profile(top, width, prev, PARAMS, rng)
    m.y = to_float32_array(Y if y is None else y)
    m.z = to_float32_array(z)
    return m


@pytest.fixture
def rig(ros):
    ros.make(ProfileProcessor, {'use_sim_time': False, 'flush_delay': 0.05})
    fake = ros.fake()
    got = []
    fake.create_subscription(BeadGeometry, 'bead_geometry', got.append, qos.CONTROL)
    pub = fake.create_publisher(LineProfile, 'line_profile', qos.SENSOR)
    assert ros.spin_until(lambda: pub.get_subscription_count() > 0, 10.0)
    return ros, pub, got


def _send(ros, pub, lines):
    for m in lines:
        pub.publish(m)
        ros.executor.spin_once(timeout_sec=0.0)


def test_known_height_and_width_and_layer_increment(rig):
    ros, pub, got = rig
    rng = np.random.default_rng(0)
    # layer 0 on the substrate: 2.0 mm high, 5.0 mm wide, 3 control periods of 25 lines
    _send(ros, pub, [_line(i * 0.004, 0, 0.001 * i, 0.0020, 0.0050, 0.0, rng)
                     for i in range(75)])
    _send(ros, pub, [_line(1.0 + i * 0.004, 1, 0.001 * i, 0.0038, 0.0052, 0.0020, rng)
                     for i in range(75)])
    assert ros.spin_until(lambda: sum(1 for g in got if g.layer == 1) >= 3, 10.0)
    l0 = [g for g in got if g.layer == 0]
    l1 = [g for g in got if g.layer == 1]
    assert len(l0) == 3 and all(g.valid for g in l0 + l1)
    for g in l0:
        assert g.total_height == pytest.approx(0.0020, abs=5e-5)
        assert g.layer_height == pytest.approx(0.0020, abs=5e-5)
        assert g.width == pytest.approx(0.0050, abs=1e-4)
        assert g.n_profiles >= 5
    for g in l1:  # measured against layer 0's recorded surface at the same s
        assert g.layer_height == pytest.approx(0.0018, abs=7e-5)
        assert g.width == pytest.approx(0.0052, abs=1e-4)


@pytest.mark.parametrize('kind', ['nan', 'empty', 'one_sided', 'inf', 'unsorted', 'oversized'])
def test_unreadable_lines_give_invalid_geometry(rig, kind):
    ros, pub, got = rig
    rng = np.random.default_rng(1)
    lines = []
    for i in range(25):
        _, z = render_profile(0.002, 0.005, 0.0, PARAMS, rng)
        y = Y
        if kind == 'nan':
            z = np.full_like(z, np.nan)
        elif kind == 'empty':
            y = z = np.empty(0)
        elif kind == 'one_sided':
            _, z = render_profile(0.002, 0.005, 0.0, PARAMS, rng, lateral_offset=0.0115)
        elif kind == 'inf':
            z = np.where(np.arange(z.size) % 9 == 0, z, np.inf)  # 8 of 9 points inf
        elif kind == 'unsorted':
            y = Y[::-1].copy()  # right-to-left scanner: same bead, must still read
            z = z[::-1].copy()
        elif kind == 'oversized':
            y = np.linspace(-0.012, 0.012, 5000)
            z = np.interp(y, Y, z)
        lines.append(_line(i * 0.004, 0, 0.001 * i, 0, 0, 0, rng, z=z, y=y))
    _send(ros, pub, lines)
    assert ros.spin_until(lambda: len(got) >= 1, 10.0)
    g = got[0]
    if kind == 'unsorted':
        assert g.valid and g.width == pytest.approx(0.005, abs=1e-4)
        return
    assert not g.valid and g.reason
    assert all(math.isnan(v) for v in (g.layer_height, g.width, g.total_height))


def _reliable_rig(ros):
    """The node on a reliable input (a burst is not thinned on the wire): (node, line
    publisher, received geometry)."""
    node = ros.make(ProfileProcessor, {'use_sim_time': False, 'flush_delay': 0.05,
                                       'reliable_input': True})
    fake = ros.fake()
    got = []
    fake.create_subscription(BeadGeometry, 'bead_geometry', got.append, qos.CONTROL)
    pub = fake.create_publisher(LineProfile, 'line_profile', qos.RELIABLE_SENSOR)
    assert ros.spin_until(lambda: pub.get_subscription_count() > 0, 10.0)
    return node, pub, got


def test_a_burst_of_lines_is_worked_off_in_order_with_none_lost(ros):
    """Lines queued before the node spins (the simulator publishes a period's 25 lines at
    once) are taken in bursts by one callback (`burst_limit`): every line is counted once,
    in order, and each period gives one geometry of all its lines."""
    from waam_common.take import take_queued
    node, pub, got = _reliable_rig(ros)
    rounds = []
    on_lines = node._sub.callback
    node._sub.callback = lambda msg: (rounds.append(1), on_lines(msg))
    rng = np.random.default_rng(3)
    lines = [_line(i * 0.004, 0, 0.001 * i, 0.0020, 0.0050, 0.0, rng) for i in range(100)]
    for m in lines:
        pub.publish(m)
    assert ros.spin_until(lambda: len(got) >= 4, 10.0)
    assert [g.n_profiles for g in got] == [25, 25, 25, 25]
    assert node.dropped == {'duplicated': 0, 'out_of_order': 0, 'future': 0}
    assert node.gaps == 0
    assert len(rounds) < 100          # bursts were taken in one round each
    assert take_queued(node._sub) is None   # nothing left behind


def test_a_line_stamped_far_ahead_of_the_clock_is_dropped_and_the_layer_goes_on(ros):
    """One line stamped 1000 s ahead must not become the reference that every later line
    of the layer is older than."""
    node, pub, got = _reliable_rig(ros)
    rng = np.random.default_rng(5)
    lines = [_line(i * 0.004, 0, 0.001 * i, 0.0020, 0.0050, 0.0, rng) for i in range(50)]
    lines.insert(10, _line(1000.0, 0, 0.010, 0.0020, 0.0050, 0.0, rng))
    for m in lines:
        pub.publish(m)
    assert ros.spin_until(lambda: len(got) >= 2, 10.0)
    assert node.dropped['future'] == 1 and node.dropped['out_of_order'] == 0
    # every other line was taken (a rendered line may come out unreadable: counted invalid)
    assert sum(g.n_profiles for g in got[:2]) + node.invalid_lines == 50
    assert all(g.valid for g in got[:2])

"""cell_sim under the interpass wait of a layer plan, with fake publishers: from the plan's
start_time it steps its clock a second at a time, publishing the reading at the layer's
start point, and stands (waiting for arc on) at the first reading at or below T_ip or at
the deadline."""
import pytest

pytest.importorskip('rclpy')
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import Temperature  # noqa: E402
from waam_common import qos  # noqa: E402
from waam_common.stamps import to_ns  # noqa: E402
from waam_interfaces.msg import LayerPlan  # noqa: E402


def _plan(layer, **kw):
    return LayerPlan(build_id='ip', layer=layer, n_layers=3, active=True, path_length=0.11,
                     direction=1 if layer % 2 == 0 else -1, **kw)


def test_the_clock_steps_through_the_wait_and_stands_where_the_layer_may_start(ros):
    from waam_sim_hw.cell_sim import CellSim
    cell = ros.make(CellSim, {'lockstep': False})
    for child in cell.children:
        ros.add(child)
    fake = ros.fake()
    readings, clocks = [], []
    fake.create_subscription(Temperature, 'interpass_temperature', readings.append,
                             qos.CONTROL)
    fake.create_subscription(Clock, '/clock', lambda m: clocks.append(to_ns(m.clock)),
                             qos.CLOCK)
    plan = fake.create_publisher(LayerPlan, 'layer_plan', qos.LATCHED)
    assert ros.spin_until(lambda: plan.get_subscription_count() > 0, 10.0)
    # a cold wall is above 1 degC: the wait runs to its deadline, one reading a second
    plan.publish(_plan(0, start_time=2.0, start_deadline=7.0, interpass_temperature=1.0))
    assert ros.spin_until(lambda: any(to_ns(r.header.stamp) == 7_000_000_000
                                      for r in readings), 30.0)
    stamps = [to_ns(r.header.stamp) * 1e-9 for r in readings]
    assert stamps == pytest.approx([2.0, 3.0, 4.0, 5.0, 6.0, 7.0])
    assert all(r.temperature > 1.0 for r in readings)
    n = len(clocks)
    assert ros.spin_until(lambda: len(clocks) >= n + 3, 30.0)   # /clock repeated, standing
    assert clocks[-1] == 7_000_000_000 and cell.k * cell.period_ns == 7_000_000_000
    assert len(readings) == 6                                   # no reading past the stand
    # at or below T_ip at once: one reading at start_time, and the clock stands there
    readings.clear()
    plan.publish(_plan(1, start_time=9.0, start_deadline=300.0, interpass_temperature=1500.0))
    assert ros.spin_until(lambda: readings, 30.0)
    n = len(clocks)
    assert ros.spin_until(lambda: len(clocks) >= n + 3, 30.0)
    assert [to_ns(r.header.stamp) for r in readings] == [9_000_000_000]
    assert clocks[-1] == 9_000_000_000 and cell.k * cell.period_ns == 9_000_000_000

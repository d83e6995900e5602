"""Runtime parameters mean what they say, on every node of the graph.

Each node reads its parameters once, at start-up, where a bad value stops it naming the
parameter (tests/test_executables.py). So every parameter is read-only afterwards: a
`ros2 param set` (set_parameters) is refused with a reason, for a value start-up would
refuse as for one it would take, and the node keeps the value it runs with; so is a change
of `use_sim_time`. `ros2 param
describe` shows the description, and the range of each numeric parameter."""
import importlib

import pytest

pytest.importorskip('rclpy')

NODES = [
    ('waam_controller.geometry_controller', 'GeometryController'),
    ('waam_controller.build_sequencer', 'BuildSequencer'),
    ('waam_controller.bag_recorder', 'BagRecorder'),
    ('waam_model.rnn_prediction', 'RnnPrediction'),
    ('waam_model.model_adapter', 'ModelAdapter'),
    ('waam_sim_hw.cell_sim', 'CellSim'),
    ('waam_sim_hw.power_source', 'PowerSource'),
    ('waam_sim_hw.fronius_power_source', 'FroniusPowerSource'),
    ('waam_sim_hw.wire_feed_driver', 'WireFeedDriver'),
    ('waam_sim_hw.robot_streaming', 'RobotStreaming'),
    ('waam_scanner.line_scanner', 'LineScanner'),
    ('waam_scanner.profile_processor', 'ProfileProcessor'),
]


def _other_value(value):
    """A different value of the same type (one start-up may or may not accept)."""
    if isinstance(value, bool):
        return not value
    if isinstance(value, int):
        return -value - 1
    if isinstance(value, float):
        return -1e9 if value >= 0 else 1e9
    if isinstance(value, str):
        return value + '_bogus'
    if isinstance(value, (list, tuple)):
        if not value:
            return value
        return [_other_value(v) for v in value][:1]   # wrong length and values
    return value


@pytest.mark.parametrize('module, cls', NODES)
def test_every_parameter_is_read_only_after_start_up(ros, module, cls, tmp_path):
    from rclpy.parameter import Parameter
    node_cls = getattr(importlib.import_module(module), cls)
    params = {'use_sim_time': False}
    if cls == 'ModelAdapter':
        params['version_dir'] = str(tmp_path / 'versions')
    node = ros.make(node_cls, params)
    # use_sim_time too (rclpy declares it): a node on the wall clock cannot be switched to
    # a sim clock that nobody publishes (its timers and its watchdog would stand still)
    res = node.set_parameters([Parameter('use_sim_time', value=True)])[0]
    assert not res.successful and 'fixed at start-up' in res.reason, res.reason
    assert node.get_parameter('use_sim_time').value is False
    assert not node.get_clock().ros_time_is_active
    names = [n for n in node._parameters if n != 'use_sim_time']
    assert names, 'no parameters declared'
    for name in names:
        value = node.get_parameter(name).value
        for attempt in (value, _other_value(value)):
            res = node.set_parameters([Parameter(name, value=attempt)])[0]
            assert not res.successful, (name, attempt)
            assert 'read-only' in res.reason, (name, res.reason)
            assert node.get_parameter(name).value == value, name
        desc = node.describe_parameter(name)
        assert desc.read_only and desc.description, name
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            assert desc.floating_point_range or desc.integer_range, name


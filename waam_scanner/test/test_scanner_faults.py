"""The scanner's fault schedule (`fault_sequence`): read at start-up, refused with the
parameter's name and the allowed faults."""
import pytest

pytest.importorskip('rclpy')
from waam_common.params import ParameterError  # noqa: E402
from waam_scanner.line_scanner import FAULTS, parse_fault_sequence  # noqa: E402


def test_a_fault_sequence_is_one_fault_per_layer_in_order():
    assert parse_fault_sequence('') == []
    assert parse_fault_sequence(' blackout, nan_heights ,none') == ['blackout', 'nan_heights',
                                                                     'none']


@pytest.mark.parametrize('bad', ['blackout,flicker', ',', 'BLACKOUT'])
def test_an_unknown_fault_stops_the_node_naming_the_parameter(bad):
    with pytest.raises(ParameterError, match="parameter 'fault_sequence'") as err:
        parse_fault_sequence(bad)
    assert all(name in str(err.value) for name in FAULTS)

"""build_part goals are checked against the sequencer's parameter ranges before a build."""
import math

import pytest

pytest.importorskip('rclpy')
from waam_controller.build_sequencer import check_goal, GOAL_RANGES  # noqa: E402
from waam_interfaces.action import BuildPart  # noqa: E402


@pytest.mark.parametrize('fields, word', [
    ({'length': 50.0}, 'length'), ({'length': -0.1}, 'length'),
    ({'layer_height': 1e-9}, 'layer_height'), ({'target_height': 1e6}, 'target_height'),
    ({'target_width': math.nan}, 'target_width'), ({'dwell': math.inf}, 'dwell'),
    ({'dwell': math.nan}, 'dwell'), ({'n_layers': 10 ** 6}, 'n_layers'),
    ({'strategy': 'bogus'}, 'strategy'),
    ({'strategy': 'program', 'program_layer': [0], 'program_fraction': [0.0],
      'program_torch_speed': [math.nan], 'program_wire_feed_rate': [0.06]}, 'speeds'),
    ({'strategy': 'program', 'program_layer': [0], 'program_fraction': [0.0],
      'program_torch_speed': [-0.01], 'program_wire_feed_rate': [0.06]}, 'speeds'),
    ({'strategy': 'program', 'program_layer': [0, 0], 'program_fraction': [0.0],
      'program_torch_speed': [0.01], 'program_wire_feed_rate': [0.06]}, 'equal-length'),
])
def test_bad_goal_fields_are_refused_naming_them(fields, word):
    why = check_goal(BuildPart.Goal(**fields), GOAL_RANGES)
    assert why is not None and word in why


def test_defaults_and_in_range_goals_pass():
    assert check_goal(BuildPart.Goal(), GOAL_RANGES) is None
    assert check_goal(BuildPart.Goal(strategy='rnn', length=0.11, n_layers=3, dwell=-1.0,
                                     target_width=0.0052), GOAL_RANGES) is None

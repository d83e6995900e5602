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


def test_the_derived_layer_count_is_held_to_the_limit():
    """1 m at 10 um per layer is 100 000 layers: refused, whether the heights come from the
    goal or one of them from the parameters."""
    lo, hi = GOAL_RANGES['layer_height']
    goal = BuildPart.Goal(target_height=1.0, layer_height=max(1e-5, lo))
    why = check_goal(goal, GOAL_RANGES)
    assert why is not None and 'layers, above 10000' in why
    why = check_goal(BuildPart.Goal(layer_height=max(1e-5, lo)), GOAL_RANGES,
                     {'target_height': 1.0, 'layer_height': 0.0018})
    assert why is not None and 'layers, above' in why
    assert check_goal(BuildPart.Goal(target_height=0.05), GOAL_RANGES,
                      {'target_height': 0.05, 'layer_height': 0.0018}) is None

"""The checks of a build_part goal, free of ROS: every field against the range of the
parameter it overrides, the layers it derives, the strategy and an open-loop program."""
import math
from typing import Optional

import numpy as np

from waam_controller.core.strategies import PLAN_STRATEGIES as STRATEGIES


def check_goal(goal, ranges, defaults: Optional[dict] = None) -> Optional[str]:
    """Why a build_part goal cannot be built (a sentence naming the field), or None.

    Every given field (non-zero; ``dwell`` non-negative) must lie in the range of the
    parameter it overrides (``ranges``: name -> (lo, hi)); program speeds must be finite
    and within (0, 1] m/s, fractions within [0, 1].
    """
    for field in ('length', 'target_width', 'target_height', 'layer_height', 'dwell'):
        v = float(getattr(goal, field))
        if field == 'dwell' and v < 0.0 and math.isfinite(v):
            continue  # negative: the parameter, as the action defines it
        if field != 'dwell' and v == 0.0:
            continue
        lo, hi = ranges[field]
        if not (math.isfinite(v) and lo <= v <= hi):
            return '%s = %r is outside [%g, %g]' % (field, v, lo, hi)
    lo, hi = ranges['n_layers']
    if goal.n_layers > hi:
        return 'n_layers = %d is above %d' % (goal.n_layers, hi)
    # the layers the plan derives (target height over layer height, the parameters where
    # the goal leaves them 0) are held to the same limit
    d = defaults or {}
    height = float(goal.target_height) or float(d.get('target_height', 0.0))
    layer_h = float(goal.layer_height) or float(d.get('layer_height', 0.0))
    if height > 0.0 and layer_h > 0.0 and math.ceil(height / layer_h - 1e-9) > hi:
        return ('target_height / layer_height = %g / %g m is %d layers, above %d'
                % (height, layer_h, math.ceil(height / layer_h - 1e-9), hi))
    if goal.strategy and goal.strategy not in STRATEGIES:
        return 'unknown strategy %r' % goal.strategy
    if goal.strategy == 'program':
        n = len(goal.program_layer)
        if n == 0 or not (len(goal.program_fraction) == len(goal.program_torch_speed)
                          == len(goal.program_wire_feed_rate) == n):
            return 'a program needs equal-length program_* arrays'
        speeds = np.concatenate([np.asarray(goal.program_torch_speed, dtype=float),
                                 np.asarray(goal.program_wire_feed_rate, dtype=float)])
        if not np.all(np.isfinite(speeds)) or np.any(speeds <= 0.0) or np.any(speeds > 1.0):
            return 'program speeds must be finite and within (0, 1] m/s'
        f = np.asarray(goal.program_fraction, dtype=float)
        if not np.all(np.isfinite(f)) or np.any(f < 0.0) or np.any(f > 1.0):
            return 'program fractions must be within [0, 1]'
    return None

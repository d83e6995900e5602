"""The build state a sequencer keeps after every layer (a JSON file), free of ROS: a
sequencer restarted mid-build with the same build id resumes from it."""
import json
import math
import os
from typing import Optional, Tuple


def load_state(path: str, build_id: str) -> Tuple[Optional[dict], str]:
    """(the state of an unfinished build `build_id` kept in `path`, or None; why a file
    that is there was not read, or '')."""
    if not path or not os.path.exists(path):
        return None, ''
    try:
        with open(path) as f:
            state = json.load(f)
        if state.get('build_id') != build_id or state['layers_done'] >= state['n_layers']:
            return None, ''
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as err:
        return None, 'ignoring unreadable state file %s: %s' % (path, err)
    return state, ''


def saved_offset(state: dict) -> Tuple[float, str]:
    """(the layer reference's offset kept in a build state, m; why it was not used, or ''):
    a state without one, or with one that is not a finite number, gives 0 (the plan)."""
    offset = state.get('reference_offset', 0.0)
    if isinstance(offset, bool) or not isinstance(offset, (int, float)) or \
            not math.isfinite(offset):
        return 0.0, ('the saved reference_offset %r is not a number; the plan is the '
                     'reference again' % (offset,))
    return float(offset), ''


def save_state(path: str, state: dict) -> None:
    """Write `state` atomically (a crash leaves the old or the new file)."""
    tmp = path + '.tmp'
    with open(tmp, 'w') as f:
        json.dump(state, f)
    os.replace(tmp, path)

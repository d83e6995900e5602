"""Rules of a layer plan that the controller side and the cell side both apply (no ROS
imports): the sequencer, the controller and the robot program check a plan's crater fill
and step an interpass wait by the same numbers as the simulated cell and the in-process
build, so the two sides cannot drift apart."""
import math

__all__ = ['INTERPASS_STEP_S', 'MAX_CRATER_FILL_S', 'MAX_INTERPASS_TEMPERATURE',
           'crater_fill_problem']

#: s, the longest crater fill a plan may name (the arc-on time with the torch at rest)
MAX_CRATER_FILL_S = 10.0
#: degC, the largest interpass temperature a plan may name (below the melt of the alloys)
MAX_INTERPASS_TEMPERATURE = 1500.0
#: s, the step of an interpass wait: one reading of the start point a second
INTERPASS_STEP_S = 1.0


def crater_fill_problem(crater_fill_time, crater_fill_feed_ratio) -> str:
    """Why a plan's crater fill cannot be used (a sentence), or '': t_cf finite in [0,
    MAX_CRATER_FILL_S] s (0: none) and, with t_cf > 0, the feed ratio in [0, 1]."""
    try:
        t, r = float(crater_fill_time), float(crater_fill_feed_ratio)
    except (TypeError, ValueError) as err:
        return 'unreadable crater fill (%s)' % err
    if not (math.isfinite(t) and 0.0 <= t <= MAX_CRATER_FILL_S):
        return 'crater_fill_time %r s is outside [0, %g] s' % (t, MAX_CRATER_FILL_S)
    if t > 0.0 and not (math.isfinite(r) and 0.0 <= r <= 1.0):
        return 'crater_fill_feed_ratio %r is outside [0, 1]' % (r,)
    return ''

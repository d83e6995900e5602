"""The interpass wait, free of ROS: the next layer starts when the temperature at its start
point has fallen to T_ip, no sooner than a least dwell and no later than a longest one.

The sequencer puts the window into the layer plan (`start_time` = the end of the previous
layer + the least dwell, `start_deadline` = + the longest, `interpass_temperature` = T_ip)
and starts the layer at the first reading on `interpass_temperature` within the window
that is at or below T_ip, or at the deadline. A simulator steps its clock one
`STEP_S` at a time from `start_time`, publishing the reading at each step, and stands at
the first one at or below T_ip, as the in-process build (`waam_sim_hw.core.build`) waits.
Between layers the torch rests at the end of the layer just laid, which is the start
point of the next one (the directions alternate)."""
from dataclasses import dataclass
import math
from typing import Optional, Sequence, Tuple

STEP_S = 1.0        # s, the wait's step: one reading a second from start_time on
STALE_S = 2.5       # s, a reading older than this (clock time) does not start a layer
MAX_TEMPERATURE = 1500.0    # degC, the largest T_ip (below the melt of the alloys)


@dataclass(frozen=True)
class InterpassConfig:
    """T_ip in degC (0: off, the fixed dwell) and the [least, longest] dwell in s."""

    temperature: float = 0.0
    dwell_min: float = 10.0
    dwell_max: float = 300.0

    @property
    def active(self) -> bool:
        return self.temperature > 0.0

    def validate(self) -> None:
        """Raise ValueError naming the parameter that is out of its range."""
        t = self.temperature
        if not (math.isfinite(t) and 0.0 <= t <= MAX_TEMPERATURE):
            raise ValueError('interpass_temperature = %r degC is outside [0, %g]'
                             % (t, MAX_TEMPERATURE))
        lo, hi = self.dwell_min, self.dwell_max
        if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo <= hi <= 86400.0):
            raise ValueError('interpass_dwell = [%r, %r] s is not allowed: it must be '
                             '0 <= min <= max <= 86400' % (lo, hi))


def window(t_off: float, dwell: float, config: InterpassConfig, ceil) -> Tuple[float, float]:
    """(start_time, start_deadline) of the next layer after a layer ended at `t_off` s:
    with the wait off both are the fixed dwell's start; `ceil` rounds a time up to the
    control period's grid."""
    if not config.active:
        start = ceil(t_off + dwell)
        return start, start
    return ceil(t_off + config.dwell_min), ceil(t_off + config.dwell_max)


def may_start(now: float, start_time: float, deadline: float, t_ip: float,
              readings: Sequence[Tuple[float, float]]) -> Tuple[bool, float]:
    """Whether the layer may start at clock time `now`, and the reading it starts on (NaN:
    none, at the deadline). `readings`: (stamp s, degC) in arrival order. The newest
    reading counts if it was taken in the window and is at most STALE_S old; a NaN or
    missing reading keeps the layer waiting until the deadline."""
    if now < start_time:
        return False, math.nan
    newest: Optional[Tuple[float, float]] = readings[-1] if readings else None
    if newest is not None and start_time - 1e-6 <= newest[0] <= now + 1e-6 \
            and now - newest[0] <= STALE_S and math.isfinite(newest[1]) \
            and newest[1] <= t_ip:
        return True, float(newest[1])
    return now >= deadline - 1e-6, math.nan

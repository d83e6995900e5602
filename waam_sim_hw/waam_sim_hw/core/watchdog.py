"""The command watchdog of the simulated drivers: the arc must not burn without control.

While the arc burns (or the torch moves under a command) a `process_command` is due every
control period; after `periods` control periods in a row without one the watchdog trips and
the driver makes the cell safe (the power source turns the arc off, the robot stops the
torch, the wire feeder stops the wire). No ROS: the caller feeds it either way:

- counted, one call of `missed_period()` per control period without a command (`cell_sim`,
  which steps the periods itself, in lockstep or free);
- timed, `check(now_ns, armed, wall_ns)` on every tick of a timer on the steady clock (the
  stand-alone drivers): it trips when `periods` control periods of the node clock have
  passed since the later of the last command and the moment the watch was armed (the arc
  went on, the torch started), or, whatever the node clock does, when `wall_limit_ns` of
  monotonic wall time have: a sim clock that stands still (or a node switched to a clock
  that does not run) cannot keep the arc burning longer than that.

Either way `commanded(now_ns, wall_ns)` registers a command.
"""
from typing import Optional

#: ns, the least monotonic wall time a timed watchdog allows without a command: its
#: `periods` control periods, but never less than this (a simulation running slower than
#: real time sends its commands further apart in wall time).
WALL_MIN_NS = 1_000_000_000


def watchdog_reason(periods: int, what: str = 'with the arc on') -> str:
    """The reason a tripped watchdog gives (on `arc_state`, `diagnostics`, in the log)."""
    return 'watchdog: no process_command for %d periods %s' % (periods, what)


class CommandWatchdog:
    """Trips after `periods` control periods of `period_ns` ns in a row without a command
    (0: never)."""

    def __init__(self, periods: int, period_ns: int, what: str = 'with the arc on'):
        if periods < 0 or period_ns <= 0:
            raise ValueError('watchdog periods must be >= 0 and the period > 0, got %r and '
                             '%r ns' % (periods, period_ns))
        self.periods = int(periods)
        self.period_ns = int(period_ns)
        self.what = what
        self.missed = 0             # counted: periods in a row without a command
        self._since_ns = None       # timed: last command, or when the watch was armed
        self._since_wall = None     # the same on the monotonic wall clock
        self.wall_limit_ns = max(self.periods * self.period_ns, WALL_MIN_NS)
        self.trips = 0

    @property
    def enabled(self) -> bool:
        return self.periods > 0

    def commanded(self, now_ns: Optional[int] = None, wall_ns: Optional[int] = None) -> None:
        """A process_command arrived (at `now_ns` on the node clock and `wall_ns` on the
        monotonic clock, timed use)."""
        self.missed = 0
        if now_ns is not None:
            self._since_ns = now_ns
        if wall_ns is not None:
            self._since_wall = wall_ns

    def missed_period(self) -> Optional[str]:
        """Counted use: one more control period with the arc on and no command. Returns the
        reason if the watchdog trips now (the count then starts again), else None."""
        self.missed += 1
        if self.enabled and self.missed >= self.periods:
            n, self.missed = self.missed, 0
            self.trips += 1
            return watchdog_reason(n, self.what)
        return None

    def check(self, now_ns: int, armed: bool, wall_ns: Optional[int] = None) -> Optional[str]:
        """Timed use, on every tick: `armed` says whether a command is due (the arc is on,
        the torch moves under a command), `wall_ns` is the monotonic clock. Returns the
        reason if the watchdog trips now (the count then starts again), else None. A node
        clock that steps back restarts its count; the wall count goes on."""
        if not (armed and self.enabled):
            self._since_ns = self._since_wall = None
            return None
        if wall_ns is not None:
            if self._since_wall is None:
                self._since_wall = wall_ns
            elif wall_ns - self._since_wall >= self.wall_limit_ns:
                self._since_ns = self._since_wall = None
                self.trips += 1
                return watchdog_reason(self.periods, self.what) + \
                    ' (%.1f s of wall time)' % (self.wall_limit_ns * 1e-9)
        if self._since_ns is None or now_ns < self._since_ns:
            self._since_ns = now_ns
            return None
        missed = (now_ns - self._since_ns) // self.period_ns
        if missed >= self.periods:
            self._since_ns = self._since_wall = None
            self.trips += 1
            return watchdog_reason(missed, self.what)
        return None

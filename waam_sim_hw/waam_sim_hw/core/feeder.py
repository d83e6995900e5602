"""Wire feeder hardware model: bounds, quantisation and the applied feed (no ROS)."""
from dataclasses import dataclass
import math


@dataclass(frozen=True)
class FeederParams:
    """Hardware limits of the wire feeder. SI units."""

    min_rate: float = 0.0212      # m/s, slowest feed the synergic line accepts
    max_rate: float = 0.1058      # m/s, fastest feed
    step: float = 0.0001          # m/s, quantisation step of the feed setpoint (0: none)


def apply_feed(commanded: float, params: FeederParams) -> tuple[float, bool]:
    """Return (applied feed [m/s], clipped) for a commanded feed [m/s].

    A non-finite command is treated as the slowest feed and reported as clipped, so the
    hardware never receives it.
    """
    if not math.isfinite(commanded):
        return params.min_rate, True
    clipped = commanded < params.min_rate or commanded > params.max_rate
    rate = min(max(commanded, params.min_rate), params.max_rate)
    if params.step > 0.0:
        rate = round(rate / params.step) * params.step
        rate = min(max(rate, params.min_rate), params.max_rate)
    return rate, clipped

# Copyright 2025 The WAAM closed-loop control authors.
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
Kinematics of the simulated robot along the straight layer path (SI units).

The torch moves along s in [0, L] in the layer direction. Its speed follows the commanded
speed through a first-order lag (`tracking_time_constant`) and an acceleration limit,
and it stops exactly at the path end. `joint_positions` maps the torch position to six
joint angles for a `JointState` stream: a smooth, made-up kinematic stand-in (an
elbow-up arm reaching a line in front of it), not the kinematics of a real robot.
"""
from dataclasses import dataclass
import math

import numpy as np


@dataclass
class RobotParams:
    """Limits of the simulated robot along the path (SI units)."""

    length: float = 0.110                 # m, path length L
    max_speed: float = 0.05               # m/s, fastest torch speed accepted
    accel: float = 0.5                    # m/s^2, acceleration limit along the path
    tracking_time_constant: float = 0.05  # s, first-order speed tracking lag (0: none)
    approach_speed: float = 0.02          # m/s, speed of approach moves (`approach`)


# Geometry of the kinematic stand-in [m]: the path runs along y at distance _REACH in
# front of the base, _TORCH_Z above the shoulder; two links and a wrist offset.
_REACH = 0.9
_TORCH_Z = -0.3
_LINK_2 = 0.76
_LINK_3 = 0.80
_WRIST = 0.10


class SimRobot:
    """Torch kinematics along the straight path: speed tracking, accel limit, path ends."""

    def __init__(self, params: RobotParams | None = None):
        """Create the robot at s = 0, at rest, layer 0, direction +1."""
        self.params = params if params is not None else RobotParams()
        self.layer = 0
        self.s = 0.0                     # m, path position (may be set directly)
        self._direction = 1
        self._speed = 0.0
        self._commanded = 0.0
        self._target = None

    @property
    def speed(self) -> float:
        """Torch speed [m/s] (actual, >= 0, along the motion)."""
        return self._speed

    @property
    def commanded_speed(self) -> float:
        """Torch speed setpoint [m/s] after the speed limit."""
        return self._commanded

    @property
    def direction(self) -> int:
        """Layer direction: +1 (s = 0 -> L) or -1 (L -> 0)."""
        return self._direction

    @property
    def at_end(self) -> bool:
        """True once the torch reached (or passed) the path end of the layer."""
        if self._direction > 0:
            return self.s >= self.params.length
        return self.s <= 0.0

    @property
    def at_start(self) -> bool:
        """True while the torch is at (or before) the start end of the layer."""
        if self._direction > 0:
            return self.s <= 0.0
        return self.s >= self.params.length

    @property
    def approaching(self) -> bool:
        """True while an approach move (`approach`) is under way."""
        return self._target is not None

    def start_layer(self, layer: int, direction: int) -> None:
        """Put the torch at rest at the start end of the layer (s = 0 or L)."""
        if direction not in (1, -1):
            raise ValueError('direction must be +1 or -1, got %r' % (direction,))
        self.layer = int(layer)
        self._direction = direction
        self.s = 0.0 if direction > 0 else self.params.length
        self._speed = 0.0
        self._commanded = 0.0
        self._target = None

    def set_speed(self, v: float) -> None:
        """Command the torch speed [m/s]; clipped to [0, max_speed]."""
        if not math.isfinite(v):
            raise ValueError('torch speed must be finite, got %r' % (v,))
        self._commanded = min(max(v, 0.0), self.params.max_speed)

    def approach(self, s_target: float) -> None:
        """Move to `s_target` [m] at `approach_speed` (arc off), stopping exactly there."""
        if not math.isfinite(s_target):
            raise ValueError('approach target must be finite, got %r' % (s_target,))
        self._target = float(s_target)
        self._commanded = min(self.params.approach_speed, self.params.max_speed)

    def step(self, dt: float) -> None:
        """Advance `dt` seconds: track the commanded speed, move, stop at the path end."""
        if dt <= 0.0:
            return
        p = self.params
        if self._target is not None:
            sign = 1.0 if self._target >= self.s else -1.0
            remaining = abs(self._target - self.s)
        else:
            sign = float(self._direction)
            remaining = p.length - self.s if self._direction > 0 else self.s
        if remaining <= 0.0:
            self._speed = 0.0
            if self._target is not None:
                self._target = None
                self._commanded = 0.0
            return
        tau = p.tracking_time_constant
        goal = self._commanded
        if tau > 0.0:
            goal += (self._speed - self._commanded) * math.exp(-dt / tau)
        dv = min(max(goal - self._speed, -p.accel * dt), p.accel * dt)
        v_new = self._speed + dv
        ds = 0.5 * (self._speed + v_new) * dt
        if ds >= remaining:
            self.s = self._target if self._target is not None else (
                p.length if self._direction > 0 else 0.0)
            self._speed = 0.0
            if self._target is not None:
                self._target = None
                self._commanded = 0.0
            return
        self.s += sign * ds
        self._speed = v_new

    def joint_positions(self, s: float, z: float = 0.0) -> np.ndarray:
        """
        Return six joint angles [rad] for the torch at path position `s` [m].

        `z` [m] raises the torch (layer height). A smooth made-up stand-in for a
        `JointState` stream: base yaw to the point, elbow-up two-link arm to its
        horizontal distance and height, wrist keeping the torch vertical.
        """
        y = s - 0.5 * self.params.length
        q1 = math.atan2(y, _REACH)
        r = math.hypot(_REACH, y) - _WRIST
        zt = _TORCH_Z + z
        c3 = (r * r + zt * zt - _LINK_2 ** 2 - _LINK_3 ** 2) / (2.0 * _LINK_2 * _LINK_3)
        c3 = min(max(c3, -1.0), 1.0)
        q3 = -math.acos(c3)
        q2 = math.atan2(zt, r) - math.atan2(_LINK_3 * math.sin(q3), _LINK_2 + _LINK_3 * c3)
        q5 = -(q2 + q3) - 0.5 * math.pi
        return np.array([q1, q2, q3, 0.0, q5, q1])

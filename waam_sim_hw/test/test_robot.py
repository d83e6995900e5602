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

"""Kinematics of the simulated robot along the layer path."""
import math
import os
import sys

import numpy as np
import pytest

# Source checkout: make the package importable without an install.
sys.path.insert(0, os.path.abspath(os.path.join(os.path.dirname(__file__), '..')))

from waam_sim_hw.core.robot import RobotParams, SimRobot  # noqa: E402


def run(robot, seconds, dt=0.004):
    for _ in range(int(round(seconds / dt))):
        robot.step(dt)


def test_defaults_and_start_positions():
    p = RobotParams()
    assert (p.length, p.max_speed, p.accel, p.tracking_time_constant, p.approach_speed) == (
        0.110, 0.05, 0.5, 0.05, 0.02)
    r = SimRobot()
    r.start_layer(3, -1)
    assert (r.layer, r.direction, r.s, r.speed, r.commanded_speed) == (3, -1, 0.110, 0.0, 0.0)
    assert r.at_start and not r.at_end
    r.start_layer(4, 1)
    assert r.s == 0.0 and r.at_start and not r.at_end
    with pytest.raises(ValueError):
        r.start_layer(5, 0)


def test_first_order_speed_tracking():
    r = SimRobot()
    r.start_layer(0, 1)
    r.set_speed(0.0075)
    run(r, 0.05, dt=0.005)                        # one time constant
    assert r.speed == pytest.approx(0.0075 * (1 - math.exp(-1)), rel=0.02)
    run(r, 0.5, dt=0.005)
    assert r.speed == pytest.approx(0.0075, rel=1e-4)
    expected_s = 0.0075 * (0.55 - 0.05)           # distance lost to the lag: v * tau
    assert r.s == pytest.approx(expected_s, rel=0.01)


def test_acceleration_limit_and_speed_clip():
    r = SimRobot(RobotParams(tracking_time_constant=0.0))
    r.start_layer(0, 1)
    r.set_speed(1.0)                              # clipped to max_speed
    assert r.commanded_speed == 0.05
    speeds = []
    for _ in range(50):
        r.step(0.004)
        speeds.append(r.speed)
    assert np.all(np.diff(speeds) <= 0.5 * 0.004 + 1e-12)
    assert speeds[-1] == pytest.approx(0.05)
    r.set_speed(-1.0)
    assert r.commanded_speed == 0.0
    with pytest.raises(ValueError):
        r.set_speed(float('nan'))


@pytest.mark.parametrize('direction', [1, -1])
def test_stops_exactly_at_the_path_end(direction):
    r = SimRobot()
    r.start_layer(0, direction)
    r.set_speed(0.015)
    for _ in range(10000):
        r.step(0.02)
        if r.at_end:
            break
    assert r.s == (0.110 if direction > 0 else 0.0)
    assert r.speed == 0.0 and r.at_end
    r.step(0.02)                                  # stays at the end
    assert r.s == (0.110 if direction > 0 else 0.0)


def test_path_length_follows_the_params_and_s_can_be_set():
    r = SimRobot()
    r.params.length = 0.05                        # the streaming node updates it from a plan
    r.start_layer(1, -1)
    assert r.s == 0.05
    r.s = -0.01                                    # run-out past the end
    assert r.at_end
    r.step(0.1)
    assert r.s == -0.01 and r.speed == 0.0


def test_approach_moves_to_target_and_stops_there():
    r = SimRobot()
    r.start_layer(0, 1)
    r.approach(0.03)
    assert r.approaching
    run(r, 1.0)
    assert r.approaching
    assert r.speed == pytest.approx(0.02, rel=1e-3)
    run(r, 2.0)
    assert r.s == 0.03 and r.speed == 0.0 and not r.approaching
    r.approach(0.01)                              # backwards too
    run(r, 2.0)
    assert r.s == 0.01 and r.commanded_speed == 0.0
    r.approach(0.01)                              # already there: nothing moves
    run(r, 0.1)
    assert r.s == 0.01 and not r.approaching and r.commanded_speed == 0.0
    with pytest.raises(ValueError):
        r.approach(float('inf'))


def test_joint_positions_are_a_smooth_stand_in():
    r = SimRobot()
    qs = np.array([r.joint_positions(s) for s in np.linspace(-0.02, 0.13, 151)])
    assert qs.shape == (151, 6) and np.all(np.isfinite(qs))
    assert np.max(np.abs(np.diff(qs, axis=0))) < 0.01      # smooth: 1 mm -> < 0.01 rad
    assert np.ptp(qs[:, 0]) > 0.05                         # the base turns along the path
    assert not np.allclose(r.joint_positions(0.05, z=0.03), r.joint_positions(0.05))

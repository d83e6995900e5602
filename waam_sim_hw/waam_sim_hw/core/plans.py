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

"""What the cell takes from a layer plan, checked (a plan is untrusted: a replayed, stale
or hand-made one must neither crash the cell nor move the torch somewhere unplanned).

SI units. Nothing here imports ROS.
"""
import math

__all__ = ['MAX_INTERPASS_WAIT_S', 'MAX_INTERPASS_TEMPERATURE', 'MAX_PATH_M',
           'MAX_CRATER_FILL_S', 'MAX_START_TIME_S', 'crater_fill_problem',
           'interpass_problem', 'plan_problem']

MAX_START_TIME_S = 1.0e9   # s, latest layer start a plan may name (about 31 years)
MAX_PATH_M = 10.0          # m, longest layer path a plan may give
MAX_INTERPASS_TEMPERATURE = 1500.0    # degC, largest interpass temperature a plan may name
MAX_INTERPASS_WAIT_S = 86400.0        # s, longest interpass wait (start_deadline - start_time)
MAX_CRATER_FILL_S = 10.0   # s, longest crater fill a plan may name (the arc-on time at rest)


def plan_problem(active: bool, start_time: float, path_length: float, direction: int) -> str:
    """Why the cell cannot take a plan with these fields (a sentence), or ''. An inactive
    plan (the end of a build) is always readable."""
    if not active:
        return ''
    if not (math.isfinite(start_time) and 0.0 <= start_time <= MAX_START_TIME_S):
        return 'start_time %r s is outside [0, %g] s' % (start_time, MAX_START_TIME_S)
    if not (math.isfinite(path_length) and 0.0 <= path_length <= MAX_PATH_M):
        return 'path_length %r m is outside [0, %g] m' % (path_length, MAX_PATH_M)
    if direction not in (1, -1):
        return 'direction %r is not +1 or -1' % (direction,)
    return ''


def interpass_problem(interpass_temperature: float, start_time: float,
                      start_deadline: float) -> str:
    """Why the cell cannot take a plan's interpass wait (a sentence), or ''. 0: no wait."""
    t = interpass_temperature
    if not (math.isfinite(t) and 0.0 <= t <= MAX_INTERPASS_TEMPERATURE):
        return 'interpass_temperature %r degC is outside [0, %g] degC' % (
            t, MAX_INTERPASS_TEMPERATURE)
    if t > 0.0 and not (math.isfinite(start_deadline) and
                        start_time <= start_deadline <= start_time + MAX_INTERPASS_WAIT_S):
        return ('start_deadline %r s is outside [start_time, start_time + %g] s'
                % (start_deadline, MAX_INTERPASS_WAIT_S))
    return ''


def crater_fill_problem(crater_fill_time: float, crater_fill_feed_ratio: float) -> str:
    """Why the cell cannot take a plan's crater fill (a sentence), or ''. 0 s: none."""
    t, r = crater_fill_time, crater_fill_feed_ratio
    if not (math.isfinite(t) and 0.0 <= t <= MAX_CRATER_FILL_S):
        return 'crater_fill_time %r s is outside [0, %g] s' % (t, MAX_CRATER_FILL_S)
    if t > 0.0 and not (math.isfinite(r) and 0.0 <= r <= 1.0):
        return 'crater_fill_feed_ratio %r is outside [0, 1]' % (r,)
    return ''

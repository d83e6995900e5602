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

"""Bead geometry measurements checked where a layer's record takes them (SI units).

A measurement is untrusted: one outside physical ranges, or a flood of them, must not
become the layer's statistics or the data a model is fine-tuned on. Nothing here imports
ROS.
"""
import math

# the ranges of the data a model learns from (the CSV format's): one definition
from waam_model.core.dataset import DH_LIMIT, WIDTH_MAX

__all__ = ['DH_LIMIT', 'WIDTH_MAX', 'HEIGHT_MAX', 'MIN_SPACING_S', 'geometry_problem']

HEIGHT_MAX = 2.0       # m, tallest wall
S_MARGIN = 0.05        # m, how far beyond the path ends a measurement may lie
MIN_SPACING_S = 0.05   # s, closest two measurements may be stamped (half a control period)


def geometry_problem(valid: bool, layer_height: float, width: float, total_height: float,
                     s: float, stamp_ns: int, newest_ns: int, path_length: float) -> str:
    """Why a bead geometry measurement is not taken (a sentence), or ''.

    Its stamp must be at least MIN_SPACING_S after the newest one taken (`newest_ns`, < 0:
    none yet), s within S_MARGIN of [0, `path_length`]; a valid one must be finite with
    |dh| <= DH_LIMIT, w in (0, WIDTH_MAX] and |total height| <= HEIGHT_MAX. An invalid
    one (the scanner could not read the bead) is taken: the record counts it.
    """
    if newest_ns >= 0 and stamp_ns < newest_ns + int(MIN_SPACING_S * 1e9):
        return ('stamped %.3f s after the newest one (at least %g s apart)'
                % ((stamp_ns - newest_ns) * 1e-9, MIN_SPACING_S))
    if not (math.isfinite(s) and -S_MARGIN <= s <= path_length + S_MARGIN):
        return 's %r m is outside the path [0, %g] m' % (s, path_length)
    if not valid:
        return ''
    if not (math.isfinite(layer_height) and abs(layer_height) <= DH_LIMIT):
        return 'layer_height %r m is outside +-%g m' % (layer_height, DH_LIMIT)
    if not (math.isfinite(width) and 0.0 < width <= WIDTH_MAX):
        return 'width %r m is outside (0, %g] m' % (width, WIDTH_MAX)
    if not (math.isfinite(total_height) and abs(total_height) <= HEIGHT_MAX):
        return 'total_height %r m is outside +-%g m' % (total_height, HEIGHT_MAX)
    return ''

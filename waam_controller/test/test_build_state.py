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

import os
import sys

import pytest

# Source checkout: make the package importable without an install.
sys.path.insert(0, os.path.abspath(os.path.join(os.path.dirname(__file__), '..')))

from waam_controller.core.build_state import load_state, saved_offset, save_state  # noqa: E402


def test_the_layer_reference_offset_survives_a_restart(tmp_path):
    path = str(tmp_path / 'state.json')
    save_state(path, {'build_id': 'b', 'layers_done': 3, 'n_layers': 5,
                      'reference_offset': 0.0012})
    state, why = load_state(path, 'b')
    assert why == '' and saved_offset(state) == (0.0012, '')
    # a state written before the offset was kept: the plan
    assert saved_offset({'layers_done': 3}) == (0.0, '')


@pytest.mark.parametrize('bad', [float('nan'), float('inf'), '0.001', None, True, [0.001]])
def test_a_saved_offset_that_is_not_a_number_falls_back_to_the_plan(bad):
    offset, why = saved_offset({'reference_offset': bad})
    assert offset == 0.0
    assert why.startswith('the saved reference_offset %r is not a number' % (bad,))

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
The process-plant protocol: what the simulated cell needs from any plant.

All quantities in SI units (m, m/s, s) and degrees Celsius. `check_plant` verifies an
object against it (attributes present, methods callable, parameter names as below) and
raises a `TypeError` naming the first member that is missing or wrong.
"""
import inspect
from numbers import Integral, Real
from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Plant(Protocol):
    """A thin-wall WAAM process plant stepped by the simulated cell."""

    length: float   # m, path length L of a layer (default 0.110)
    layer: int      # index of the current (last started) layer

    def reset(self, seed: int | None = None) -> None:
        """Start over: bare substrate at ambient temperature, noise seeded by `seed`."""

    def start_layer(self, layer: int, direction: int) -> None:
        """Open a layer; direction +1: torch runs s = 0 -> L, -1: L -> 0."""

    def step(self, dt: float, s: float, torch_speed: float, wire_feed_rate: float,
             arc_on: bool) -> None:
        """Advance dt [s] (<= 0.1) with the torch at s [m], v_T [m/s] >= 0, v_W [m/s]."""

    def idle(self, dt: float) -> None:
        """Cool dt [s] with the arc off (inter-layer wait; may be long, must be cheap)."""

    def end_layer(self) -> None:
        """Finish the layer: its deposit joins the height map."""

    def surface(self, s: float) -> tuple[float, float, float]:
        """Return (top height, top layer width, previous top height) [m] at s [m], now."""

    def height_map(self) -> tuple[np.ndarray, np.ndarray]:
        """Return (s grid [m], total height [m]) after the finished layers."""

    def width_map(self) -> tuple[np.ndarray, np.ndarray]:
        """Return (s grid [m], width [m] of the most recent layer at each s)."""

    def layer_height_maps(self) -> list[np.ndarray]:
        """Return dh(s) [m] of every finished layer."""

    def layer_width_maps(self) -> list[np.ndarray]:
        """Return w(s) [m] of every finished layer."""

    def temperature_proxy(self, s_torch: float, direction: int) -> float:
        """Return the mean temperature [degC] of the camera spot behind the torch."""


# method name -> parameter names, in order (after self)
PLANT_METHODS = {
    'reset': ('seed',),
    'start_layer': ('layer', 'direction'),
    'step': ('dt', 's', 'torch_speed', 'wire_feed_rate', 'arc_on'),
    'idle': ('dt',),
    'end_layer': (),
    'surface': ('s',),
    'height_map': (),
    'width_map': (),
    'layer_height_maps': (),
    'layer_width_maps': (),
    'temperature_proxy': ('s_torch', 'direction'),
}
# attribute name -> required abstract type
PLANT_ATTRIBUTES = {'length': Real, 'layer': Integral}

_POSITIONAL = (inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD)


def check_plant(obj) -> None:
    """Raise TypeError naming the first protocol member `obj` lacks or gets wrong."""
    for name, kind in PLANT_ATTRIBUTES.items():
        if not hasattr(obj, name):
            raise TypeError('plant has no attribute %r' % name)
        value = getattr(obj, name)
        if isinstance(value, bool) or not isinstance(value, kind):
            raise TypeError('plant attribute %r must be %s, got %r'
                            % (name, kind.__name__.lower(), value))
    if not obj.length > 0:
        raise TypeError("plant attribute 'length' must be > 0, got %r" % obj.length)
    for name, expected in PLANT_METHODS.items():
        method = getattr(obj, name, None)
        if method is None:
            raise TypeError('plant has no method %r' % name)
        if not callable(method):
            raise TypeError('plant member %r is not callable' % name)
        try:
            sig = inspect.signature(method)
        except (TypeError, ValueError) as err:
            raise TypeError('cannot inspect plant method %r: %s' % (name, err)) from None
        params = [p for p in sig.parameters.values() if p.kind in _POSITIONAL]
        names = tuple(p.name for p in params)
        if names[:len(expected)] != expected:
            raise TypeError('plant method %r must take (%s), takes (%s)'
                            % (name, ', '.join(expected), ', '.join(names)))
        extra = [p.name for p in params[len(expected):] if p.default is p.empty]
        extra += [p.name for p in sig.parameters.values()
                  if p.kind is inspect.Parameter.KEYWORD_ONLY and p.default is p.empty]
        if extra:
            raise TypeError('plant method %r has required parameters beyond the protocol: %s'
                            % (name, ', '.join(extra)))
    seed = inspect.signature(obj.reset).parameters['seed']
    if seed.default is seed.empty:
        raise TypeError("plant method 'reset' must give 'seed' a default (None)")


DEFAULT_PLANT = 'waam_sim_hw.core.plant:ThinWallPlant'


def load_plant(spec: str = DEFAULT_PLANT, preset: str = ''):
    """Instantiate the plant class named ``module:Class`` and check it follows the protocol;
    ``panel:SEED`` is the plant of that seed of the plant panel (`core.panel.draw_plant`).

    A class with a ``from_preset(path)`` classmethod gets ``preset`` (``''``: its default).

    Raises:
        ValueError: naming what is wrong (form, import, protocol).
    """
    import importlib
    module_name, _, cls_name = str(spec).partition(':')
    if module_name == 'panel':
        if preset:
            raise ValueError('plant %r takes no material preset (a panel plant)' % spec)
        from waam_sim_hw.core.panel import draw_plant
        try:
            seed = int(cls_name)
        except ValueError:
            raise ValueError('plant %r: the panel seed must be an integer >= 0' % spec) from None
        return draw_plant(seed).plant
    if not module_name or not cls_name:
        raise ValueError('plant %r is not of the form module:Class' % spec)
    try:
        cls = getattr(importlib.import_module(module_name), cls_name)
    except (ImportError, AttributeError) as err:
        raise ValueError('cannot load plant %r (%s)' % (spec, err)) from None
    if hasattr(cls, 'from_preset'):
        plant = cls.from_preset(preset or None)
    elif preset:
        raise ValueError('plant %r takes no material preset (no from_preset)' % spec)
    else:
        plant = cls()
    try:
        check_plant(plant)
    except TypeError as err:
        raise ValueError('plant %r does not follow the plant protocol: %s' % (spec, err)) from None
    return plant

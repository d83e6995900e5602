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
Material and process presets of the thin-wall plant.

`PlantParams` holds every constant of `ThinWallPlant` in SI units (the unit is part of each
field name; temperatures in degrees Celsius). The defaults are the ER316L / 1.2 mm wire /
CMT preset, the same values as `config/material_er316l.yaml`. Every field carries its
allowed range; `PlantParams.from_dict` and `load_preset` reject unknown keys, wrong types
and out-of-range values with a `ValueError` that names the key and the range.
"""
from dataclasses import dataclass, field, fields
import math
import os
from pathlib import Path

import yaml

DEFAULT_PRESET = 'material_er316l'
_CONFIG_DIR = Path(__file__).resolve().parents[2] / 'config'


def _p(default: float, lo: float, hi: float, doc: str):
    return field(default=default, metadata={'range': (lo, hi), 'doc': doc})


@dataclass(frozen=True)
class PlantParams:
    """Constants of the thin-wall plant (SI units, temperatures in degC)."""

    # --- path and numerics --------------------------------------------------------------
    length_m: float = _p(0.110, 0.01, 2.0, 'path length L of a layer')
    grid_spacing_m: float = _p(0.0005, 1e-4, 0.005, 'spacing of the s grid (maps, field)')
    max_substep_s: float = _p(0.02, 1e-3, 0.05, 'largest internal integration step')
    idle_step_s: float = _p(4.0, 0.1, 30.0, 'largest integration step of idle()')
    loss_refresh_s: float = _p(0.1, 0.005, 1.0, 'period of re-linearising radiation')
    # --- wire and deposit ---------------------------------------------------------------
    wire_diameter_m: float = _p(0.0012, 0.0006, 0.003, 'filler wire diameter')
    deposition_efficiency: float = _p(0.99, 0.8, 1.0, 'melted wire that stays in the wall')
    rectangle_fill: float = _p(0.98, 0.7, 1.0,
                               'dh * w / A: bead area counted by the rectangle dh x w')
    max_area_m2: float = _p(8e-5, 1e-6, 1e-3,
                            'pool cross-section cap (torch at rest: overflow)')
    # --- arc (synergic CMT line) --------------------------------------------------------
    arc_power_ref_w: float = _p(2000.0, 100.0, 20000.0, 'arc power at the reference feed')
    arc_power_exponent: float = _p(1.25, 0.5, 2.5, 'P ~ v_W ** exponent along the line')
    arc_efficiency: float = _p(0.8, 0.3, 1.0, 'fraction of arc power entering the wall')
    heat_source_sigma_m: float = _p(0.002, 2e-4, 0.01, 'SD of the gaussian arc heat flux')
    ref_torch_speed_m_s: float = _p(0.0075, 1e-4, 0.1, 'reference (calibration) v_T')
    ref_wire_feed_m_s: float = _p(0.0635, 1e-3, 0.5, 'reference (calibration) v_W')
    # --- material -----------------------------------------------------------------------
    density_kg_m3: float = _p(7900.0, 1000.0, 25000.0, 'density of the alloy')
    specific_heat_j_kgk: float = _p(550.0, 100.0, 2000.0, 'mean specific heat')
    conductivity_w_mk: float = _p(20.0, 1.0, 500.0, 'mean thermal conductivity')
    emissivity: float = _p(0.6, 0.0, 1.0, 'surface emissivity of the hot top band')
    # --- thermal model of the wall ------------------------------------------------------
    band_depth_m: float = _p(0.007, 0.001, 0.05, 'depth of the lumped top band of the wall')
    band_width_m: float = _p(0.0052, 0.001, 0.05, 'wall thickness used by the thermal model')
    band_htc_w_m2k: float = _p(15.0, 0.0, 500.0, 'convection coefficient on the top band')
    side_htc_w_m2k: float = _p(35.0, 0.0, 500.0,
                               'loss coefficient on the wall faces below the band (fin)')
    base_length_m: float = _p(0.004, 1e-4, 0.1,
                              'extra conduction length of the substrate spreading')
    end_loss_reduction: float = _p(0.85, 0.0, 0.95, 'fraction of the wall loss missing at ends')
    end_length_m: float = _p(0.025, 1e-4, 0.1, 'decay length of the end effect')
    substrate_capacity_j_k: float = _p(400.0, 1.0, 1e6, 'heat capacity of the substrate')
    substrate_loss_w_k: float = _p(2.0, 0.0, 1e4, 'substrate loss to table and air')
    ambient_c: float = _p(25.0, -20.0, 60.0, 'ambient and initial temperature')
    max_temperature_c: float = _p(2500.0, 1500.0, 3500.0,
                                  'cap of the band temperature (pool superheat)')
    # --- pool and bead ------------------------------------------------------------------
    pool_length_m: float = _p(0.004, 2e-4, 0.05, 'pool length: spatial lag of the deposit')
    pool_time_constant_s: float = _p(0.8, 0.01, 10.0, 'lag of the pool temperature')
    ref_width_m: float = _p(0.0052, 0.001, 0.05, 'bead width at the reference state')
    ref_pool_temperature_c: float = _p(929.0, 100.0, 3000.0,
                                       'pool temperature at the reference state')
    width_area_exponent: float = _p(0.13, 0.0, 1.0, 'w ~ A ** exponent')
    width_temperature_exponent: float = _p(0.6, 0.0, 2.0, 'w ~ (T_pool - T_amb) ** exponent')
    min_width_m: float = _p(0.0015, 1e-4, 0.01, 'narrowest bead')
    max_width_m: float = _p(0.02, 0.005, 0.1, 'widest bead')
    # --- arc start and end --------------------------------------------------------------
    hot_start_gain: float = _p(0.15, 0.0, 3.0, 'extra melt-off at arc on, relative')
    hot_start_time_s: float = _p(1.0, 0.01, 10.0, 'decay time of the extra melt-off')
    ignition_area_m2: float = _p(1.1e-5, 0.0, 1e-4, 'pool cross-section formed at ignition')
    ignition_superheat_c: float = _p(700.0, 0.0, 3000.0,
                                     'pool temperature above the wall at ignition')
    start_deposit_m3: float = _p(3.2e-9, 0.0, 1e-7,
                                 'wire melted at arc on (stick-out), laid at the start')
    start_deposit_length_m: float = _p(0.0025, 1e-4, 0.05,
                                       'length over which the start deposit is laid')
    crater_length_m: float = _p(0.005, 0.0, 0.05, 'length of the arc-off crater')
    crater_depth: float = _p(0.5, 0.0, 1.0, 'relative height loss at the arc-off point')
    # --- process noise ------------------------------------------------------------------
    width_noise_std: float = _p(0.02, 0.0, 0.5, 'relative SD of the width fluctuation')
    width_noise_length_m: float = _p(0.004, 1e-4, 0.1, 'correlation length along s')
    melt_noise_std: float = _p(0.01, 0.0, 0.5, 'relative SD of the melt-rate fluctuation')
    melt_noise_length_m: float = _p(0.006, 1e-4, 0.1, 'correlation length along s')
    # --- thermal camera -----------------------------------------------------------------
    camera_offset_m: float = _p(0.008, 0.0, 0.05, 'distance of the camera spot behind torch')
    camera_window_m: float = _p(0.001, 0.0, 0.01, 'length of the averaged camera spot')

    def __post_init__(self):
        for f in fields(self):
            _check(f.name, getattr(self, f.name), f.metadata['range'])
        if self.min_width_m >= self.max_width_m:
            raise ValueError("'min_width_m' must be below 'max_width_m'")

    @classmethod
    def from_dict(cls, values: dict) -> 'PlantParams':
        """Build from a mapping of field names (SI units) to numbers; the rest default."""
        if not isinstance(values, dict):
            raise ValueError('a plant preset must be a mapping, got %s' % type(values).__name__)
        known = {f.name: f for f in fields(cls)}
        for key in values:
            if key not in known:
                raise ValueError('unknown plant parameter %r; allowed: %s'
                                 % (key, ', '.join(sorted(known))))
        return cls(**{k: float(_check(k, v, known[k].metadata['range']))
                      for k, v in values.items()})

    @staticmethod
    def describe() -> dict:
        """Return {name: (default, (lo, hi), description)} for every parameter."""
        return {f.name: (f.default, f.metadata['range'], f.metadata['doc'])
                for f in fields(PlantParams)}


def _check(key, value, bounds):
    lo, hi = bounds
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError('plant parameter %r must be a number in [%g, %g], got %r'
                         % (key, lo, hi, value))
    if not (math.isfinite(value) and lo <= value <= hi):
        raise ValueError('plant parameter %r = %r is outside its range [%g, %g]'
                         % (key, value, lo, hi))
    return value


def preset_path(name: str = DEFAULT_PRESET) -> Path:
    """
    Locate a preset: an existing file path, or a name looked up as `<name>.yaml`.

    Names are searched in the source tree's `config/` and in `share/waam_sim_hw/config` of
    every prefix on `AMENT_PREFIX_PATH`. Raises FileNotFoundError if none exists.
    """
    direct = Path(name).expanduser()
    if direct.is_file():
        return direct
    stem = name[:-5] if name.endswith('.yaml') else name
    dirs = [_CONFIG_DIR] + [Path(p) / 'share' / 'waam_sim_hw' / 'config'
                            for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
                            if p]
    for d in dirs:
        for candidate in (d / (stem + '.yaml'), d / ('material_' + stem + '.yaml')):
            if candidate.is_file():
                return candidate
    raise FileNotFoundError('no plant preset %r (searched %s)'
                            % (name, ', '.join(str(d) for d in dirs)))


def load_preset(path_or_name: str | os.PathLike | None = None) -> PlantParams:
    """
    Read a YAML preset (file path or preset name, default the ER316L preset).

    The file holds a flat mapping of `PlantParams` field names to numbers, optionally under
    a top-level `plant:` key. Missing keys keep their defaults.
    """
    path = preset_path(str(path_or_name) if path_or_name else DEFAULT_PRESET)
    with open(path, 'r', encoding='utf-8') as fh:
        data = yaml.safe_load(fh) or {}
    if isinstance(data, dict) and set(data) == {'plant'}:
        data = data['plant']
    try:
        return PlantParams.from_dict(data)
    except ValueError as err:
        raise ValueError('%s: %s' % (path, err)) from None

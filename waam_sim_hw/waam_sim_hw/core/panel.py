"""The plant panel: thin-wall plants drawn reproducibly (seed -> plant) from documented
physics ranges, in three families of different structure, so that a controller setting is
chosen on many plants and reported on plants it was not chosen on.

- ``thin_wall``: `plant.ThinWallPlant` (lumped top band with a fin loss down the wall, pool
  reservoir with a lag, bead width from the pool temperature);
- ``fd_wall``: `fd_plant.FdWallPlant` (finite-difference wall-top temperature over a lumped
  base, width linear in the local temperature, pool fill at arc on, flow into low spots);
- ``rosenthal``: `rosenthal_plant.RosenthalWallPlant` (Rosenthal's moving line source with
  end images, a lumped interpass temperature, parabolic bead cap).

Each family is its plant class built with the drawn constants (`_make`), so a panel plant
behaves as that class: with the torch at rest and the arc on (a crater fill at the path
end) all three lay the wire melted as a mound behind the torch (`wall_maps`), and all
keep a volume ledger (`layer_volumes()`).

`draw_plant(seed)` picks the family from the seed (seed mod 3) and draws every parameter
below uniformly in its range, from a generator seeded by the seed; a drawn plant must pass
`protocol.check_plant` and lay a sensible wall at the nominal input u* = (7.5, 63.5) mm/s
(mid-wall dh in [1.0, 2.6] mm and w in [3.8, 7.5] mm over three layers) that answers the
inputs as a WAAM bead does there (`build.plant_sensitivity` at mid-wall of the third layer,
`PROCESS_SIGNS`: faster travel lays a lower and narrower bead, more wire a higher and wider
one, as on the real ER4043 walls, whose dh falls with v_T, and in the bead-geometry studies
cited below), otherwise the next draw of the same seed's generator is taken. The ranges
and where they come from:

- arc efficiency 0.65-0.90: GMAW and CMT calorimetry (DuPont and Marder, Welding Journal
  74 (1995) 406s; Pépe et al., J. Phys. D 44 (2011) 035201: CMT 0.8-0.9);
- arc power at 3.8 m/min of 1.2 mm steel wire 1.7-2.4 kW, exponent of P ~ v_W 1.0-1.5:
  synergic CMT/pulse lines of 1.2 mm ER316L/ER70S-6 (manufacturers' synergic tables);
- 316L conductivity 15-28 W/mK, specific heat 480-620 J/kgK, rho c 3.8-4.8 MJ/m3K over
  20-1300 degC (Mills, Recommended values of thermophysical properties for selected
  commercial alloys, 2002); thermal diffusivity of the wall top 4-12 mm2/s;
- emissivity 0.3-0.8 (oxidised stainless steel), convection 8-30 W/m2K (free convection,
  Incropera), face loss 20-60 W/m2K (convection with linearised radiation at 300-600 degC);
- melt-pool length 3-6 mm and pool time constants 0.4-1.4 s, bead width 4.7-5.7 mm at u*
  (+-10 %: wire batch, shielding gas, contact-tip distance), width exponents on area and
  pool temperature, cap height 0.15-0.35 of the width: WAAM thin-wall bead studies (Xiong
  et al., Robot. CIM 30 (2014) 154: parabola and arc bead models; Wu et al., Prog. Mater.
  Sci. 2018 review; Lu and Wen, the paper this stack follows); the Rosenthal width's
  exponent on the pool's temperature rise 0.1-0.3, because that rise (read at the pool
  rear) grows about as P(v_W) and falls steeply with v_T: above about 0.4 the width grows
  faster than the cross-section, and the layer falls with more wire and rises with faster
  travel, against the studies above and the real walls;
- the wire melted at arc on 1.5-5 mm3, hot-start gain 0.05-0.30, crater 3-7 mm long taking
  20-70 % at the arc-off point: arc start and crater-fill programs of CMT power sources;
- interpass cooling time 40-90 s doubling over 30-80 mm of wall height, heat retention of
  the cell 0.7-2 (clamping, base plate): interpass temperatures of 150-500 degC at 45 s
  dwell, as measured on steel WAAM walls (Wu et al. 2018);
- width and melt-rate noise 1-4 % and 0.5-2 % (scan-to-scan variation of WAAM walls); the
  camera spot 6-12 mm behind the torch.

The scanner's offset and delay are those of `line_scanner` (not part of the plant).
`TRAINING_SEEDS` are the plants a default may be chosen on, `HELD_OUT_SEEDS` the plants it
is reported on; both are fixed here.
"""
from dataclasses import dataclass, field
from typing import Dict, Iterable, List, Tuple

import numpy as np

from waam_sim_hw.core.fd_plant import FdParams, FdWallPlant, HEAT_PER_WATT
from waam_sim_hw.core.plant import ThinWallPlant
from waam_sim_hw.core.presets import PlantParams
from waam_sim_hw.core.protocol import check_plant
from waam_sim_hw.core.rosenthal_plant import RosenthalParams, RosenthalWallPlant

FAMILIES = ('thin_wall', 'fd_wall', 'rosenthal')
#: plants a default may be chosen on
TRAINING_SEEDS = tuple(range(0, 30))
#: plants a default is reported on (never used to choose one)
HELD_OUT_SEEDS = tuple(range(1000, 1021))
MAX_DRAWS = 20
#: the largest panel seed (a plant seed of cell_sim's range)
MAX_SEED = 2 ** 31 - 1

# family -> {parameter: (low, high)}
RANGES: Dict[str, Dict[str, Tuple[float, float]]] = {
    'thin_wall': {
        'arc_efficiency': (0.65, 0.90),
        'arc_power_ref_w': (1700.0, 2400.0),
        'arc_power_exponent': (1.0, 1.5),
        'specific_heat_j_kgk': (480.0, 620.0),
        'conductivity_w_mk': (15.0, 28.0),
        'emissivity': (0.3, 0.8),
        'band_htc_w_m2k': (8.0, 30.0),
        'side_htc_w_m2k': (20.0, 60.0),
        'end_loss_reduction': (0.6, 0.9),
        'substrate_capacity_j_k': (250.0, 700.0),
        'pool_length_m': (0.003, 0.006),
        'pool_time_constant_s': (0.4, 1.4),
        'ref_width_m': (0.0047, 0.0057),
        'width_area_exponent': (0.08, 0.25),
        'width_temperature_exponent': (0.4, 0.8),
        'hot_start_gain': (0.05, 0.30),
        'start_deposit_m3': (1.5e-9, 5e-9),
        'crater_length_m': (0.003, 0.007),
        'crater_depth': (0.3, 0.7),
        'width_noise_std': (0.01, 0.04),
        'melt_noise_std': (0.005, 0.02),
        'camera_offset_m': (0.006, 0.012),
    },
    'fd_wall': {
        'diffusivity': (4e-6, 1.2e-5),
        'top_loss': (0.02, 0.05),
        'base_gain': (0.003, 0.006),
        'base_loss': (0.003, 0.006),
        'heat_per_watt_scale': (0.8, 1.2),
        'power_ref_w': (1700.0, 2400.0),
        'power_exponent': (1.0, 1.5),
        'fill_start': (0.2, 0.5),
        'fill_time_s': (0.15, 0.5),
        'crater_length_m': (0.003, 0.007),
        'crater_loss': (0.2, 0.7),
        'ref_width_m': (0.0047, 0.0057),
        'width_area_exponent': (0.4, 0.6),
        'width_temperature_gain': (0.3, 0.6),
        'flow_fill': (0.15, 0.45),
        'noise_std': (0.01, 0.04),
        'heat_retention': (0.7, 2.0),
    },
    'rosenthal': {
        'conductivity_w_mk': (16.0, 28.0),
        'volumetric_heat_j_m3k': (3.8e6, 4.8e6),
        'thickness_m': (0.0045, 0.0065),
        'arc_efficiency': (0.65, 0.90),
        'power_ref_w': (1700.0, 2400.0),
        'power_exponent': (1.0, 1.5),
        'pool_rear_m': (0.002, 0.004),
        'heated_depth_m': (0.02, 0.04),
        'cooling_time_s': (40.0, 90.0),
        'cooling_height_m': (0.03, 0.08),
        'deposition_efficiency': (0.95, 0.99),
        'ref_width_m': (0.0047, 0.0057),
        'width_area_exponent': (0.25, 0.45),
        'width_temperature_exponent': (0.1, 0.3),
        'cap_ratio': (0.15, 0.35),
        'start_volume_m3': (1.5e-9, 5e-9),
        'crater_length_m': (0.003, 0.007),
        'crater_loss': (0.2, 0.7),
        'width_noise_std': (0.01, 0.04),
        'melt_noise_std': (0.005, 0.02),
        'camera_offset_m': (0.006, 0.012),
    },
}


@dataclass
class PanelPlant:
    """One drawn plant: its seed, family, the values drawn, and the plant itself."""

    seed: int
    family: str
    values: Dict[str, float]
    plant: object = field(repr=False)
    draws: int = 1

    @property
    def name(self) -> str:
        return '%s-%d' % (self.family, self.seed)


def _make(family: str, values: Dict[str, float]):
    if family == 'thin_wall':
        return ThinWallPlant(PlantParams.from_dict(dict(values)))
    if family == 'fd_wall':
        v = dict(values)
        retention = v.pop('heat_retention')
        v['heat_per_watt'] = HEAT_PER_WATT * v.pop('heat_per_watt_scale')
        return FdWallPlant(heat_retention=retention, params=FdParams().replace(**v))
    if family == 'rosenthal':
        return RosenthalWallPlant(RosenthalParams().replace(**values))
    raise ValueError('unknown plant family %r; allowed: %s' % (family, ', '.join(FAMILIES)))


#: m/s, the nominal input u* = (v_T*, v_W*) a panel plant is drawn for
U_STAR = (0.0075, 0.0635)
#: the process's signs of d [dh, w] / d [v_T, v_W] (rows dh, w; columns v_T, v_W): faster
#: travel lays a lower, narrower bead, more wire a higher, wider one
PROCESS_SIGNS = np.array([[-1, 1], [-1, 1]])
_ENTRY_NAMES = (('dh', 'v_T'), ('dh', 'v_W'), ('w', 'v_T'), ('w', 'v_W'))


def viable(plant) -> str:
    """Why a plant is no thin wall at u*, or '' (three layers at the nominal input; the
    sensitivity is measured at mid-wall of the third, `build.plant_sensitivity`)."""
    from waam_sim_hw.core.build import plant_sensitivity, run_open_loop_build
    from waam_sim_hw.core.robot import RobotParams, SimRobot
    robot = SimRobot(RobotParams(length=plant.length))
    measured = []

    def probe(layer, k, s):
        if layer == 2 and not measured and s >= 0.5 * plant.length:
            measured.append(plant_sensitivity(plant, robot, U_STAR))
        return U_STAR

    run_open_loop_build(plant, robot, n_layers=3, dwell=45.0, seed=0, input_fn=probe)
    s = plant.height_map()[0]
    mid = (s > 0.2 * plant.length) & (s < 0.8 * plant.length)
    dh = float(np.mean([np.mean(h[mid]) for h in plant.layer_height_maps()]))
    w = float(np.mean([np.mean(x[mid]) for x in plant.layer_width_maps()]))
    if not (np.isfinite(dh) and 1.0e-3 <= dh <= 2.6e-3):
        return 'mid-wall dh %.2f mm at u* outside [1.0, 2.6]' % (1e3 * dh)
    if not (np.isfinite(w) and 3.8e-3 <= w <= 7.5e-3):
        return 'mid-wall w %.2f mm at u* outside [3.8, 7.5]' % (1e3 * w)
    if not measured:
        return 'no mid-wall sensitivity measured on the third layer'
    wrong = ['d %s / d %s %s 0' % (o, i, '<=' if sign > 0 else '>=')
             for (o, i), j, sign in zip(_ENTRY_NAMES, measured[0].ravel(), PROCESS_SIGNS.ravel())
             if np.sign(j) != sign]
    if wrong:
        return 'at u* the bead answers against the process: %s' % ', '.join(wrong)
    return ''


def draw_plant(seed: int) -> PanelPlant:
    """The panel plant of `seed` (a non-negative integer): always the same plant."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError('panel seed %r is invalid; allowed: an integer >= 0' % (seed,))
    seed = int(seed)
    family = FAMILIES[seed % len(FAMILIES)]
    rng = np.random.default_rng([seed, 2026])
    why = ''
    for draw in range(1, MAX_DRAWS + 1):
        values = {k: float(rng.uniform(lo, hi)) for k, (lo, hi) in RANGES[family].items()}
        plant = _make(family, values)
        check_plant(plant)
        why = viable(plant)
        if not why:
            plant.reset(0)
            return PanelPlant(seed, family, values, plant, draw)
    raise ValueError('panel seed %d: no viable %s plant in %d draws (%s)'
                     % (seed, family, MAX_DRAWS, why))


def parse_seeds(text: str) -> List[int]:
    """'held-out', 'training', '3', '0-9', '1,4,7-9' -> the seeds (ValueError if bad)."""
    text = (text or '').strip()
    if text == 'held-out':
        return list(HELD_OUT_SEEDS)
    if text == 'training':
        return list(TRAINING_SEEDS)
    seeds: List[int] = []
    for part in text.split(','):
        part = part.strip()
        try:
            if '-' in part:
                a, b = (int(x) for x in part.split('-', 1))
                if b < a or b - a > 10000:
                    raise ValueError
                seeds += list(range(a, b + 1))
            else:
                seeds.append(int(part))
        except ValueError:
            raise ValueError("panel seeds %r are invalid; allowed: 'held-out', 'training', "
                             "N, A-B or a comma-separated list of those" % (text,)) from None
    if not seeds or any(not 0 <= s <= MAX_SEED for s in seeds) or len(seeds) > 10000:
        raise ValueError('panel seeds %r are invalid; allowed: 1 to 10000 seeds in [0, %d]'
                         % (text, MAX_SEED))
    return list(dict.fromkeys(seeds))


def describe(plants: Iterable[PanelPlant]) -> List[dict]:
    return [{'seed': p.seed, 'family': p.family, 'draws': p.draws, 'values': p.values}
            for p in plants]

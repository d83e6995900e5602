"""Every plant family lays the wire melted with the torch at rest and the arc on (a crater
fill at the path end) as a mound near the end, mass conserved, instead of spilling it.

Each case: layers at constant input u* (ideal kinematics), the last one followed by the
torch held at its path end for `HOLD` s with the arc on at v_W = 63.5 mm/s, then
end_layer; compared with the same build without the hold.

The bounds. Of the wire V melted in the hold the first 0.1 s swells the pool
(`wall_maps.POOL_SWELL_S`, 5 %); the mound (about 12 mm long, weight (1 - d / l)^2) has
about 80 % of its volume in the last 5 mm, and the crater there keeps at least 2/3 of it
(it takes up to 70 % at the arc-off point, less further back): so the cross-section of
the last 5 mm holds at least 0.4 V more. On a width law w ~ A^a a cross-section gain dA
raises dh = A / w by about (1 - a) dA / w (w the width after the hold): with a <= 0.6
the mean dh of the last 5 mm rises by at least a quarter of V / (5 mm w); for the default
thin-wall plant (a = 0.13) by half, checked on its own. Rosenthal's bead is a parabolic
cap on the layer below, A = w dh + 2/3 c (w^2 - w_below^2): a mound wider than the layer
below turns much of its gain into overhang, so there only a twentieth is asked (the
panel's widest caps and craters give about a tenth).
"""
import math

import numpy as np
import pytest

from waam_sim_hw.core.fd_plant import FdWallPlant, FdWallPlantHot
from waam_sim_hw.core.panel import _make, draw_plant
from waam_sim_hw.core.plant import ThinWallPlant
from waam_sim_hw.core.rosenthal_plant import RosenthalWallPlant
from waam_sim_hw.core.wall_maps import POOL_SWELL_S

V_T, V_W, DT = 0.0075, 0.0635, 0.02
HOLD = 2.0
END = 0.005                      # m, the end zone
_PANEL = {}


def _panel(seed):
    if seed not in _PANEL:
        _PANEL[seed] = draw_plant(seed)
    p = _PANEL[seed]
    return lambda: _make(p.family, p.values)


FAMILIES = {
    'thin_wall': ThinWallPlant,
    'fd_wall': FdWallPlant,
    'fd_wall_hot': FdWallPlantHot,
    'rosenthal': RosenthalWallPlant,
    'panel_thin_wall': lambda: _panel(0)(),
    'panel_fd_wall': lambda: _panel(1)(),
    'panel_rosenthal': lambda: _panel(2)(),
}


def _build(make, layers, hold=0.0, v_w_hold=V_W, arc=True):
    """`layers` layers at u*; the last one ends with the torch held at its path end."""
    plant = make()
    plant.reset(0)
    for layer in range(layers):
        d = 1 if layer % 2 == 0 else -1
        plant.start_layer(layer, d)
        s = 0.0 if d > 0 else plant.length
        end = plant.length if d > 0 else 0.0
        while s != end:
            plant.step(DT, s, V_T, V_W, True)
            s = min(max(s + d * V_T * DT, 0.0), plant.length)
        if layer == layers - 1:
            for _ in range(int(round(hold / DT))):
                plant.step(DT, end, 0.0, v_w_hold, arc)
        plant.end_layer()
        if layer < layers - 1:
            plant.idle(45.0)
    return plant


def _zones(plant, layers):
    s = plant.height_map()[0]
    d = 1 if (layers - 1) % 2 == 0 else -1
    last = s >= s[-1] - END if d > 0 else s <= s[0] + END
    middle = (s > 0.03) & (s < 0.08)
    return s, last, middle


def _area(plant):
    """Cross-section [m^2] of the last layer along s."""
    if isinstance(plant, ThinWallPlant):
        fill = plant.params.rectangle_fill
        return plant.layer_height_maps()[-1] * plant.layer_width_maps()[-1] / fill
    return plant.layer_area_maps()[-1]


def _closes(vol):
    balance = vol['melted_m3'] + vol['ignition_m3'] - vol['runoff_m3'] - vol['overflow_m3']
    return vol['deposited_m3'] == pytest.approx(balance, rel=1e-9)


@pytest.mark.parametrize('family', sorted(FAMILIES))
@pytest.mark.parametrize('layers', [1, 2])
def test_a_crater_fill_builds_a_mound_at_the_path_end(family, layers):
    make = FAMILIES[family]
    plain = _build(make, layers)
    held = _build(make, layers, HOLD)
    s, last, middle = _zones(held, layers)
    vol, vol0 = held.layer_volumes()[-1], plain.layer_volumes()[-1]
    # (1) the ledger closes, (2) nothing overflows
    assert _closes(vol) and _closes(vol0)
    assert vol['overflow_m3'] == 0.0 and vol0['overflow_m3'] == 0.0
    melted = vol['melted_m3'] - vol0['melted_m3']          # the wire melted in the hold
    assert melted > 0.9 * HOLD * 0.95 * np.pi * 0.0006 ** 2 * V_W
    # all of it is in the wall but the pool's swell at the stop and the crater's share
    kept = vol['deposited_m3'] - vol0['deposited_m3']
    assert 0.6 * melted < kept <= melted
    dh, dh0 = held.layer_height_maps()[-1], plain.layer_height_maps()[-1]
    w, w0 = held.layer_width_maps()[-1], plain.layer_width_maps()[-1]
    # the end holds it: cross-section over the last 5 mm
    ds = np.full(s.size, s[1] - s[0])
    ds[0] = ds[-1] = 0.5 * ds[0]
    assert float(((_area(held) - _area(plain)) * ds)[last].sum()) >= 0.4 * melted
    # (3) higher and (4) wider at the end, (5) the middle as it was
    gain = float(dh[last].mean() - dh0[last].mean())
    share = 0.05 if 'rosenthal' in family else 0.25
    assert gain >= share * melted / (END * float(w[last].mean()))
    assert w[last].mean() > w0[last].mean()
    assert np.array_equal(dh[middle], dh0[middle]) and np.array_equal(w[middle], w0[middle])
    assert np.all(np.isfinite(dh)) and np.all(dh >= 0.0)
    top, width, below = held.surface(s[last][0])
    assert top >= below and width > 0.0


@pytest.mark.parametrize('layers', [1, 2])
def test_the_thin_wall_plant_holds_half_the_hold_in_the_last_5_mm(layers):
    plain = _build(ThinWallPlant, layers)
    held = _build(ThinWallPlant, layers, HOLD)
    s, last, _ = _zones(held, layers)
    ds = np.full(s.size, s[1] - s[0])
    ds[0] = ds[-1] = 0.5 * ds[0]
    melted = held.layer_volumes()[-1]['melted_m3'] - plain.layer_volumes()[-1]['melted_m3']
    assert float(((_area(held) - _area(plain)) * ds)[last].sum()) >= 0.5 * melted
    gain = (held.layer_height_maps()[-1] - plain.layer_height_maps()[-1])[last].mean()
    assert gain >= 0.5 * melted / (END * held.layer_width_maps()[-1][last].mean())


@pytest.mark.parametrize('family', sorted(FAMILIES))
def test_the_longest_crater_fill_does_not_overflow_and_a_longer_one_lays_more(family):
    make = FAMILIES[family]
    plain = _build(make, 1)
    _, last, _ = _zones(plain, 1)
    gains = []
    for hold, v_w in ((0.5, V_W), (HOLD, V_W), (3.0, 0.1058)):
        held = _build(make, 1, hold, v_w)
        vol = held.layer_volumes()[-1]
        assert _closes(vol) and vol['overflow_m3'] == 0.0
        gains.append(float((held.layer_height_maps()[-1]
                            - plain.layer_height_maps()[-1])[last].mean()))
    assert 0.0 < gains[0] < gains[1] < gains[2]


@pytest.mark.parametrize('family', sorted(FAMILIES))
def test_a_hold_with_the_arc_off_or_shorter_than_the_pool_swell_lays_nothing(family):
    make = FAMILIES[family]
    plain = _build(make, 2)
    for hold, arc in ((HOLD, False), (POOL_SWELL_S - DT, True)):
        held = _build(make, 2, hold, arc=arc)
        for a, b in ((held.layer_height_maps(), plain.layer_height_maps()),
                     (held.layer_width_maps(), plain.layer_width_maps())):
            assert all(np.array_equal(x, y) for x, y in zip(a, b))
        assert np.array_equal(held.height_map()[1], plain.height_map()[1])
        vol, vol0 = held.layer_volumes()[-1], plain.layer_volumes()[-1]
        assert vol['deposited_m3'] == vol0['deposited_m3'] and _closes(vol)
        if not arc:
            assert vol == vol0


def _start(make, direction, accel):
    """One layer from rest at `accel` m/s^2 (inf: at the travel speed from the first
    step), 250 Hz steps: (layer dh, layer w, distance of each grid point from the start)."""
    plant = make()
    plant.reset(0)
    plant.start_layer(0, direction)
    dt, v = 0.004, 0.0
    s = 0.0 if direction > 0 else plant.length
    end = plant.length - s
    while (end - s) * direction > 0.0:
        v = min(V_T, v + accel * dt)
        plant.step(dt, s, v, V_W, True)
        s = min(max(s + direction * v * dt, 0.0), plant.length)
    plant.end_layer()
    x = plant.height_map()[0]
    start = x[0] if direction > 0 else x[-1]
    return plant.layer_height_maps()[0], plant.layer_width_maps()[0], np.abs(x - start)


@pytest.mark.parametrize('family', sorted(FAMILIES))
@pytest.mark.parametrize('direction', [1, -1])
def test_a_robot_accelerating_from_rest_lays_no_tower_at_the_start_point(family, direction):
    """cell_sim's robot leaves the start point at a fraction of the travel speed (here
    0.05 m/s^2: 0.15 s to it): the point it starts from must not take the bead of
    cross-section melt / speed of that first step (a tower one grid point wide at the
    area cap), but about what a start at the travel speed lays over its first 2 mm (a
    plant's own start hump included)."""
    dh, w, d = _start(FAMILIES[family], direction, 0.05)
    dh_v, w_v, _ = _start(FAMILIES[family], direction, math.inf)
    first = d < 0.002
    start = int(np.argmin(d))
    assert dh[start] <= 1.25 * float(np.max(dh_v[first])), (dh[start], dh_v[first])
    assert w[start] <= 1.25 * float(np.max(w_v[first])), (w[start], w_v[first])

"""A 2-layer baseline build through the Fronius driver and its Modbus fake
(`waam build --power-source fronius`: controller -> process_command -> driver -> Modbus TCP
-> the fake's feeder -> its actual feed -> the plant) completes with safe commands, and its
layers have the geometry of the same build with the simulated feeder.

Tolerance. The plant, its noise and the commands are the same; what differs is the feed in
the first periods of a layer: the fake's feeder follows the setpoint with a 50 ms lag and a
2 m/s^2 ramp on wall time (the driver gives each command one control period of wall time),
so period 0 gets about 35-50 mm/s instead of 63.5 (how much depends on how soon the first
command follows arc stable on the loaded machine) and period 1 about 61; from period 3 on
the feed is the setpoint to 0.01 m/min (the register's resolution, exact at 63.5 mm/s).
The smaller start deposit narrows the bead by up to 0.3 mm over the first 20-30 mm of a
layer (the pool and the hot start settle in about 3 s) and reaches further only through
the thermal field, at the micrometre level. So:

- per layer, mean dh and mean width within 1.5 % (a 0.2 s feed deficit in a 14.7 s layer;
  seen: 0.7 % at most);
- height SD and width SD within 0.1 mm, and above 0: the start narrowing is a large part
  of a first layer's width SD (0.16 mm), so a relative bound would measure the feeder's lag
  (seen: 0.06 mm at most, layer 0's width SD; layer 1 within 0.03 mm);
- mid-wall (35 mm from both ends) every period's dh and width within 20 um (1 % of dh;
  seen: 6 um at most).
"""
import numpy as np
import pytest

from test_graph_build import check_commands, read_bag, run_build

pytest.importorskip('pymodbus')
pytestmark = pytest.mark.slow

LAYERS = 2                # the layers of conftest's baseline_build
MID_EXCLUSION = 0.035     # m from each end of the 0.11 m wall
MEAN_RTOL, SD_ATOL, MID_ATOL = 0.015, 1e-4, 2e-5


@pytest.fixture(scope='module')
def builds(tmp_path_factory, baseline_build):
    fronius = run_build(tmp_path_factory.mktemp('fronius_graph'), 'baseline', layers=LAYERS,
                        extra=('--power-source', 'fronius'))
    return baseline_build, fronius


def _geometry(topics, layer):
    g = np.array([[m.s, m.layer_height, m.width] for _, m in topics['/bead_geometry']
                  if m.valid and m.layer == layer])
    return g[np.argsort(g[:, 0])]


def test_build_through_the_driver_and_the_fake_completes(builds):
    _, (result, out, stdout) = builds
    assert result['success'] and result['layers_done'] == LAYERS, stdout
    assert all(code == 0 for code in result['exit_statuses'].values()), result['exit_statuses']
    topics = read_bag(result['bag'])
    by_layer = check_commands(topics, 'baseline')
    assert sorted(by_layer) == list(range(LAYERS))
    log = (out / 'logs' / 'cell_sim.log').read_text()
    assert 'no command for period' not in log and 'no wire_feed_state' not in log, log
    assert 'Fronius TPS/i at 127.0.0.1' in (out / 'logs' / 'fronius_power_source.log'
                                            ).read_text()
    # the boundaries come from the driver and carry the fake's actual feed
    feeds = [m for _, m in topics['/wire_feed_state'] if m.arc_on]
    for layer in range(LAYERS):
        periods = [m.period for m in feeds if m.layer == layer]
        assert periods == list(range(len(periods))), layer
    steady = np.array([m.applied for m in feeds if m.period >= 5])
    assert np.allclose(steady, 0.0635, atol=2e-4), (steady.min(), steady.max())
    starts = [m.applied for m in feeds if m.period == 1]
    assert len(starts) == LAYERS and all(0.0 < a < 0.0635 for a in starts), starts


def test_layer_statistics_match_the_simulated_feeder(builds):
    (sim, _, _), (fronius, _, _) = builds
    print('\nlayer  dh sim/fronius [mm]   w sim/fronius [mm]   h_sd sim/fronius [mm]   '
          'w_sd sim/fronius [mm]')
    for a, b in zip(sim['layers'], fronius['layers']):
        print('%5d  %.4f %.4f  %.4f %.4f  %.4f %.4f  %.4f %.4f' % (
            a['layer'], a['mean_layer_height'] * 1e3, b['mean_layer_height'] * 1e3,
            a['mean_width'] * 1e3, b['mean_width'] * 1e3, a['height_sd'] * 1e3,
            b['height_sd'] * 1e3, a['width_sd'] * 1e3, b['width_sd'] * 1e3))
    assert len(fronius['layers']) == len(sim['layers']) == LAYERS
    for a, b in zip(sim['layers'], fronius['layers']):
        assert a['layer'] == b['layer'] and a['direction'] == b['direction']
        for key in ('mean_layer_height', 'mean_width'):
            assert b[key] == pytest.approx(a[key], rel=MEAN_RTOL), (a['layer'], key)
        for key in ('height_sd', 'width_sd'):
            assert b[key] > 0.0 and abs(b[key] - a[key]) <= SD_ATOL, (
                a['layer'], key, a[key], b[key])


def test_mid_wall_geometry_is_the_simulated_feeders(builds):
    (sim, _, _), (fronius, _, _) = builds
    ta, tb = read_bag(sim['bag']), read_bag(fronius['bag'])
    for layer in range(LAYERS):
        a, b = _geometry(ta, layer), _geometry(tb, layer)
        # the same windows: mid-wall at the same positions (near arc on, where the fake's
        # feeder lags, a window may hold one laser line more or less and move by half a
        # line's spacing)
        assert a.shape == b.shape
        mid = (a[:, 0] > MID_EXCLUSION) & (a[:, 0] < 0.11 - MID_EXCLUSION)
        assert mid.sum() > 40
        assert np.allclose(a[mid, 0], b[mid, 0], atol=1e-9), layer
        assert np.abs(a[mid, 1:] - b[mid, 1:]).max() <= MID_ATOL, layer

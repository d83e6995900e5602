"""`waam offline --panel`: every strategy on every panel plant, per-plant rows, the medians and
the ratios to the baseline on the same plant, the box plot; bad panels refused."""
import json
import statistics

import pytest

from waam_tools.cli import main


def test_offline_panel_writes_per_plant_figures_ratios_and_the_plot(tmp_path, capsys):
    out, png = tmp_path / 'panel.json', tmp_path / 'panel.png'
    assert main(['offline', '--panel', '0-2', '--layers', '2', '--strategies',
                 'baseline,rnn_adaptive', '--json', str(out), '--plot', str(png),
                 '--sensitivity-every', '20']) == 0
    text = capsys.readouterr().out
    assert 'panel of 3 plants' in text and 'worst h / base' in text
    assert "as the plant's own" in text and '| plant ' in text
    doc = json.loads(out.read_text())
    assert doc['seeds'] == [0, 1, 2]
    assert [p['family'] for p in doc['plants']] == ['thin_wall', 'fd_wall', 'rosenthal']
    res = doc['results']
    assert sorted((r['seed'], r['strategy']) for r in res) == [
        (s, k) for s in (0, 1, 2) for k in ('baseline', 'rnn_adaptive')]
    base = {r['seed']: r['summary']['mean_height_sd'] for r in res if r['strategy'] == 'baseline'}
    ratios = [r['summary']['mean_height_sd'] / base[r['seed']] for r in res
              if r['strategy'] == 'rnn_adaptive']
    entry = next(e for e in doc['summary'].values() if e['strategy'] == 'rnn_adaptive')
    assert entry['median_height_ratio'] == pytest.approx(statistics.median(ratios))
    assert entry['worst_height_ratio'] == pytest.approx(max(ratios))
    assert entry['height_below_baseline'] == pytest.approx(
        sum(r < 1.0 for r in ratios) / 3)
    assert png.stat().st_size > 1000
    for r in res:   # the signs compared on the model strategy's builds only
        assert (r['sensitivity'] is None) == (r['strategy'] == 'baseline')
        if r['sensitivity'] is not None:
            assert r['sensitivity']['periods'] > 0 and 0.0 <= r['sensitivity']['w/v_W'] <= 1.0


@pytest.mark.parametrize('argv', [['--panel', 'x'], ['--panel', '3-1'],
                                  ['--plot', 'p.png'], ['--panel', '0', '--jobs', '0'],
                                  ['--summary-from', '0'], ['--summary-from', '2']])
def test_offline_panel_refuses_bad_arguments(argv, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(['offline', '--layers', '1', '--strategies', 'baseline'] + argv) == 2
    assert 'waam offline' in capsys.readouterr().err


def test_summary_from_averages_the_later_layers_only(tmp_path):
    """--summary-from K: the figures over layers K to the last; the build is the same."""
    import numpy as np
    from waam_sim_hw.core.panel import draw_plant
    from waam_tools.core.closed_loop import simulate_build
    out = tmp_path / 'panel.json'
    assert main(['offline', '--panel', '1', '--layers', '3', '--strategies', 'baseline',
                 '--summary-from', '2', '--json', str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc['summary_from'] == 2
    got = doc['results'][0]['summary']
    res = simulate_build('baseline', n_layers=3, plant=draw_plant(1).plant)
    want = float(np.mean([st.height_sd for st in res.stats[1:]]))
    assert got['layers'] == 2 and got['mean_height_sd'] == pytest.approx(want, rel=1e-9)
    assert got['mean_height_sd'] != pytest.approx(res.summary['mean_height_sd'], rel=1e-6)

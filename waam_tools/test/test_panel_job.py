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
                                  ['--plot', 'p.png'], ['--panel', '0', '--jobs', '0']])
def test_offline_panel_refuses_bad_arguments(argv, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(['offline', '--layers', '1', '--strategies', 'baseline'] + argv) == 2
    assert 'waam offline' in capsys.readouterr().err

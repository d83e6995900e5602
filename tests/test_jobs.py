"""The long jobs end to end in small: a one-wall campaign gives a bag that training reads,
and a two-strategy experiment gives its bags, the SD table and a report from the bags."""
import json
import os
import subprocess
import sys

import pytest

pytest.importorskip('rclpy')
from conftest import next_domain_id  # noqa: E402


def waam(*args, timeout=600):
    proc = subprocess.run([sys.executable, '-m', 'waam_tools.cli'] + list(args),
                          capture_output=True, text=True, timeout=timeout)
    return proc.returncode, proc.stdout + proc.stderr


def test_campaign_wall_trains(tmp_path):
    out = tmp_path / 'campaign'
    code, log = waam('campaign', '--walls', '10', '--layers', '1', '--dwell', '2', '--out',
                     str(out), '--json', str(tmp_path / 'c.json'), '--domain-id',
                     str(next_domain_id()))
    assert code == 0, log
    summary = json.load(open(tmp_path / 'c.json'))
    assert [w['layers_done'] for w in summary['walls']] == [1]
    from waam_model.data.sources import load_sequences
    seqs = load_sequences([summary['bags']])
    assert len(seqs) == 1 and len(seqs[0]) > 50
    v_t = seqs[0].u[:, 0]
    assert v_t.max() - v_t.min() > 0.001  # the program varies the torch speed in the layer


def test_in_process_campaign_writes_a_csv_that_trains(tmp_path):
    out = tmp_path / 'campaign'
    code, log = waam('campaign', '--in-process', '--walls', '3', '10', '--layers', '2',
                     '--dwell', '5', '--out', str(out), '--json', str(tmp_path / 'c.json'))
    assert code == 0, log
    summary = json.load(open(tmp_path / 'c.json'))
    assert [w['layers_done'] for w in summary['walls']] == [2, 2]
    assert summary['csv'] == str(out / 'campaign.csv') and not (out / 'bags').exists()
    from waam_model.core.dataset import read_csv
    seqs = read_csv(summary['csv'])
    assert sorted({q.build for q in seqs}) == sorted(w['build_id'] for w in summary['walls'])
    assert [q.layer for q in seqs] == [0, 1, 0, 1]
    code, log = waam('train', summary['csv'], '--epochs', '3', '--no-progress',
                     '--out', str(tmp_path / 'train'))
    assert code == 0, log
    assert (tmp_path / 'train' / 'rnn16.pt').exists() and 'loglog' in log
    # a context model judged in closed loop beside a paper-input model of the same split
    js = tmp_path / 'ctx.json'
    code, log = waam('train', summary['csv'], '--epochs', '3', '--size', '4', '--no-progress',
                     '--model-inputs', 'context', '--closed-loop-check', '2',
                     '--out', str(tmp_path / 'ctx'), '--json', str(js))
    assert code == 0, log
    check = json.load(open(js))['control_check']
    loop = check['closed_loop']
    assert loop['layers'] == 2 and loop['against'] == 'paper_inputs'
    for key in ('model', 'paper_inputs', 'baseline'):
        assert 0.0 < loop[key]['height_sd'] < 0.01 and 0.0 < loop[key]['width_sd'] < 0.01, key
    mine, other = loop['model'], loop['paper_inputs']
    assert loop['passed'] == (mine['height_sd'] <= other['height_sd']
                              and mine['width_sd'] <= other['width_sd'])
    signs = all(v >= 0.95 for k, v in check.items() if '/' in k)
    assert check['fit_for_control'] == (signs and loop['passed'])
    assert 'closed loop, 2 layers' in log
    from waam_model.core.io import load_model
    assert load_model(tmp_path / 'ctx' / 'rnn4.pt')[1]['control_check'] == check


def test_experiment_writes_bags_table_and_report(tmp_path):
    out = tmp_path / 'exp'
    code, log = waam('experiment', '--strategies', 'baseline,rnn', '--layers', '1',
                     '--dwell', '2', '--out', str(out), '--json', str(tmp_path / 'e.json'),
                     '--domain-id', str(next_domain_id()))
    assert code == 0, log
    assert 'height(EX)' in log and 'rnn' in log
    res = json.load(open(tmp_path / 'e.json'))
    assert [b['strategy'] for b in res['builds']] == ['baseline', 'rnn']
    assert sorted(os.listdir(res['bags'])) == ['00-baseline', '01-rnn']
    report = open(os.path.join(res['report'], 'report.md')).read()
    assert 'Height and width standard deviation' in report
    again = tmp_path / 'again'
    code, log = waam('evaluate', res['bags'], '--out', str(again))
    assert code == 0, log
    a = json.load(open(os.path.join(res['report'], 'report.json')))
    b = json.load(open(again / 'report.json'))
    assert a['sd_table'] == b['sd_table']

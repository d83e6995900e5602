"""`ros2 launch waam_tools waam_sim.launch.py` starts the graph of `waam bringup`.

`launch` itself is not installable here, so the launch file is checked in two parts: it
takes its processes from `waam_tools.graph.launch_graph` and declares every argument
of it (read from its source), and `launch_graph` gives, for the same options, the command
lines that a running `waam bringup` started, with the same parameter files and the same
values set over them."""
import ast
import os
import sys

import psutil
import pytest
import yaml

sys.path.insert(0, os.path.join(os.path.dirname(__file__), 'helpers'))
from procs import Proc  # noqa: E402

from waam_tools.graph import LAUNCH_ARGUMENTS, launch_graph  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
LAUNCH_FILE = os.path.join(HERE, '..', 'waam_tools', 'launch', 'waam_sim.launch.py')
# bringup options with no launch argument: how long to wait, and the traffic probe
BRINGUP_ONLY = {'startup_timeout', 'show'}
RENAMED = {'no_sim': 'sim'}


def test_the_launch_file_takes_the_graph_and_the_arguments_from_launch_graph():
    tree = ast.parse(open(LAUNCH_FILE).read())
    imported = {a.name for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)
                and node.module == 'waam_tools.graph' for a in node.names}
    assert {'launch_graph', 'LAUNCH_ARGUMENTS'} <= imported
    called = {n.func.id for n in ast.walk(tree) if isinstance(n, ast.Call)
              and isinstance(n.func, ast.Name)}
    assert {'launch_graph', 'DeclareLaunchArgument', 'OnProcessExit', 'Shutdown'} <= called
    # no node of its own: every process comes from the graph's commands
    modules = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)} | {
        a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    assert 'Node' not in called and not any(m.startswith('launch_ros') for m in modules)


def test_every_bringup_option_is_a_launch_argument():
    from waam_tools.cli import make_parser
    sub = next(a for a in make_parser()._actions if a.dest == 'job')
    options = {a.dest for a in sub.choices['bringup']._actions if a.dest != 'help'}
    options = {RENAMED.get(o, o) for o in options - BRINGUP_ONLY}
    assert options == set(LAUNCH_ARGUMENTS)


def test_launch_graph_refuses_bad_arguments(tmp_path):
    for values, why in (({'seed': '-1'}, 'seed'), ({'seed': 'x'}, 'seed'),
                        ({'real_time_factor': 'nan'}, 'real_time_factor'),
                        ({'sim': 'maybe'}, 'sim'), ({'namespace': '9cell'}, 'namespace'),
                        ({'power_source': 'tig'}, 'power source'),
                        ({'params_dir': str(tmp_path / 'none')}, 'params_dir'),
                        ({'domain_id': '300'}, 'domain_id'), ({'colour': 'red'}, 'colour')):
        with pytest.raises(ValueError, match=why):
            launch_graph(dict(values, out=str(tmp_path / 'run')))


@pytest.mark.slow
def test_launch_graph_runs_what_bringup_runs(domain_id, tmp_path):
    options = {'seed': '3', 'namespace': 'cellP', 'real_time_factor': '2.5'}
    run = tmp_path / 'bringup'
    p = Proc([sys.executable, '-m', 'waam_tools.cli', 'bringup', '--out', str(run),
              '--seed', '3', '--namespace', 'cellP', '--real-time-factor', '2.5'],
             domain_id, str(tmp_path / 'bringup.log'))
    try:
        assert p.wait_for('node graph up', 120.0), p.output()[-3000:]
        kids = psutil.Process(p.proc.pid).children(recursive=True)
        started = {}
        for c in kids:
            cmd = c.cmdline()
            exe = next((a for a in cmd if '/lib/waam_' in a), None)
            if exe:
                started[os.path.basename(exe)] = cmd[cmd.index(exe):]
    finally:
        p.interrupt(30.0)
    launched = launch_graph(dict(options, out=str(tmp_path / 'launch'),
                                 domain_id=str(domain_id))).commands()
    assert set(started) == set(launched) and len(launched) >= 6, (started, launched)
    for name, cmd in launched.items():
        theirs = [a.replace(str(run), str(tmp_path / 'launch')) for a in started[name]]
        assert theirs == cmd, name
        for a, b in zip(started[name], cmd):
            if a.endswith('.params.yaml'):   # the values set over the YAML files
                assert yaml.safe_load(open(a).read().replace(str(run), str(
                    tmp_path / 'launch'))) == yaml.safe_load(open(b)), name

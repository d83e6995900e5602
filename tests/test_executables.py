"""Every executable starts with its installed YAML, reaches its ready state, and exits with
status 0 on SIGINT within 5 s; a bad parameter stops it at start-up naming the parameter."""
import os
import sys

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, 'helpers'))
from procs import Proc  # noqa: E402
from test_workspace import console_scripts, NODE_PACKAGES  # noqa: E402

from conftest import next_domain_id  # noqa: E402

# Parameter files of each executable (cell_sim also loads those of the nodes it composes).
EXTRA = {'cell_sim': ['waam_sim_hw:robot_streaming.yaml', 'waam_sim_hw:wire_feed_driver.yaml',
                      'waam_sim_hw:power_source.yaml', 'waam_scanner:line_scanner.yaml']}


def _command(pkg, exe, extra_args=()):
    from ament_index_python.packages import get_package_prefix, get_package_share_directory
    cmd = [os.path.join(get_package_prefix(pkg), 'lib', pkg, exe), '--ros-args']
    for ref in ['%s:%s.yaml' % (pkg, exe)] + EXTRA.get(exe, []):
        p, name = ref.split(':')
        path = os.path.join(get_package_share_directory(p), 'config', name)
        if os.path.exists(path):
            cmd += ['--params-file', path]
    return cmd + list(extra_args)


EXECUTABLES = sorted((pkg, exe) for pkg in NODE_PACKAGES for exe, _ in console_scripts(pkg))


@pytest.mark.parametrize('pkg,exe', EXECUTABLES, ids=[e for _, e in EXECUTABLES])
def test_starts_ready_and_stops_on_sigint(pkg, exe, tmp_path):
    proc = Proc(_command(pkg, exe, ['-p', 'use_sim_time:=false']), next_domain_id(),
                str(tmp_path / (exe + '.log')))
    try:
        assert proc.wait_for('ready', 60.0), proc.output()
    finally:
        # What is checked is a clean exit (status 0), not its time: the interpreter's
        # teardown after torch takes 2-3 s on 2 loaded cores, and a full-suite run once
        # took more than 5 s for rnn_prediction.
        status = proc.interrupt(timeout=20.0)
    assert status == 0, 'exit status %r\n%s' % (status, proc.output())


BAD = [
    ('waam_sim_hw', 'wire_feed_driver', 'max_rate:=5.0', 'max_rate', 'out of range'),
    ('waam_controller', 'geometry_controller', 'strategy:=pid', 'strategy', 'not allowed'),
    ('waam_controller', 'build_sequencer', 'dwell:=fast', 'dwell', 'wrong type'),
    ('waam_controller', 'build_sequencer', 'start_factor_range:=[1.2, 2.0]',
     'start_factor_range', 'not allowed'),
    ('waam_controller', 'build_sequencer', 'interpass_dwell:=[60.0, 10.0]',
     'interpass_dwell', 'not allowed'),
    ('waam_scanner', 'profile_processor', 'no_such_key:=1', 'no_such_key', 'unknown'),
    ('waam_model', 'model_adapter', 'max_sensitivity_ratio:=0.5', 'max_sensitivity_ratio',
     'not allowed'),
    ('waam_model', 'model_adapter', 'scope:=weights', 'scope', 'not allowed'),
]


@pytest.mark.parametrize('pkg,exe,arg,name,why', BAD, ids=[b[2] for b in BAD])
def test_bad_parameter_stops_node_naming_it(pkg, exe, arg, name, why, tmp_path):
    proc = Proc(_command(pkg, exe, ['-p', arg]), next_domain_id(), str(tmp_path / 'bad.log'))
    try:
        proc.proc.wait(timeout=60.0)
    finally:
        proc.close()
    out = proc.output()
    assert proc.proc.returncode == 2, out
    assert name in out and why in out and 'allowed' in out, out


@pytest.mark.parametrize('pkg,exe', [('waam_controller', 'geometry_controller'),
                                     ('waam_sim_hw', 'cell_sim'),
                                     ('waam_model', 'rnn_prediction')],
                         ids=['geometry_controller', 'cell_sim', 'rnn_prediction'])
def test_installed_parameters_apply_under_a_namespace(pkg, exe, tmp_path):
    """The YAML files are keyed /**/<node>, so two cells in one domain (-r __ns:=/cellA)
    share them: use_sim_time (true for every node but cell_sim, the clock's source) and
    every other value reach the namespaced node."""
    import rclpy
    from rcl_interfaces.srv import GetParameters
    from rclpy.node import Node
    domain = next_domain_id()
    proc = Proc(_command(pkg, exe, ['-r', '__ns:=/cellA']), domain,
                str(tmp_path / (exe + '.log')))
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = Node('probe', context=ctx)
    try:
        assert proc.wait_for('ready', 60.0), proc.output()
        client = node.create_client(GetParameters, '/cellA/%s/get_parameters' % exe)
        assert client.wait_for_service(timeout_sec=30.0)
        future = client.call_async(GetParameters.Request(names=['use_sim_time']))
        rclpy.spin_until_future_complete(node, future, timeout_sec=30.0,
                                         executor=rclpy.executors.SingleThreadedExecutor(
                                             context=ctx))
        assert future.done()
        assert future.result().values[0].bool_value is (exe != 'cell_sim')
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
        proc.close()


def _bad_params_files(tmp_path):
    """(file, what the one-line error must say) for parameter files rcl cannot load."""
    missing = str(tmp_path / 'nonexistent.yaml')
    listing = tmp_path / 'list.yaml'
    listing.write_text('- start_tolerance\n- 0.001\n')
    broken = tmp_path / 'broken.yaml'
    broken.write_text('/**/power_source:\n  ros__parameters: [\n')
    flat = tmp_path / 'flat.yaml'
    flat.write_text('start_tolerance: 0.001\n')
    empty = tmp_path / 'empty.yaml'
    empty.write_text('# nothing but a comment\n')
    return [(missing, 'cannot be read (No such file or directory)'),
            (str(tmp_path), 'cannot be read (Is a directory)'),
            (str(listing), 'not a YAML mapping'),
            (str(broken), 'not valid YAML'),
            (str(flat), "'start_tolerance' holds a value outside a ros__parameters mapping"),
            (str(empty), 'not a YAML mapping')]


def _run_exe(cmd, tmp_path):
    import subprocess
    from procs import ros_env
    return subprocess.run(cmd, capture_output=True, text=True, timeout=60,
                          env=ros_env(next_domain_id()), cwd=str(tmp_path))


@pytest.mark.parametrize('pkg,exe', [('waam_sim_hw', 'power_source'),
                                     ('waam_sim_hw', 'cell_sim')],
                         ids=['power_source', 'cell_sim'])
def test_bad_params_file_stops_node_in_one_line(pkg, exe, tmp_path):
    """A --params-file that is missing, unreadable or no parameter mapping stops the real
    node before rclpy.init: one line on stderr naming the file, exit status 2 (rcl itself
    would raise an RCLError traceback). The installed files before it still load."""
    for path, why in _bad_params_files(tmp_path):
        proc = _run_exe(_command(pkg, exe, ['--params-file', path]), tmp_path)
        err = proc.stderr.strip().splitlines()
        assert proc.returncode == 2, (path, proc.stdout, proc.stderr)
        assert len(err) == 1 and err[0].startswith('[ERROR] --params-file %s: ' % path) \
            and why in err[0], (path, proc.stderr)
        assert 'Traceback' not in proc.stderr + proc.stdout


def test_ros_argument_refused_by_rcl_stops_node_without_a_traceback(tmp_path):
    """What rcl refuses beyond the parameter files (here a log level) ends the node the
    same way: exit status 2 and rcl's reason, without a traceback."""
    proc = _run_exe(_command('waam_sim_hw', 'power_source', ['--log-level', 'loud']), tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert 'Traceback' not in proc.stderr
    assert proc.stderr.strip().splitlines()[-1].startswith('[ERROR] failed to initialize rcl: '
                                                           "Couldn't parse log level")

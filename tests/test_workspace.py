"""The built workspace is a real ROS 2 workspace: the ament index lists the six packages,
every node's console script sits in lib/<package>/ where `ros2 run` looks, the `waam`
command is waam_tools' console script on PATH, the numeric cores are free of ROS, and the
docker compose file and the launch file name only real executables."""
import ast
import configparser
import os
import re
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGES = ['waam_interfaces', 'waam_model', 'waam_controller', 'waam_sim_hw', 'waam_scanner',
            'waam_tools']
# the packages of nodes (ros2 run executables)
NODE_PACKAGES = PACKAGES[1:5]
PY_PACKAGES = PACKAGES[1:]
# Imports a numeric core must not make (directly or through what it imports).
FORBIDDEN = re.compile(r'^(rclpy|rosidl_\w+|rcl_interfaces|builtin_interfaces|\w+_msgs|\w+_srvs'
                       r'|waam_interfaces|waam_common|launch|launch_ros)(\.|$)')


def console_scripts(pkg):
    """Executables declared in setup.py (entry_points console_scripts)."""
    tree = ast.parse(open(os.path.join(ROOT, pkg, 'setup.py')).read())
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and ' = ' in node.value:
            name, target = (x.strip() for x in node.value.split('='))
            yield name, target


def test_ament_index_lists_the_six_packages():
    from ament_index_python.packages import get_packages_with_prefixes
    found = get_packages_with_prefixes()
    for pkg in PACKAGES:
        assert pkg in found, pkg
        assert os.path.realpath(found[pkg]) == os.path.realpath(os.path.join(ROOT, 'install',
                                                                             pkg))


@pytest.mark.parametrize('pkg', NODE_PACKAGES)
def test_executables_installed_where_ros2_run_looks(pkg):
    from ament_index_python.packages import get_package_prefix
    cfg = configparser.ConfigParser()
    cfg.read(os.path.join(ROOT, pkg, 'setup.cfg'))
    assert cfg['install']['install_scripts'] == '$base/lib/' + pkg
    assert os.path.exists(os.path.join(ROOT, pkg, 'resource', pkg))
    scripts = list(console_scripts(pkg))
    assert scripts
    for name, target in scripts:
        module = target.split(':')[0]
        assert module == '%s.%s' % (pkg, name), 'executable and module share one name'
        path = os.path.join(get_package_prefix(pkg), 'lib', pkg, name)
        assert os.access(path, os.X_OK), path


def test_waam_is_the_console_script_of_waam_tools_on_path():
    """colcon installs `waam` (waam_tools' entry point) into install/waam_tools/bin, which
    the workspace's setup script puts on PATH; `waam --help` lists every job."""
    import shutil
    from ament_index_python.packages import get_package_prefix
    assert list(console_scripts('waam_tools')) == [('waam', 'waam_tools.cli:main')]
    path = os.path.join(get_package_prefix('waam_tools'), 'bin', 'waam')
    assert os.access(path, os.X_OK), path
    assert os.path.realpath(shutil.which('waam') or '') == os.path.realpath(path)
    out = subprocess.run(['waam', '--help'], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    from waam_tools.cli import make_parser
    jobs = [a for a in make_parser()._subparsers._group_actions[0].choices]
    assert len(jobs) >= 10
    for job in jobs:
        assert re.search(r'^\s+waam %s\b' % re.escape(job), out.stdout, re.M), (job, out.stdout)


def _core_files():
    for pkg in PY_PACKAGES:
        core = os.path.join(ROOT, pkg, pkg, 'core')
        for base, _, files in os.walk(core):
            for f in files:
                if f.endswith('.py'):
                    yield os.path.join(base, f)


@pytest.mark.parametrize('path', sorted(_core_files()), ids=lambda p: os.path.relpath(p, ROOT))
def test_core_module_imports_no_ros(path):
    tree = ast.parse(open(path).read())
    for node in ast.walk(tree):
        names = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        for name in names:
            assert not FORBIDDEN.match(name), '%s imports %s' % (path, name)


def test_cores_load_without_rclpy():
    """Import every core module in a fresh interpreter: rclpy must not be pulled in."""
    mods = []
    for path in _core_files():
        rel = os.path.relpath(path, ROOT).split(os.sep)[1:]
        mods.append('.'.join(rel)[:-3].replace('.__init__', ''))
    code = ('import sys\nfor m in %r:\n    __import__(m)\n'
            'bad = sorted(k for k in sys.modules if k.split(".")[0] in '
            '("rclpy", "waam_interfaces", "waam_common", "std_msgs"))\n'
            'print(bad)\nsys.exit(1 if bad else 0)\n' % mods)
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr


def _all_executables():
    return {(pkg, name) for pkg in NODE_PACKAGES for name, _ in console_scripts(pkg)}


def test_compose_names_only_real_executables():
    text = open(os.path.join(ROOT, 'docker', 'compose.yaml')).read()
    runs = re.findall(r'ros2 run (\w+) (\w+)', text)
    assert runs
    assert set(runs) <= _all_executables()
    for path in re.findall(r'/ws/install/\w+/share/(\w+)/config/(\S+\.yaml)', text):
        assert os.path.exists(os.path.join(ROOT, path[0], 'config', path[1])), path

"""The packages stack in one direction, and each declares what it imports.

Read from the source tree with `ast` (every import, those inside functions included, of
every file a package installs: its Python package, launch files, not its tests):

- waam_interfaces (with waam_common) at the bottom, then waam_scanner and waam_model, then
  waam_sim_hw (the simulated cell: the scanner's profile code, nothing of the controller,
  the model or the tools) and waam_controller (runs a real cell: nothing of the simulator
  or the tools), and waam_tools (the `waam` command line) on top;
- every import from outside the standard library is an exec_depend of the package's
  package.xml, under its rosdep key, so rosdep resolves a stock ROS install.
"""
import ast
import os
import sys
import xml.etree.ElementTree as ET

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGES = ['waam_interfaces', 'waam_scanner', 'waam_model', 'waam_sim_hw', 'waam_controller',
            'waam_tools']
# the project's import names, and the package that provides each
OWN = {'waam_interfaces': 'waam_interfaces', 'waam_common': 'waam_interfaces',
       'waam_scanner': 'waam_scanner', 'waam_model': 'waam_model',
       'waam_sim_hw': 'waam_sim_hw', 'waam_controller': 'waam_controller',
       'waam_tools': 'waam_tools'}
# which of the project's packages each package may import
ALLOWED = {
    'waam_interfaces': {'waam_interfaces'},
    'waam_scanner': {'waam_interfaces', 'waam_scanner'},
    'waam_model': {'waam_interfaces', 'waam_model'},
    'waam_sim_hw': {'waam_interfaces', 'waam_scanner', 'waam_sim_hw'},
    'waam_controller': {'waam_interfaces', 'waam_model', 'waam_controller'},
    'waam_tools': set(PACKAGES),
}
# import name -> rosdep key (ROS packages are their own key)
ROSDEP = {'numpy': 'python3-numpy', 'scipy': 'python3-scipy', 'torch': 'python3-torch',
          'osqp': 'python3-osqp-pip', 'rosbags': 'python3-rosbags-pip',
          # rosbags' SQLite layer, installed with it
          'apsw': 'python3-rosbags-pip',
          'yaml': 'python3-yaml', 'ruamel': 'python3-ruamel.yaml',
          'matplotlib': 'python3-matplotlib', 'tqdm': 'python3-tqdm',
          'psutil': 'python3-psutil', 'pymodbus': 'python3-pymodbus-pip'}


def source_files(pkg):
    """The .py files a package installs (no tests, no setup.py)."""
    base = os.path.join(ROOT, pkg)
    for folder, dirs, files in os.walk(base):
        dirs[:] = [d for d in dirs if d not in ('test', '__pycache__')]
        for f in files:
            if f.endswith('.py') and not (folder == base and f == 'setup.py'):
                yield os.path.join(folder, f)


def imports(path):
    """(top-level name, line) of every absolute import in the file."""
    tree = ast.parse(open(path).read(), path)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name.split('.')[0], node.lineno
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module.split('.')[0], node.lineno


def exec_depends(pkg):
    root = ET.parse(os.path.join(ROOT, pkg, 'package.xml')).getroot()
    return {e.text.strip() for e in root if e.tag in ('exec_depend', 'depend')}


@pytest.mark.parametrize('pkg', PACKAGES)
def test_a_package_imports_only_the_packages_below_it(pkg):
    bad = []
    for path in source_files(pkg):
        for name, line in imports(path):
            if name in OWN and OWN[name] not in ALLOWED[pkg]:
                bad.append('%s:%d imports %s' % (os.path.relpath(path, ROOT), line, name))
    assert not bad, '\n'.join(bad)


@pytest.mark.parametrize('pkg', PACKAGES)
def test_package_xml_declares_every_import(pkg):
    declared = exec_depends(pkg)
    missing = set()
    for path in source_files(pkg):
        for name, _ in imports(path):
            if name in sys.stdlib_module_names or OWN.get(name) == pkg:
                continue
            key = OWN.get(name) or ROSDEP.get(name, name)
            if key not in declared:
                missing.add('%s (imported as %s in %s)' % (key, name,
                                                            os.path.relpath(path, ROOT)))
    assert not missing, '%s/package.xml lacks: %s' % (pkg, ', '.join(sorted(missing)))


def test_the_rules_catch_a_forbidden_import(tmp_path):
    """The scan sees an import inside a function (where the old layout hid them)."""
    f = tmp_path / 'm.py'
    f.write_text('def f():\n    from waam_sim_hw.core.plant import ThinWallPlant\n')
    assert ('waam_sim_hw', 2) in list(imports(str(f)))
    assert OWN['waam_sim_hw'] not in ALLOWED['waam_controller']

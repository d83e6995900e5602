"""The source tree stays in modules of one responsibility each: no tracked Python file over
MAX_LINES lines, and no import cycle among the project's modules.

The import graph is built from the source with `ast`: the imports a module makes when it is
imported (its top level, class bodies and module-level if/try blocks included), not those
inside functions, which run later. An edge goes to the module named: ``import a.b`` and
``from a.b import c`` lead to ``a.b`` (to ``a.b.c`` when that is a module), relative imports
resolved; the parent packages Python initialises on the way are not counted.
"""
import ast
import os
import subprocess

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MAX_LINES = 700
PREFIX = 'waam_'


def tracked_py_files():
    """Repository-relative paths of the tracked .py files."""
    try:
        out = subprocess.run(['git', 'ls-files', '-z', '--', '*.py'], cwd=ROOT,
                             capture_output=True, check=True, timeout=60).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip('not a git checkout')
    return [p for p in out.decode().split('\0') if p and os.path.isfile(os.path.join(ROOT, p))]


def project_modules(files, root=ROOT):
    """{module name: file path} of every module in a ``waam_*`` package of `files`.

    A package root is a folder ``waam_*`` holding an ``__init__.py`` whose parent has none
    (``waam_controller/waam_controller``, ``waam_interfaces/waam_common``, ...).
    """
    files = set(files)
    roots = []
    for p in files:
        parts = p.split('/')
        if (len(parts) >= 2 and parts[-1] == '__init__.py' and parts[-2].startswith(PREFIX)
                and '/'.join(parts[:-2] + ['__init__.py']) not in files):
            roots.append('/'.join(parts[:-1]))
    modules = {}
    for base in roots:
        top = base.split('/')[-1]
        for p in files:
            if not p.startswith(base + '/'):
                continue
            rel = p[len(base) + 1:-len('.py')].split('/')
            if rel[-1] == '__init__':
                rel = rel[:-1]
            modules['.'.join([top] + rel)] = os.path.join(root, p)
    return modules


def import_time_nodes(tree):
    """The Import/ImportFrom nodes a module runs when imported (not inside functions)."""
    todo = list(tree.body)
    while todo:
        node = todo.pop()
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            yield node
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            continue
        else:
            todo.extend(n for n in ast.iter_child_nodes(node) if isinstance(n, ast.stmt))


def _known(name, modules):
    """The longest prefix of dotted `name` that is a project module, or None."""
    parts = name.split('.')
    for k in range(len(parts), 0, -1):
        cand = '.'.join(parts[:k])
        if cand in modules:
            return cand
    return None


def import_graph(modules):
    """{module: {modules it imports at import time}} among `modules`."""
    graph = {}
    for name, path in modules.items():
        with open(path, encoding='utf-8') as f:
            tree = ast.parse(f.read(), path)
        is_pkg = os.path.basename(path) == '__init__.py'
        package = name if is_pkg else name.rpartition('.')[0]
        deps = set()
        for node in import_time_nodes(tree):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                base = node.module or ''
                if node.level:
                    parts = package.split('.')
                    parts = parts[:len(parts) - (node.level - 1)]
                    base = '.'.join(parts + ([base] if base else []))
                targets = []
                for a in node.names:
                    sub = '%s.%s' % (base, a.name) if base else a.name
                    targets.append(sub if sub in modules else base)
            for t in targets:
                dep = _known(t, modules)
                if dep is not None and dep != name:
                    deps.add(dep)
        graph[name] = deps
    return graph


def find_cycles(graph):
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index, low, on_stack, stack, out = {}, {}, set(), [], []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_tracked_python_file_over_the_line_limit():
    too_long = []
    for p in tracked_py_files():
        with open(os.path.join(ROOT, p), encoding='utf-8', errors='replace') as f:
            n = sum(1 for _ in f)
        if n > MAX_LINES:
            too_long.append('%s: %d lines' % (p, n))
    assert not too_long, 'over %d lines: %s' % (MAX_LINES, '; '.join(too_long))


def test_no_import_cycle_among_project_modules():
    modules = project_modules(tracked_py_files())
    assert {'waam_tools.cli', 'waam_tools.bench', 'waam_common',
            'waam_scanner.core.profile'} <= set(modules)
    graph = import_graph(modules)
    assert any(graph.values())
    cycles = find_cycles(graph)
    assert not cycles, 'import cycles: %s' % '; '.join(' <-> '.join(c) for c in cycles)


def test_the_cycle_check_sees_a_cycle(tmp_path):
    """The check itself: a module-level cycle (also through a relative import and a package
    __init__) is found, imports inside functions are not counted."""
    files = {
        'pkg/waam_demo/__init__.py': 'from waam_demo.a import f\n',
        'pkg/waam_demo/a.py': 'from . import b\n\ndef f():\n    from waam_demo import c\n',
        'pkg/waam_demo/b.py': 'import waam_demo.sub.d\n',
        'pkg/waam_demo/c.py': 'from waam_demo.a import f\n',
        'pkg/waam_demo/sub/__init__.py': '',
        'pkg/waam_demo/sub/d.py': 'class K:\n    from ..a import f\n',
    }
    for rel, text in files.items():
        path = tmp_path / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    modules = project_modules(list(files), root=str(tmp_path))
    assert set(modules) == {'waam_demo', 'waam_demo.a', 'waam_demo.b', 'waam_demo.c',
                            'waam_demo.sub', 'waam_demo.sub.d'}
    graph = import_graph(modules)
    assert graph['waam_demo.a'] == {'waam_demo.b'}  # the import inside f() does not count
    assert graph['waam_demo.c'] == {'waam_demo.a'}
    assert find_cycles(graph) == [['waam_demo.a', 'waam_demo.b', 'waam_demo.sub.d']]
    (tmp_path / 'pkg/waam_demo/sub/d.py').write_text('def g():\n    from ..a import f\n')
    assert find_cycles(import_graph(modules)) == []


def test_test_files_have_unique_names():
    """pytest imports the test files of every folder by their basename (rootdir-relative
    conftest, no packages): two test files of one name cannot run in one pytest run."""
    names = {}
    for p in tracked_py_files():
        base = os.path.basename(p)
        if base.startswith('test_') and ('/test/' in '/' + p or p.startswith('tests/')):
            names.setdefault(base, []).append(p)
    assert not {b: ps for b, ps in names.items() if len(ps) > 1}

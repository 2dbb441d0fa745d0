"""The package's layering is a contract: each folder imports only from the folders below it.

LAYERS is the picture of docs/layout.md, bottom first. A module may import its own folder and
any folder of a lower layer; folders on one layer (a tuple) may not import each other. Every
import counts: module level, inside functions, under TYPE_CHECKING. Two modules that import
each other (any cycle) fail too, as does a module name used twice, or a module at the package
root other than __init__.py.

The checks read the source with ast (nothing is imported), so a wrong import fails here
before it can hide behind a lazy import.
"""

from __future__ import annotations

import ast
import textwrap
from pathlib import Path

import pytest

PACKAGE = 'dhc_ros'
ROOT = Path(__file__).resolve().parents[1] / PACKAGE

# Bottom first. A tuple is one layer of folders that are independent of each other.
LAYERS = (
    ('core',),  # numpy/OpenCV: the paper's equations, vision, the simulator
    ('msgs',),  # message layouts, duck-typed (no rclpy at import)
    ('params',),  # the nodes' parameter tables, parameter files, presets
    ('behavior',),  # what a node does, without rclpy: command supervisor, tracker pipeline
    ('nodes',),  # the rclpy nodes and their ROS edge (QoS, parameter declaration, signals)
    ('bag', 'experiments'),  # tools over the layers below: rosbag2 tools; the paper's experiments
    ('system',),  # processes, DDS domains, the closed-loop runner, fleets, the link profile
    ('harness',),  # test hosts: network namespaces, two hosts
    ('bench',),  # `dhc bench`
    ('cli',),  # the `dhc` entry point and its subcommands
)
# Folders that must not import ROS at all (core) or rclpy at module level (msgs, params, behavior).
NO_ROS = ('core',)
NO_RCLPY_AT_IMPORT = ('core', 'msgs', 'params', 'behavior')
ROS_PACKAGES = ('rclpy', 'std_msgs', 'sensor_msgs', 'geometry_msgs', 'nav_msgs', 'diagnostic_msgs',
                'std_srvs', 'builtin_interfaces', 'rcl_interfaces', 'rosbags')


def _module_name(root: Path, path: Path) -> str:
    parts = list(path.relative_to(root.parent).with_suffix('').parts)
    if parts[-1] == '__init__':
        parts.pop()
    return '.'.join(parts)


def _imports(root: Path, path: Path) -> list[tuple[int, str, bool]]:
    """(line, imported module, at module level) of every import in a file, relative ones resolved."""
    tree = ast.parse(path.read_text(), filename=str(path))
    here = _module_name(root, path).split('.')
    package = here if path.name == '__init__.py' else here[:-1]
    top_level = {id(n) for n in tree.body}
    # Module level includes `if TYPE_CHECKING:` and try/except blocks at the top.
    for n in tree.body:
        if isinstance(n, (ast.If, ast.Try)):
            top_level.update(id(s) for s in ast.walk(n))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name, id(node) in top_level) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ''
            if node.level:
                base = '.'.join(package[:len(package) - node.level + 1] + ([base] if base else []))
            # `from pkg import mod` imports pkg.mod when mod is a module of pkg.
            for a in node.names:
                sub = root.parent / Path(*f'{base}.{a.name}'.split('.'))
                name = f'{base}.{a.name}' if (sub.with_suffix('.py').is_file() or sub.is_dir()) else base
                out.append((node.lineno, name, id(node) in top_level))
    return out


def _layer_of(folder: str) -> int | None:
    for i, layer in enumerate(LAYERS):
        if folder in layer:
            return i
    return None


def violations(root: Path = ROOT) -> list[str]:
    """Every breach of the contract in the package at root, one line each (empty: it holds)."""
    problems: list[str] = []
    files = sorted(root.rglob('*.py'))
    graph: dict[str, set[str]] = {}
    names: dict[str, list[str]] = {}
    for path in files:
        rel = path.relative_to(root)
        mod = _module_name(root, path)
        graph.setdefault(mod, set())
        if len(rel.parts) == 1 and rel.name != '__init__.py':
            problems.append(f'{rel}: a module at the package root (put it in its layer\'s folder)')
        if rel.name != '__init__.py':
            names.setdefault(path.stem, []).append(str(rel))
        folder = rel.parts[0] if len(rel.parts) > 1 else None
        mine = _layer_of(folder) if folder else None
        if folder and mine is None:
            problems.append(f'{rel}: folder {folder!r} is on no layer of the contract')
            continue
        for line, target, module_level in _imports(root, path):
            top = target.split('.')[0]
            if folder in NO_ROS and top in ROS_PACKAGES:
                problems.append(f'{rel}:{line}: {folder}/ imports {target} (it is ROS-free)')
            if folder in NO_RCLPY_AT_IMPORT and top == 'rclpy' and module_level:
                problems.append(f'{rel}:{line}: {folder}/ imports rclpy at module level')
            if top != root.name:
                continue
            graph[mod].add(target)
            parts = target.split('.')
            if len(parts) < 2:
                problems.append(f'{rel}:{line}: imports the package root {target}')
                continue
            other = parts[1]
            theirs = _layer_of(other)
            if other == folder or theirs is None or mine is None:
                continue
            if theirs > mine:
                problems.append(f'{rel}:{line}: {folder}/ imports {target}, a layer above it ({other}/)')
            elif theirs == mine:
                problems.append(f'{rel}:{line}: {folder}/ imports {target}; {folder}/ and {other}/ are '
                                'independent layers')
    for stem, where in sorted(names.items()):
        if len(where) > 1:
            problems.append(f'module name {stem!r} is used {len(where)} times: {", ".join(where)}')
    problems += [f'import cycle: {" -> ".join(c)}' for c in _cycles(graph)]
    return problems


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One cycle through each strongly connected group of modules (Tarjan), in a stable order."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    groups: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in graph:
                continue
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1 or v in graph.get(v, ()):
                groups.append(sorted(group))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return [g + [g[0]] for g in groups]


def test_the_package_keeps_its_layers():
    problems = violations()
    assert not problems, 'the layering contract (docs/layout.md) is broken:\n' + '\n'.join(problems)


def test_every_folder_of_the_package_is_on_a_layer_and_documented():
    folders = {p.name for p in ROOT.iterdir() if p.is_dir() and (p / '__init__.py').exists()}
    assert folders == {f for layer in LAYERS for f in layer}
    layout = (ROOT.parent / 'docs' / 'layout.md').read_text()
    assert all(f'`{f}/`' in layout for f in folders)


# The checker itself, on small made-up packages: each breach is found and named.
def _package(tmp_path: Path, files: dict[str, str]) -> Path:
    root = tmp_path / PACKAGE
    for rel, text in {'__init__.py': '', **files}.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        (p.parent / '__init__.py').touch()
        p.write_text(textwrap.dedent(text))
    return root


@pytest.mark.parametrize('files, expected', [
    # core importing the layer above it, at module level, in a function, under TYPE_CHECKING
    ({'core/a.py': 'from dhc_ros.params.b import X\n', 'params/b.py': 'X = 1\n'},
     'core/ imports dhc_ros.params.b, a layer above it'),
    ({'core/a.py': 'def f():\n    from dhc_ros.nodes import b\n', 'nodes/b.py': ''},
     'core/ imports dhc_ros.nodes.b, a layer above it'),
    ({'behavior/a.py': ('from typing import TYPE_CHECKING\n'
                        'if TYPE_CHECKING:\n    from dhc_ros.nodes.b import N\n'),
      'nodes/b.py': 'N = 1\n'}, 'behavior/ imports dhc_ros.nodes.b, a layer above it'),
    ({'core/a.py': 'from ..params import b\n', 'params/b.py': ''},
     'core/ imports dhc_ros.params.b, a layer above it'),
    # independent folders of one layer
    ({'bag/a.py': 'import dhc_ros.experiments.b\n', 'experiments/b.py': ''}, 'are independent layers'),
    # two modules importing each other, within one folder
    ({'core/a.py': 'from dhc_ros.core import b\n', 'core/b.py': 'def f():\n    from dhc_ros.core import a\n'},
     'import cycle: dhc_ros.core.a -> dhc_ros.core.b -> dhc_ros.core.a'),
    ({'core/a.py': 'import rclpy\n'}, 'core/ imports rclpy (it is ROS-free)'),
    ({'msgs/a.py': 'import rclpy\n'}, 'msgs/ imports rclpy at module level'),
    ({'tools.py': ''}, 'tools.py: a module at the package root'),
    ({'core/loop.py': '', 'bench/loop.py': ''}, "module name 'loop' is used 2 times"),
    ({'extras/a.py': ''}, "folder 'extras' is on no layer"),
])
def test_the_check_names_each_kind_of_breach(tmp_path, files, expected):
    found = violations(_package(tmp_path, files))
    assert any(expected in line for line in found), found


def test_the_check_accepts_imports_downward_and_within_a_folder(tmp_path):
    root = _package(tmp_path, {
        'core/a.py': 'import numpy\n', 'core/b.py': 'from dhc_ros.core.a import numpy\n',
        'msgs/m.py': 'def f():\n    from std_msgs.msg import Bool\n',
        'cli/c.py': 'from dhc_ros.core import b\nfrom dhc_ros.bag import x\n', 'bag/x.py': 'import rclpy\n'})
    assert violations(root) == []


MAX_FUNCTION_LINES = 100


def test_no_function_is_longer_than_a_screenful():
    # Long functions were the hot spots of review (process_bag was 176 lines): keep them split.
    long = []
    for path in sorted(ROOT.rglob('*.py')):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    long.append(f'{path.relative_to(ROOT.parent)}:{node.lineno} {node.name}: {n} lines')
    assert not long, long

"""Rules of the source tree that a reader relies on.

* Imports point down the layers: ``params`` (tables, frozen configurations) under ``core`` (pure
  numpy/scipy) under ``io`` (bags, CDR, text) under ``nodes`` and ``offline`` under ``cli``. Checked
  on every ``import`` statement of every module, function-level ones included.
* The Imu CDR layout is known in ``io/cdr`` only: no other module slices a record by byte offsets,
  unpacks its 37 doubles or repeats the size limit.
* Nothing points outside the repository or into its history: no module, test, bench or page
  mentions an issue by number or the design notes kept outside the repository (the algorithms are
  in docs/algorithms.md), and comments say why, not what the code was.
"""
from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / 'limu_damping'
#: the ROS graph and its messages (ament_index_python, the installed-file lookup, is not one)
ROS = {'rclpy', 'rosidl_runtime_py', 'launch', 'launch_ros', 'builtin_interfaces', 'sensor_msgs',
       'geometry_msgs', 'nav_msgs', 'diagnostic_msgs', 'rosgraph_msgs', 'std_msgs', 'tf2_ros'}
#: layer -> the layers (and 'ros') it must never import
FORBIDDEN = {
    'params': {'core', 'io', 'nodes', 'offline', 'cli', 'ros'},
    'core': {'io', 'nodes', 'offline', 'cli', 'ros'},
    'io': {'nodes', 'offline', 'cli'},
    'nodes': {'offline', 'cli'},
    'offline': {'nodes', 'cli', 'ros'},
}
SOURCES = sorted([*PACKAGE.rglob('*.py'), *(ROOT / 'test').glob('*.py'), *(ROOT / 'bench').glob('*.py'),
                  *(ROOT / 'launch').glob('*.py'), ROOT / 'setup.py', ROOT / 'Makefile'])
PAGES = sorted([ROOT / 'README.md', ROOT / 'CHANGELOG.md', *(ROOT / 'docs').glob('*.md')])
THIS = Path(__file__).resolve()

_ISSUE = re.compile(r'\bissues?[\s#-]*\d+', re.I)
#: phrases that narrate what the code was rather than say what it does
_HISTORY = re.compile(r'\bwas:|\(was\b|\bthe old (rule|code|implementation|behaviou?r|path|way)\b|'
                      r'\bpreviously\b|\bthe earlier (rule|code|implementation)\b|\bbefore the fix\b',
                      re.I)


def _rel(path: Path) -> str:
    return str(path.relative_to(ROOT))


def _layer(path: Path) -> str | None:
    parts = path.relative_to(PACKAGE).parts
    return parts[0] if len(parts) > 1 else None


def _imported(path: Path, text: str | None = None) -> set[tuple[str, int]]:
    """``(top-level target, line)`` of the module at ``path`` (its text, or ``text``): a layer of the
    package, or 'ros' for a ROS package."""
    tree = ast.parse(path.read_text(encoding='utf-8') if text is None else text, str(path))
    module = '.'.join(path.relative_to(ROOT).with_suffix('').parts)
    if path.name == '__init__.py':
        module += '.__init__'
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = module.split('.')[:-node.level]
                names = ['.'.join(base + ([node.module] if node.module else []))]
            else:
                names = [node.module or '']
        else:
            continue
        for name in names:
            parts = name.split('.')
            if parts[0] == 'limu_damping' and len(parts) > 1:
                out.add((parts[1], node.lineno))
            elif parts[0] in ROS:
                out.add(('ros', node.lineno))
    return out


@pytest.mark.parametrize('layer', sorted(FORBIDDEN))
def test_imports_point_down_the_layers(layer):
    wrong = []
    for path in sorted((PACKAGE / layer).rglob('*.py')):
        for target, line in sorted(_imported(path)):
            if target in FORBIDDEN[layer]:
                wrong.append(f'{_rel(path)}:{line} imports {target}')
    assert not wrong, f'{layer} must not import {sorted(FORBIDDEN[layer])}: ' + '; '.join(wrong)


def test_the_import_check_sees_relative_and_function_level_imports():
    at = PACKAGE / 'core' / 'primary' / 'probe.py'
    assert ('core', 1) in _imported(at, 'from ..common import earth\n')
    assert ('io', 2) in _imported(at, 'def f():\n    from limu_damping.io.cdr import imu_wire\n')
    assert ('ros', 1) in _imported(at, 'import rclpy.node\n')
    assert _imported(at, 'import numpy\nfrom . import epoch\n') == {('core', 2)}


def test_every_module_is_in_a_layer():
    loose = [_rel(p) for p in PACKAGE.glob('*.py') if p.name != '__init__.py']
    assert not loose, f'modules outside the layers: {loose}'
    layers = {p.name for p in PACKAGE.iterdir() if p.is_dir() and (p / '__init__.py').exists()}
    assert layers == set(FORBIDDEN) | {'cli'}


@pytest.mark.parametrize('path', SOURCES + PAGES, ids=_rel)
def test_no_issue_numbers_design_notes_or_history(path):
    if path == THIS:
        return
    bad = []
    for n, line in enumerate(path.read_text(encoding='utf-8').splitlines(), 1):
        for rule, pattern in (('an issue number', _ISSUE), ('the design notes outside the repository',
                                                            re.compile(r'DESIGN\.md|shared/paper')),
                              ('history', _HISTORY)):
            m = pattern.search(line)
            if m and not (rule == 'history' and path.name == 'CHANGELOG.md'):
                bad.append(f'line {n}: {rule} ({m.group(0)!r})')
    assert not bad, f'{_rel(path)}: ' + '; '.join(bad)


#: a size compared with the record limit, the 37-double struct, the view's body offset, a raw slice
_CDR_LAYOUT = re.compile(r'[<>]=? *4096\b|MAX_IMU_BYTES *=|<37d|\.offset\b|data\[o\b')


def test_the_imu_layout_lives_in_io_cdr():
    wrong = []
    for path in sorted(PACKAGE.rglob('*.py')):
        if path.parent == PACKAGE / 'io' / 'cdr':
            continue
        for n, line in enumerate(path.read_text(encoding='utf-8').splitlines(), 1):
            m = _CDR_LAYOUT.search(line)
            if m:
                wrong.append(f'{_rel(path)}:{n} ({m.group(0)!r})')
    assert not wrong, 'Imu CDR layout outside io/cdr: ' + '; '.join(wrong)


def test_the_shells_use_public_interfaces_only():
    """nodes/, offline/, io/ and cli/ drive the core through its public interfaces (for tight
    coupling: the two ends in core/common/coupling.py): no ``obj._x`` on another object, only an
    object's own (``self._x``)."""
    found = []
    for layer in ('nodes', 'offline', 'io', 'cli'):
        for path in sorted((PACKAGE / layer).rglob('*.py')):
            for n in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
                if (isinstance(n, ast.Attribute) and n.attr.startswith('_') and not n.attr.startswith('__')
                        and not (isinstance(n.value, ast.Name) and n.value.id in ('self', 'cls'))):
                    found.append(f'{_rel(path)}:{n.lineno}: {ast.unparse(n)}')
    assert not found, found


#: the size guide for one class; a longer one says why at its top
CLASS_LINES = 350


def test_a_class_over_the_size_guide_says_why():
    long = []
    for path in sorted(PACKAGE.rglob('*.py')):
        for n in ast.walk(ast.parse(path.read_text(encoding='utf-8'))):
            if isinstance(n, ast.ClassDef) and n.end_lineno - n.lineno + 1 > CLASS_LINES:
                if 'Over the size guide' not in (ast.get_docstring(n) or ''):
                    long.append(f'{_rel(path)}: {n.name} ({n.end_lineno - n.lineno + 1} lines)')
    assert not long, f'over {CLASS_LINES} lines without "Over the size guide ..." at the top: {long}'


def _private_names_defined(tree) -> set[str]:
    """The private attributes a module defines: assigned on ``self``/``cls``, in a class body, or
    methods."""
    names = set()
    for n in ast.walk(tree):
        if (isinstance(n, ast.Attribute) and isinstance(n.ctx, ast.Store) and isinstance(n.value, ast.Name)
                and n.value.id in ('self', 'cls')):
            names.add(n.attr)
        elif isinstance(n, ast.ClassDef):
            for item in n.body:
                if isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    names.add(item.name)
                for t in (item.targets if isinstance(item, ast.Assign)
                          else [item.target] if isinstance(item, ast.AnnAssign) else []):
                    if isinstance(t, ast.Name):
                        names.add(t.id)
    return {x for x in names if x.startswith('_') and not x.startswith('__')}


def test_private_attributes_are_read_only_where_they_are_defined():
    """``obj._x`` on another object only in the module that defines ``_x`` (a copy of its own class,
    a helper class beside it): across modules objects talk through their public interfaces."""
    found = []
    for path in sorted(PACKAGE.rglob('*.py')):
        tree = ast.parse(path.read_text(encoding='utf-8'))
        own = _private_names_defined(tree)
        for n in ast.walk(tree):
            if (isinstance(n, ast.Attribute) and n.attr.startswith('_') and not n.attr.startswith('__')
                    and not (isinstance(n.value, ast.Name) and n.value.id in ('self', 'cls'))
                    and n.attr not in own):
                found.append(f'{_rel(path)}:{n.lineno}: {ast.unparse(n)}')
    assert not found, found

"""ROS 2 parameter files: reading them with one-line errors, and which of their sections apply to a node.

A parameter file maps node-name patterns to ``ros__parameters`` mappings. A pattern is matched against
the node's fully qualified name as rcl does: a leading ``/`` is implied, ``*`` stands for one name
token, ``**`` for any number of them (``/**`` is every node, ``/**/primary_processing`` that node in
any namespace). A section that applies to no node is ignored by ROS without a word, so a misspelled
node name (``primary_procesing:``) would silently leave every value at its default: here it is an
error, and so is a file given to a node that has no section for it.
"""
from __future__ import annotations

import difflib
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import yaml

from limu_damping.params.spec import ParameterError

__all__ = ['PACKAGE_NODES', 'ParamsFile', 'read_params_file', 'pattern_matches', 'params_files_in_args',
           'check_sections_known', 'check_sections_for_node']

#: the package's node names (a section in a limu_damping parameter file should apply to one of them)
PACKAGE_NODES = ('rlg_simulator', 'primary_processing', 'secondary_processing', 'bag_replay',
                 'recorder')


class _RosYamlLoader(yaml.SafeLoader):
    """``yaml.safe_load`` that reads numbers as rcl does: ``1e-9`` and ``1e9`` are doubles (PyYAML's
    YAML 1.1 rules make them strings; rcl's parser, and YAML 1.2, make them numbers)."""


_RosYamlLoader.add_implicit_resolver(
    'tag:yaml.org,2002:float',
    re.compile(r'^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$'),
    list('-+0123456789.'))

#: one token of a section's node-name pattern, as rcl accepts it
_TOKEN = re.compile(r'[A-Za-z_][A-Za-z0-9_]*|\*|\*\*')


@dataclass(frozen=True)
class ParamsFile:
    """A parsed parameter file: ``sections`` maps each node-name pattern to its flattened parameters
    (nested mappings joined with dots, as ROS does)."""

    path: Path
    sections: dict[str, dict[str, Any]]

    def parameters_for(self, fqn: str) -> dict[str, Any]:
        """The parameters that apply to the node ``fqn``, in file order (a later section wins)."""
        out: dict[str, Any] = {}
        for pattern, params in self.sections.items():
            if pattern_matches(pattern, fqn):
                out.update(params)
        return out

    def parameters_for_name(self, node_name: str) -> dict[str, Any]:
        """The parameters for the node ``node_name`` in whatever namespace (the offline tools run
        one node of each kind and have none): sections whose last token matches the name."""
        out: dict[str, Any] = {}
        for pattern, params in self.sections.items():
            if _last_token_matches(pattern, node_name):
                out.update(params)
        return out


def _yaml_problem(exc: yaml.YAMLError) -> str:
    """One line: where the construct began (``context``) and where it failed (``problem``)."""
    def at(mark) -> str:
        return f'line {mark.line + 1}, column {mark.column + 1}'
    problem = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
    p_mark, context = getattr(exc, 'problem_mark', None), getattr(exc, 'context', None)
    c_mark = getattr(exc, 'context_mark', None)
    if context and c_mark is not None:
        text = f'{at(c_mark)}: {context}: {problem}' + (f' at {at(p_mark)}' if p_mark else '')
    else:
        text = (f'{at(p_mark)}: ' if p_mark else '') + problem
    return f'is not valid YAML ({text})'


def read_params_file(path: str | Path) -> ParamsFile:
    """Parse ``path``; :class:`ParameterError` with one line naming the file and the problem."""
    path = Path(path)
    if not path.exists():
        raise ParameterError(f'params file {path}: does not exist')
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ParameterError(f'params file {path}: cannot be read ({exc})') from None
    try:
        doc = yaml.load(text, Loader=_RosYamlLoader)  # noqa: S506 - a SafeLoader
    except yaml.YAMLError as exc:
        raise ParameterError(f'params file {path}: {_yaml_problem(exc)}') from None
    if doc is None:
        return ParamsFile(path, {})
    if not isinstance(doc, dict):
        raise ParameterError(f'params file {path}: is not a mapping of node names to '
                             f'ros__parameters (found a {type(doc).__name__})')
    sections: dict[str, dict[str, Any]] = {}
    for key, block in doc.items():
        if not all(_TOKEN.fullmatch(tok) for tok in str(key).strip('/').split('/')):
            raise ParameterError(f"params file {path}: section '{key}' is not a node name pattern "
                                 '(tokens of letters, digits and _, or * or ** alone)')
        if not isinstance(block, dict) or not isinstance(block.get('ros__parameters'), dict):
            raise ParameterError(f"params file {path}: section '{key}' has no ros__parameters "
                                 'mapping (expected <node>: {ros__parameters: {name: value}})')
        sections[str(key)] = _flatten(block['ros__parameters'])
        for name, value in sections[str(key)].items():
            problem = _value_problem(value)
            if problem:
                raise ParameterError(f"params file {path}: parameter '{name}' of section '{key}' "
                                     f'{problem}')
    return ParamsFile(path, sections)


def _value_problem(value: Any) -> str:
    """What rcl's parser refuses in a value (it fails the whole process start on it), or ''."""
    if not isinstance(value, list):
        return ''
    kinds = {type(v) for v in value}
    if kinds - {bool, int, float, str}:
        return 'is a list of something other than numbers, strings or bools'
    if len(kinds) > 1:
        return ('mixes types in a list (ROS needs one type: write 1.0, not 1, in a list of '
                'doubles)')
    return ''


def _flatten(d: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        name = f'{prefix}{k}'
        if isinstance(v, dict):
            out.update(_flatten(v, name + '.'))
        else:
            out[name] = v
    return out


def _pattern_regex(pattern: str) -> re.Pattern:
    tokens = pattern.lstrip('/').split('/')
    parts = []
    for tok in tokens:
        if tok == '**':
            parts.append(r'(?:/[^/]+)*')
        else:
            parts.append('/' + ''.join(r'[^/]*' if ch == '*' else re.escape(ch) for ch in tok))
    return re.compile(''.join(parts) + r'\Z')


def pattern_matches(pattern: str, fqn: str) -> bool:
    """True when the section ``pattern`` applies to the node whose fully qualified name is ``fqn``."""
    return _pattern_regex(pattern).match('/' + fqn.lstrip('/')) is not None


def _last_token_matches(pattern: str, node_name: str) -> bool:
    last = pattern.rstrip('/').split('/')[-1]
    return last == '**' or pattern_matches(last, node_name)


def _applies_to_a_package_node(pattern: str) -> bool:
    """In some namespace: the pattern's last token names (or wildcards) one of the package's nodes."""
    return any(_last_token_matches(pattern, name) for name in PACKAGE_NODES)


def _did_you_mean(pattern: str) -> str:
    last = pattern.rstrip('/').split('/')[-1]
    close = difflib.get_close_matches(last, PACKAGE_NODES, n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ''


def check_sections_known(pf: ParamsFile) -> None:
    """Every section of a file given to the package's tools applies to one of its nodes."""
    for pattern in pf.sections:
        if not _applies_to_a_package_node(pattern):
            raise ParameterError(
                f"params file {pf.path}: section '{pattern}' applies to no node of limu_damping"
                f"{_did_you_mean(pattern)}; nodes: {', '.join(PACKAGE_NODES)}")


def check_sections_for_node(files: Iterable[ParamsFile], fqn: str) -> None:
    """A file given to the node ``fqn`` has a section for it, and no section that looks like a
    misspelled name of one of the package's nodes (sections for other packages' nodes may share the
    file)."""
    for pf in files:
        for pattern in pf.sections:
            if not _applies_to_a_package_node(pattern) and _did_you_mean(pattern):
                raise ParameterError(
                    f"params file {pf.path}: section '{pattern}' applies to no node"
                    f"{_did_you_mean(pattern)}")
        if not pf.sections:
            raise ParameterError(f'params file {pf.path}: is empty (no section for node {fqn})')
        if not any(pattern_matches(p, fqn) for p in pf.sections):
            found = ', '.join(f"'{p}'" for p in pf.sections)
            raise ParameterError(f'params file {pf.path}: no section applies to node {fqn} '
                                 f'(sections: {found}; e.g. /**/{fqn.rsplit("/", 1)[-1]}:)')


def params_files_in_args(args: Sequence[str]) -> list[str]:
    """The ``--params-file FILE`` arguments inside ``--ros-args`` sections of a command line."""
    files, in_ros, i = [], False, 0
    while i < len(args):
        a = args[i]
        if a == '--ros-args':
            in_ros = True
        elif a == '--':
            in_ros = False
        elif in_ros and a == '--params-file' and i + 1 < len(args):
            files.append(args[i + 1])
            i += 1
        i += 1
    return files

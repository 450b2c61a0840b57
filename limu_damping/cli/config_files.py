"""The shipped parameter files ``config/*.yaml``, rendered from the nodes' ParamSpec tables.

The tables are the one source of defaults; each file lists every parameter of its node with its
description, allowed range and default, so that the file, ``ros2 param describe`` and the code agree
(``test/test_params.py`` renders them and compares). After changing a table::

    .venv/bin/python -m limu_damping.cli.config_files          # rewrites config/*.yaml

Sections are ``/**/<node>:`` so that a copy of a file applies in any namespace. Numbers are written
so that PyYAML and rcl read the same type (``1.0e-09``, never ``1e-09``, which PyYAML reads as a
string and rcl as a double).
"""
from __future__ import annotations

import argparse
import math
import sys
import textwrap
from pathlib import Path
from typing import Any, Sequence

from limu_damping.params.spec import ParamSpec

#: node -> (file name, header comment)
CONFIGS = {
    'rlg_simulator': ('simulator.yaml', (
        'Parameters of the LIMU/GPS simulator (node rlg_simulator and `limu-damping simulate '
        '--params`). Units are in the names (deg/h, arcsec, ug, ppm, s, m, Hz); the code converts '
        'to SI at the edge (limu_damping/params/simulator.py). Window lists are flat [start_s, '
        'duration_s, ...]; a window of duration 0 is ignored.')),
    'primary_processing': ('primary.yaml', (
        'Primary processing (limu_damping.core.primary.processor): adaptive Gram smoothing of the '
        'accumulated gyro angle, spike rejection, per-axis drift filter with the stationary '
        'Earth-rate invariant, damping K_omega; the input checks (params/input_health.py). dv_b is '
        'passed through unchanged. Units are in the names (limu_damping/params/primary.py).')),
    'secondary_processing': ('secondary.yaml', (
        'Secondary processing: SINS + robust error-state filter + damping, GPS and IMU input '
        'checks. Units are in the names; every value is validated at start-up '
        '(limu_damping/params/secondary.py).')),
}
_FOOTER = ('Generated from the parameter tables by `python -m limu_damping.cli.config_files`; '
           'every parameter of the node is listed (a name not listed is rejected at start-up). '
           "Relative topic names resolve in the node's namespace (/limu unless -r __ns:=... or a "
           'launch namespace says otherwise); a bag names them /limu/..., /gps/fix, /gps/vel.')
WIDTH = 100


def node_specs(node: str) -> Sequence[ParamSpec]:
    """The node's whole parameter table with the spec defaults."""
    if node == 'rlg_simulator':
        from limu_damping.nodes.rlg_simulator import node_specs as specs
    elif node == 'primary_processing':
        from limu_damping.nodes.primary_processing import node_specs as specs
    elif node == 'secondary_processing':
        from limu_damping.nodes.secondary_processing import node_specs as specs
    else:
        raise KeyError(node)
    return specs()


def yaml_value(value: Any) -> str:
    """A YAML scalar or flow list that PyYAML and rcl read as the same value and type."""
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isinf(value):
            return '.inf' if value > 0 else '-.inf'
        text = repr(value)
        mantissa, _, exponent = text.partition('e')
        if '.' not in mantissa:
            mantissa += '.0'
        return mantissa + ('e' + exponent if exponent else '')
    if isinstance(value, str):
        return "'" + value.replace("'", "''") + "'"
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(yaml_value(v) for v in value) + ']'
    raise TypeError(f'no YAML form for {value!r}')


def _comment(text: str, indent: str) -> list[str]:
    return textwrap.wrap(text, WIDTH, initial_indent=indent + '# ', subsequent_indent=indent + '# ',
                         break_on_hyphens=False)


def render(node: str) -> str:
    """The text of the node's config file."""
    _, header = CONFIGS[node]
    lines = _comment(header, '') + _comment(_FOOTER, '')
    lines += [f'/**/{node}:', '  ros__parameters:']
    for spec in node_specs(node):
        desc = spec.description.rstrip()
        if not desc.endswith('.'):
            desc += '.'
        note = f'{desc} Allowed: {spec.range_text()}.'
        if not spec.read_only:
            note += ' Writable at run time.'
        lines += _comment(note, '    ')
        lines.append(f'    {spec.name}: {yaml_value(spec.default)}')
    return '\n'.join(lines) + '\n'


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--out', type=Path, default=Path(__file__).resolve().parents[2] / 'config',
                        help='folder to write the files to (default: the source tree config/)')
    args = parser.parse_args(argv)
    for node, (name, _) in CONFIGS.items():
        (args.out / name).write_text(render(node))
        print(f'wrote {args.out / name}')
    return 0


if __name__ == '__main__':
    sys.exit(main())

"""``limu-damping`` console script: dispatches to one module per sub-command.

Each module in :mod:`limu_damping.cli.commands` defines ``add_arguments(parser)`` and ``run(args) -> int``.
Errors exit non-zero with one clear line and the code of :mod:`limu_damping.params.exit_codes` (2
for bad input: a parameter, parameter file, option, input topic or refused output, as argparse and the
nodes; 4 when a level produced no output; 6 when an output could not be written; 1 otherwise;
docs/reliability.md); ``--debug`` shows the traceback.
"""
from __future__ import annotations

import argparse
import importlib
import sys

COMMANDS = {
    'simulate': 'Simulate a scenario and write a rosbag2 (MCAP) bag.',
    'process': 'Run the primary (and secondary) processing over a bag and write the outputs to a bag.',
    'evaluate': 'Compare a processed bag with a reference (its simulator truth by default): '
                'metrics JSON and plots.',
    'report': 'Write a one-page report (Markdown + PNG) of an evaluated run.',
    'run': 'Run simulator, primary and secondary composed in one process over real topics.',
    'replay': 'Replay a rosbag2 bag onto live topics with its original timing.',
    'faults': 'Run the fault-injection suite and print a table.',
    'import': "Write a bag in the package's layout from IMU and GNSS text files (KF-GINS or CSV).",
    'export': "Write a bag's IMU, GNSS and trajectory as text files (CSV or KF-GINS).",
    'campaign': 'Monte-Carlo campaign: scenarios x seeds x parameter grids on Dask; one results table.',
}
#: Sub-commands whose module name differs from the command (``import`` is a Python keyword).
MODULES = {'import': 'import_data', 'export': 'export_data'}


def main(argv: list[str] | None = None) -> int:
    from limu_damping.params import exit_codes
    parser = argparse.ArgumentParser(prog='limu-damping', description=__doc__.splitlines()[0],
                                     epilog=exit_codes.help_text() + '\n(docs/reliability.md)',
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--debug', action='store_true', help='show tracebacks on errors')
    sub = parser.add_subparsers(dest='command', required=True)
    argv = sys.argv[1:] if argv is None else argv
    # Only the chosen command's module is imported (the others pull in numba, scipy, rosbags):
    # every sub-command is listed by its help text, and the chosen one gets its full arguments.
    chosen = next((arg for arg in argv if not arg.startswith('-')), None)
    module = None
    for name, help_text in COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name == chosen:
            module = importlib.import_module(f'limu_damping.cli.commands.{MODULES.get(name, name)}')
            module.add_arguments(p)
    args = parser.parse_args(argv)
    from limu_damping.params.spec import ParameterError
    try:
        return int(module.run(args) or 0)
    except KeyboardInterrupt:
        return exit_codes.INTERRUPTED
    except ParameterError as exc:
        if args.debug:
            raise
        print(f'limu-damping {args.command}: error: {exc}', file=sys.stderr)
        return exit_codes.BAD_INPUT
    except exit_codes.CodedError as exc:
        if args.debug:
            raise
        print(f'limu-damping {args.command}: error: {exc}', file=sys.stderr)
        return exc.code
    except Exception as exc:  # noqa: BLE001 - one clear line unless --debug
        if args.debug:
            raise
        print(f'limu-damping {args.command}: error: {exc}', file=sys.stderr)
        return exit_codes.FAILED


if __name__ == '__main__':
    sys.exit(main())

"""Exit codes of ``limu-damping`` and the package's console scripts, and the errors that carry them.

One table (:data:`EXIT_CODES`, documented in docs/reliability.md and ``limu-damping --help``), in the
bottom layer so that any layer may raise these errors; the command-line front ends (``limu-damping``,
the nodes' ``main``) turn them into one line on stderr and the code. No rclpy, no numpy.
"""
from __future__ import annotations

OK = 0
#: an unexpected error (one line; ``--debug`` shows the traceback)
FAILED = 1
#: bad input: a parameter, parameter file, option, input bag/topic or output path refused before work
BAD_INPUT = 2
#: a campaign finished, some of its runs failed
CAMPAIGN_RUNS_FAILED = 3
#: a processing level that should have run produced no output (the line says why)
NO_OUTPUT = 4
#: the bag replayer's readers did not acknowledge every message (the tail may be lost)
NOT_ACKNOWLEDGED = 5
#: an output could not be written (disk full, I/O error): nothing that looks complete is left
WRITE_FAILED = 6
#: interrupted (SIGINT): nothing that looks complete is left
INTERRUPTED = 130

#: code -> meaning, in the order of the documentation
EXIT_CODES = {
    OK: 'success',
    FAILED: 'unexpected error (one line; --debug shows the traceback)',
    BAD_INPUT: 'bad input: parameter, parameter file, option, input bag or topic, or an output '
               'path refused before any work (exists, not writable, the input itself)',
    CAMPAIGN_RUNS_FAILED: 'campaign finished with failed runs',
    NO_OUTPUT: 'a processing level that should have run produced no output (the line says why)',
    NOT_ACKNOWLEDGED: 'bag replay: readers did not acknowledge every message (the count is printed)',
    WRITE_FAILED: 'an output could not be written (disk full, I/O error; the path is named); '
                  'no partial output is left',
    INTERRUPTED: 'interrupted (Ctrl-C); no partial output is left',
}


class CodedError(Exception):
    """An error with its exit code (:attr:`code`); the message is the one line to print."""

    code = FAILED


class BadInputError(CodedError, ValueError):
    """Bad input (:data:`BAD_INPUT`)."""

    code = BAD_INPUT


class NoOutputError(CodedError):
    """A level that should have run produced nothing (:data:`NO_OUTPUT`); ``result`` is what the
    run returned otherwise (its summary), for the caller to print."""

    code = NO_OUTPUT

    def __init__(self, message: str, result=None):
        super().__init__(message)
        self.result = result


class WriteFailedError(CodedError, OSError):
    """An output could not be written (:data:`WRITE_FAILED`)."""

    code = WRITE_FAILED


def help_text() -> str:
    """The table as an epilog for ``--help``."""
    return 'exit codes:\n' + '\n'.join(f'  {c:>3}  {text}' for c, text in EXIT_CODES.items())

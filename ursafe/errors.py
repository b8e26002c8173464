"""The exception types the library raises, and the one exit-code table of the CLI.

The CLI catches :class:`UrsafeError` and prints its message on one line, with no
traceback, exiting with the error's :attr:`~UrsafeError.exit_code`. Messages should
name the file (or argument) and the problem.

Exit codes (every command; with several logs the most severe wins, see
:func:`most_severe`):

====  ====================================================================
code  meaning
====  ====================================================================
0     ok: the command did its job (``detect``: every log evaluated, clear)
1     a collision was found (``detect``, ``monitor``, ``fleet``)
2     usage error: an unknown option, a missing argument, a bad option value
3     a log that could not be evaluated (too short, too little coverage, gaps)
4     bad input or a failed solve (malformed, inconsistent, infeasible)
5     internal error (a bug: please report it)
6     drift: no collision, but the robot's conditions changed (warm joints, a payload
      that is not declared): the report names joints, size, the likely cause and the
      action (``detect``, ``monitor``, ``fleet``)
130   interrupted (Ctrl-C)
====  ====================================================================
"""

from __future__ import annotations

from collections.abc import Iterable

#: Exit codes, see the module docstring.
EXIT_OK = 0
EXIT_COLLISION = 1
EXIT_USAGE = 2
EXIT_NOT_EVALUATED = 3
EXIT_BAD_INPUT = 4
EXIT_INTERNAL = 5
EXIT_DRIFT = 6
EXIT_INTERRUPTED = 130

#: Severity order of the exit codes (later = more severe).
_SEVERITY = [
    EXIT_OK,
    EXIT_DRIFT,
    EXIT_COLLISION,
    EXIT_NOT_EVALUATED,
    EXIT_BAD_INPUT,
    EXIT_USAGE,
    EXIT_INTERNAL,
    EXIT_INTERRUPTED,
]


def most_severe(codes: Iterable[int]) -> int:
    """The most severe of several exit codes (0 for none).

    Order: 0 < 6 (drift) < 1 (collision) < 3 (not evaluated) < 4 (bad input) < 2 (usage) < 5 < 130.
    A log that could not be evaluated outranks a collision found in another: a
    script must not take "collision" to mean "everything else was checked".
    """
    best = EXIT_OK
    for c in codes:
        rank = _SEVERITY.index(c) if c in _SEVERITY else len(_SEVERITY)
        if rank > (_SEVERITY.index(best) if best in _SEVERITY else len(_SEVERITY)):
            best = c
    return best


class UrsafeError(Exception):
    """A user-facing error: bad input, infeasible problem, failed solve (exit 4)."""

    exit_code: int = EXIT_BAD_INPUT


class InputError(UrsafeError, ValueError):
    """Bad input data (wrong shape, NaN, malformed file)."""


class ExcitationError(UrsafeError):
    """The data cannot identify the model (insufficient excitation)."""


class SolverError(UrsafeError):
    """An optimisation problem was infeasible or the solver failed."""


class CoverageError(UrsafeError):
    """A log that could not be evaluated well enough to state a result (exit 3)."""

    exit_code = EXIT_NOT_EVALUATED

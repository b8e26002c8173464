"""The one exception type that the library raises for bad input.

The CLI catches :class:`UrsafeError` and prints its message on one line,
exiting with status 1 and no traceback. Messages should name the file (or
argument) and the problem.
"""

from __future__ import annotations


class UrsafeError(Exception):
    """A user-facing error: bad input, infeasible problem, failed solve."""


class InputError(UrsafeError, ValueError):
    """Bad input data (wrong shape, NaN, malformed file)."""


class ExcitationError(UrsafeError):
    """The data cannot identify the model (insufficient excitation)."""


class SolverError(UrsafeError):
    """An optimisation problem was infeasible or the solver failed."""

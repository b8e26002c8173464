"""Shared CLI plumbing: error handling and progress output."""

from __future__ import annotations

import functools
import os
import sys
from collections.abc import Callable
from typing import Any, TypeVar

import click

from ursafe.errors import EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_INTERRUPTED, UrsafeError

F = TypeVar("F", bound=Callable[..., Any])


def handle_errors(func: F) -> F:
    """Turn errors into one line on stderr and the exit code of :mod:`ursafe.errors`.

    :class:`UrsafeError` exits with its ``exit_code`` (4 for bad input, 3 for a log that
    could not be evaluated); OS and HDF5 errors exit 4; anything unexpected exits 5.
    """

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except UrsafeError as exc:
            click.echo(f"error: {exc}", err=True)
            sys.exit(exc.exit_code)
        except (OSError, ValueError) as exc:
            click.echo(f"error: {exc}", err=True)
            sys.exit(EXIT_BAD_INPUT)
        except KeyboardInterrupt:
            click.echo("interrupted; no partial output was written", err=True)
            sys.exit(EXIT_INTERRUPTED)
        except (click.exceptions.Exit, click.exceptions.Abort, click.ClickException):
            raise
        except Exception as exc:  # an unexpected failure: one line, unless debugging
            if os.environ.get("URSAFE_DEBUG"):
                raise
            click.echo(
                f"error: unexpected {type(exc).__name__}: {exc} (set URSAFE_DEBUG=1 for the"
                " traceback; please report it)",
                err=True,
            )
            sys.exit(EXIT_INTERNAL)

    return wrapper  # type: ignore[return-value]


def progress(msg: str) -> None:
    """Print a progress line on stderr (keeps stdout clean for --json)."""
    click.echo(msg, err=True)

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


#: where ``--robot`` stores its value for :func:`load_cli_config` (click context meta)
_ROBOT_KEY = "ursafe.robot"


def _store_robot(ctx: click.Context, _param: click.Parameter, value: str | None) -> str | None:
    if value:
        ctx.meta[_ROBOT_KEY] = value.lower()
    return value


def robot_option(func: F) -> F:
    """``--robot ARM``: a built-in arm, for every command that reads a config.

    The value goes to :func:`load_cli_config` (it overrides ``[model] robot`` and
    ``[model] urdf`` of the config and selects the arm's defaults).
    """
    from ursafe.config import BUILTIN_ROBOTS

    return click.option(
        "--robot",
        type=click.Choice(BUILTIN_ROBOTS, case_sensitive=False),
        default=None,
        expose_value=False,
        callback=_store_robot,
        help="Built-in robot (default: [model] robot of the config, ur10e).",
    )(func)


def with_robot(config_option: Callable[[F], F]) -> Callable[[F], F]:
    """A ``-c/--config`` option decorator that also adds ``--robot``."""

    def deco(func: F) -> F:
        return config_option(robot_option(func))

    return deco


def load_cli_config(path: Any = None) -> dict[str, Any]:
    """:func:`ursafe.config.load_config` of ``path`` with this command's ``--robot``."""
    from ursafe.config import load_config

    ctx = click.get_current_context(silent=True)
    robot = ctx.meta.get(_ROBOT_KEY) if ctx is not None else None
    return load_config(path, robot=robot)

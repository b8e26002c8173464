"""Shared CLI plumbing: error handling and progress output."""

from __future__ import annotations

import functools
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar, cast

import click

from ursafe.errors import EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_INTERRUPTED, UrsafeError

if TYPE_CHECKING:
    from ursafe.settings import Settings

F = TypeVar("F", bound=Callable[..., Any])

#: Parameter names (and option flags) that name a command's outputs; every other
#: ``click.Path`` parameter is an input. :func:`check_outputs_not_inputs` keeps them apart.
OUTPUT_NAMES = frozenset({"output", "out", "outdir", "out_dir", "output_dir", "plot", "record"})
OUTPUT_FLAGS = frozenset({"-o", "--output", "--out", "--outdir", "--plot", "--record"})
#: Commands whose output folder is replaced as a whole when they succeed
#: (:func:`ursafe.io.atomic_dir`): an input inside that folder would be lost.
STAGED_COMMANDS = frozenset({"identify", "run", "reproduce", "reproduce-real", "crossval"})


def check_finite_options(ctx: click.Context | None = None) -> None:
    """Refuse NaN or infinite values of float options (a usage error, exit 2).

    ``--friction-eps nan`` would otherwise pass click's type check and change the
    meaning of the option silently; no option of ursafe means anything when infinite.
    """
    ctx = ctx or click.get_current_context(silent=True)
    if ctx is None or ctx.command is None:
        return
    import math

    for p in ctx.command.params:
        if not isinstance(p.type, click.types.FloatParamType):
            continue
        v = ctx.params.get(p.name or "")
        vals = v if isinstance(v, list | tuple) else [v]
        for x in vals:
            if isinstance(x, float) and not math.isfinite(x):
                raise click.BadParameter(f"{x} is not a finite number", ctx=ctx, param=p)


#: where :func:`check_outputs_not_inputs` keeps the command's outputs (click context meta)
_OUTPUTS_KEY = "ursafe.outputs"


def check_outputs_not_inputs(ctx: click.Context | None = None) -> None:
    """Refuse an output path that is one of the command's inputs (exit 4, before any work).

    Inputs and outputs are read from the command's ``click.Path`` parameters: outputs
    are those named in :data:`OUTPUT_NAMES` or given by a flag of :data:`OUTPUT_FLAGS`;
    the same file through another name (a link, ``./x``) counts as the same. For the
    commands that replace their output folder as a whole (:data:`STAGED_COMMANDS`) an
    input inside that folder is refused too. The outputs are kept for
    :func:`check_config_inputs` (the config's values and the data folder, checked when
    the command loads them). The check itself is :func:`ursafe.outputs.check_outputs`.
    """
    from ursafe.outputs import check_outputs

    ctx = ctx or click.get_current_context(silent=True)
    if ctx is None or ctx.command is None:
        return
    ins: list[tuple[str, Path]] = []
    outs: list[tuple[str, Path]] = []
    for p in ctx.command.params:
        if not isinstance(p.type, click.Path):
            continue
        v = ctx.params.get(p.name or "")
        vals = v if isinstance(v, list | tuple) else [v]
        paths = [Path(x) for x in vals if x is not None and str(x) not in ("", "-")]
        flags = set(getattr(p, "opts", [])) if isinstance(p, click.Option) else set()
        is_out = (p.name or "") in OUTPUT_NAMES or bool(flags & OUTPUT_FLAGS)
        label = _param_label(p)
        (outs if is_out else ins).extend((label, x) for x in paths)
    staged = ctx.command.name in STAGED_COMMANDS
    ctx.meta[_OUTPUTS_KEY] = (outs, staged)
    check_outputs(outs, ins, replaces_folder=staged)


def _param_label(p: click.Parameter) -> str:
    """``-o`` / ``--data`` / ``LOGS`` / the parameter's name, for messages."""
    if isinstance(p, click.Option):
        longs = [o for o in p.opts if o.startswith("--")]
        return (longs or p.opts or [p.name or "?"])[0]
    return (p.name or "?").upper()


def check_config_inputs(settings: Settings, data_dir: Path | None = None) -> None:
    """Refuse an output of this command that is (or, for a folder replaced whole, contains)
    an input named by the settings or the data folder (:func:`ursafe.outputs.config_inputs`).

    Called by :func:`load_cli_config` and :func:`resolve_data_dir`, before the command
    does any work; a no-op outside a command or for a command without outputs.
    """
    from ursafe.outputs import check_outputs, config_inputs

    ctx = click.get_current_context(silent=True)
    if ctx is None:
        return
    outs, staged = ctx.meta.get(_OUTPUTS_KEY, ([], False))
    if not outs:
        return
    ins: list[tuple[str, Path]] = []
    if data_dir is not None:
        ins.append(("--data / URSAFE_DATA / [identify] data_dir", Path(data_dir)))
    value = settings.identify.data_dir
    own = os.path.expanduser(os.path.expandvars(value)) if value else ""
    folders = [data_dir, None if not own or "$" in own else Path(own)]
    ins += config_inputs(settings, folders)
    check_outputs(outs, ins, replaces_folder=staged)


def handle_errors(func: F) -> F:
    """Turn errors into one line on stderr and the exit code of :mod:`ursafe.errors`.

    :class:`UrsafeError` exits with its ``exit_code`` (4 for bad input, 3 for a log that
    could not be evaluated); OS errors (a full disk: :class:`ursafe.io.WriteError` names
    the file), HDF5's reports of them and value errors exit 4; anything unexpected exits 5.
    """

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            check_finite_options()
            check_outputs_not_inputs()
            return func(*args, **kwargs)
        except UrsafeError as exc:
            click.echo(f"error: {plain_numbers(str(exc))}", err=True)
            sys.exit(exc.exit_code)
        except (OSError, ValueError) as exc:
            click.echo(f"error: {plain_numbers(_os_message(exc))}", err=True)
            sys.exit(EXIT_BAD_INPUT)
        except KeyboardInterrupt:
            click.echo("interrupted; no partial output was written", err=True)
            sys.exit(EXIT_INTERRUPTED)
        except (click.exceptions.Exit, click.exceptions.Abort, click.ClickException):
            raise
        except Exception as exc:  # an unexpected failure: one line, unless debugging
            from ursafe.io import write_failure

            if isinstance(exc, RuntimeError) and write_failure(exc) is not None:
                # HDF5's report of an OS error (a full disk while writing): exit 4
                click.echo(f"error: {' '.join(str(exc).split())}", err=True)
                sys.exit(EXIT_BAD_INPUT)
            if os.environ.get("URSAFE_DEBUG"):
                raise
            click.echo(
                f"error: unexpected {type(exc).__name__}: {plain_numbers(str(exc))} (set"
                " URSAFE_DEBUG=1 for the"
                " traceback; please report it)",
                err=True,
            )
            sys.exit(EXIT_INTERNAL)

    return cast(F, wrapper)  # functools.wraps keeps the signature click reads


_NP_SCALAR = None


def plain_numbers(text: str) -> str:
    """``text`` with NumPy scalar reprs as plain numbers: ``np.float64(0.5)`` -> ``0.5``,
    ``np.True_`` -> ``True`` (a message shows values, not Python types)."""
    global _NP_SCALAR
    if "np." not in text:
        return text
    if _NP_SCALAR is None:
        import re

        _NP_SCALAR = re.compile(
            r"np\.(?:float|int|uint|complex|longdouble|clongdouble)\d*\(([^()]*)\)"
            r"|np\.str_\(([^()]*)\)|np\.(True|False)_"
        )
    return _NP_SCALAR.sub(lambda m: next(g for g in m.groups() if g is not None), text)


def _os_message(exc: BaseException) -> str:
    """One line for an OS or value error, naming the file when the error knows it."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    name = getattr(exc, "filename", None)
    if isinstance(exc, OSError) and name is not None and str(name) not in text:
        text = f"{name}: {text}"
    return text


def progress(msg: str) -> None:
    """Print a progress line on stderr (keeps stdout clean for --json)."""
    click.echo(plain_numbers(msg), err=True)


# --------------------------------------------------------------------------- shared options
# The conventions of docs/cli-conventions.md, as reusable decorators.


def config_option(sections: str = "") -> Callable[[F], F]:
    """``-c/--config FILE`` (a TOML file merged over configs/ur10e.toml) and ``--robot``."""
    where = f" (sections {sections})" if sections else ""
    opt = click.option(
        "-c",
        "--config",
        type=click.Path(dir_okay=False, path_type=Path),
        default=None,
        help=f"TOML config merged over configs/ur10e.toml{where}.",
    )

    def deco(func: F) -> F:
        return opt(robot_option(func))

    return deco


def json_option(what: str = "the result") -> Callable[[F], F]:
    """``--json``: print the result as one JSON document on stdout instead of text."""
    return click.option("--json", "as_json", is_flag=True, help=f"Print {what} as JSON on stdout.")


def plot_option(what: str = "the figure") -> Callable[[F], F]:
    """``--plot FILE.png``: write the command's figure."""
    return click.option(
        "--plot",
        type=click.Path(dir_okay=False, path_type=Path),
        default=None,
        metavar="FILE.png",
        help=f"Write {what} to FILE.png.",
    )


def data_option(required: bool = False) -> Callable[[F], F]:
    """``--data DIR`` (or ``URSAFE_DATA``): the folder relative log names are looked up in."""
    return click.option(
        "--data",
        type=click.Path(file_okay=False, path_type=Path),
        envvar="URSAFE_DATA",
        show_envvar=True,
        required=required,
        default=None,
        help="Folder of the recorded logs the config's relative log names refer to"
        " (e.g. ur10e-real).",
    )


def resolve_data_dir(data: Path | None, settings: Settings) -> Path | None:
    """The folder of the recorded logs a workflow gets as ``data_dir``.

    ``--data`` (or its environment variable ``URSAFE_DATA``, read by the option) when
    given; else the settings' ``[identify] data_dir`` with ``$NAME`` / ``~`` expanded here,
    in the CLI (the library expands none); ``None`` when neither names a folder. An
    output of the command inside that folder (or equal to a log the config names in it)
    is refused here, before any work (:func:`check_config_inputs`).
    """
    from ursafe.errors import InputError

    if data is not None:
        if not data.is_dir():
            raise InputError(f"{data}: data folder not found (--data / URSAFE_DATA)")
        folder: Path | None = data.resolve()
    else:
        value = settings.identify.data_dir
        expanded = os.path.expanduser(os.path.expandvars(value)) if value else ""
        folder = None if not expanded or "$" in expanded else Path(expanded)
    check_config_inputs(settings, folder)
    return folder


def jsonable(o: Any) -> Any:
    """``o`` with NumPy values as lists/floats, paths as strings and NaN/inf as ``null``."""
    import math

    if hasattr(o, "tolist"):
        o = o.tolist()
    if isinstance(o, dict):
        return {str(k): jsonable(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [jsonable(v) for v in o]
    if isinstance(o, float):
        return o if math.isfinite(o) else None
    if isinstance(o, Path):
        return str(o)
    return o


def emit_json(doc: Any) -> None:
    """Print ``doc`` as one JSON document on stdout (see :func:`jsonable`)."""
    import json

    click.echo(json.dumps(jsonable(doc), indent=2, allow_nan=False))


#: where ``--robot`` stores its value for :func:`load_cli_config` (click context meta)
_ROBOT_KEY = "ursafe.robot"


def _store_robot(ctx: click.Context, _param: click.Parameter, value: str | None) -> str | None:
    if value:
        ctx.meta[_ROBOT_KEY] = value.lower()
    return value


#: ``--robot``'s help where it selects the config's arm (most commands)
ROBOT_HELP = "Built-in robot (default: [model] robot of the config, ur10e)."


def robot_choice_option(help: str = ROBOT_HELP) -> Callable[[F], F]:
    """``--robot ARM`` with its own help text (what the arm is on this command).

    The value goes to :func:`load_cli_config` (it overrides ``[model] robot`` and
    ``[model] urdf`` of the config and selects the arm's defaults); a command that uses
    the arm itself (the robot a fake reports, the one a monitor expects) reads it with
    :func:`cli_robot`.
    """
    from ursafe.config import BUILTIN_ROBOTS

    return click.option(
        "--robot",
        type=click.Choice(BUILTIN_ROBOTS, case_sensitive=False),
        default=None,
        expose_value=False,
        callback=_store_robot,
        help=help,
    )


def robot_option(func: F) -> F:
    """``--robot ARM``: a built-in arm, for every command that reads a config.

    The value goes to :func:`load_cli_config` (it overrides ``[model] robot`` and
    ``[model] urdf`` of the config and selects the arm's defaults).
    """
    return robot_choice_option()(func)


def cli_robot() -> str | None:
    """This command's ``--robot`` (lower case), None when it was not given."""
    ctx = click.get_current_context(silent=True)
    value = ctx.meta.get(_ROBOT_KEY) if ctx is not None else None
    return str(value) if value else None


def with_robot(config_option: Callable[[F], F]) -> Callable[[F], F]:
    """A ``-c/--config`` option decorator that also adds ``--robot``."""

    def deco(func: F) -> F:
        return config_option(robot_option(func))

    return deco


def _load_cli(path: Any) -> tuple[dict[str, Any], Settings]:
    """The merged config of ``path`` with this command's ``--robot`` and its settings,
    its inputs checked against the command's outputs."""
    from ursafe.config import load_config
    from ursafe.settings import Settings

    ctx = click.get_current_context(silent=True)
    robot = ctx.meta.get(_ROBOT_KEY) if ctx is not None else None
    cfg = load_config(path, robot=robot)
    settings = Settings.from_config(cfg, str(path or "config"))
    check_config_inputs(settings)
    return cfg, settings


def load_cli_config(path: Any = None) -> dict[str, Any]:
    """:func:`ursafe.config.load_config` of ``path`` with this command's ``--robot``.

    The config's values that name existing files or folders are inputs: an output of
    the command that would replace one is refused here (:func:`check_config_inputs`).
    The commands that pass typed settings down use :func:`load_cli_settings`.
    """
    return _load_cli(path)[0]


def load_cli_settings(path: Any = None) -> Settings:
    """:class:`~ursafe.settings.Settings` of ``path`` with this command's ``--robot``:
    :func:`load_cli_config`, built once into the typed settings the stages receive."""
    return _load_cli(path)[1]


def event_note(e: dict[str, Any]) -> str:
    """``link 6, |F| 41 N`` for an event (isolation and force estimate)."""
    iso = e.get("isolation") or {}
    f = e.get("force") or {}
    link = iso.get("link")
    out = f"link {link if link is not None else '?'}"
    alt = iso.get("alternatives") or []
    if alt:
        out += f" (or {'/'.join(map(str, alt))})"
    if f.get("peak") is not None and f.get("valid"):
        out += f", |F| {f['peak']:.0f} N"
    return out

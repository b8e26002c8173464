"""Shared click options and small CLI helpers: one definition (and one help text) each.

The conventions of docs/cli-conventions.md as decorators, so that an option that
means the same on several commands is written once: its flags, parameter name,
type, metavar and help text. Where the meaning differs by command (what an output
file holds, which config sections apply) the factory takes that part as an
argument. The decorators of :mod:`ursafe.cli.common` (``json_option``,
``plot_option``, ``data_option``, ``robot_option``) are re-exported here, so a CLI
module imports its options from one place.

Besides the options: :func:`options` (several option decorators as one),
:func:`load_model_and_thresholds`, :func:`read_log` (a log with its import notes on
stderr) and :func:`report` (the ``--json`` document or the text lines).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, Protocol, TypeVar

import click

from ursafe.cli.common import (
    ROBOT_HELP,
    cli_robot,
    data_option,
    emit_json,
    json_option,
    plot_option,
    progress,
    robot_choice_option,
    robot_option,
)

F = TypeVar("F", bound=Callable[..., Any])


class Decorator(Protocol):
    """What ``click.option(...)`` returns: a decorator giving back the function it gets."""

    def __call__(self, func: F, /) -> F: ...


__all__ = [
    "FILE",
    "FOLDER",
    "Decorator",
    "cli_robot",
    "config_option",
    "data_option",
    "friction_eps_option",
    "json_flag",
    "json_option",
    "load_model_and_thresholds",
    "logs_argument",
    "model_argument",
    "observer_labels_option",
    "options",
    "output_option",
    "payload_mass_option",
    "detection_payload_options",
    "payload_from_options",
    "plot_option",
    "rate_option",
    "read_log",
    "renamed_option",
    "report",
    "robot_choice_option",
    "robot_option",
    "seconds_option",
    "thresholds_option",
]

#: A file path (a folder is refused by click).
FILE = click.Path(dir_okay=False, path_type=Path)
#: A folder path (a file is refused by click).
FOLDER = click.Path(file_okay=False, path_type=Path)

#: The config every ``-c`` file is merged over.
DEFAULT_CONFIG = "configs/ur10e.toml"
#: How the commands reading their settings through :func:`ursafe.config.load_config`
#: name that default.
BUILTIN_DEFAULT = "the built-in default"


def options(*decorators: Decorator) -> Decorator:
    """Several option decorators as one, in the order given (that of ``--help``)."""

    def deco(func: F) -> F:
        for d in reversed(decorators):
            func = d(func)
        return func

    return deco


# --------------------------------------------------------------------------- config


def config_option(
    note: str = "",
    *,
    over: str = DEFAULT_CONFIG,
    name: str = "config",
    robot: bool = True,
    robot_help: str = ROBOT_HELP,
) -> Decorator:
    """``-c/--config FILE``: a TOML file merged over ``over``, then (``robot``) ``--robot``.

    ``note`` (e.g. ``"sections [model]"``) says in brackets which sections apply;
    ``name`` is the parameter the command receives; ``robot_help`` what ``--robot``
    means on the command when it does more than select the config's arm.
    """
    where = f" ({note})" if note else ""
    opt = click.option(
        "-c",
        "--config",
        name,
        type=FILE,
        default=None,
        help=f"TOML config merged over {over}{where}.",
    )
    if not robot:
        return opt
    return options(opt, robot_choice_option(robot_help))


# --------------------------------------------------------------------------- renamed options


def renamed_option(*decls: str, old: str, **kw: Any) -> Decorator:
    """An option that was renamed: ``click.option(*decls, **kw)`` and, hidden, its old
    spelling ``old`` (kept for one release).

    The old spelling still works: its value is the option's, and it prints one
    deprecation line on stderr. Both spellings at once are a usage error (exit 2). The
    hidden option has the new one's type and metavar; ``--help`` and the CLI reference
    show only the new spelling.
    """
    new = max((d for d in decls if d.startswith("--")), key=len)
    name = new[2:].replace("-", "_")
    key = f"ursafe.renamed.{name}"
    given = (click.core.ParameterSource.COMMANDLINE, click.core.ParameterSource.ENVIRONMENT)

    def both() -> click.UsageError:
        return click.UsageError(f"{old} is the old spelling of {new}: give {new} only")

    def take_old(ctx: click.Context, _param: click.Parameter, value: Any) -> Any:
        # runs after the old spelling's callback when only that one was given (click
        # processes the options given on the command line first)
        if key not in ctx.meta:
            return value
        if ctx.get_parameter_source(name) in given:
            raise both()
        return ctx.meta[key]

    def store_old(ctx: click.Context, _param: click.Parameter, value: Any) -> None:
        if value is None:
            return
        progress(f"warning: {old} is deprecated and will be removed in the next release: use {new}")
        if ctx.get_parameter_source(name) in given:
            raise both()
        ctx.meta[key] = value

    hidden = click.option(
        old,
        f"{name}_old_spelling",
        type=kw.get("type"),
        metavar=kw.get("metavar"),
        default=None,
        hidden=True,
        expose_value=False,
        callback=store_old,
        help=f"The old spelling of {new} (deprecated; removed in the next release).",
    )
    return options(click.option(*decls, name, callback=take_old, **kw), hidden)


# --------------------------------------------------------------------------- outputs


def output_option(
    help: str,
    *,
    folder: bool = False,
    required: bool = True,
    name: str | None = None,
    **kw: Any,
) -> Decorator:
    """``-o/--output``: the command's main output, a file or (``folder``) a folder."""
    decls = ["-o", "--output"] + ([name] if name else [])
    if not required:
        kw.setdefault("default", None)
    return click.option(*decls, type=FOLDER if folder else FILE, required=required, help=help, **kw)


def json_flag(help: str) -> Decorator:
    """``--json`` with its own help text (:func:`json_option` words the usual one)."""
    return click.option("--json", "as_json", is_flag=True, help=help)


def report(as_json: bool, doc: Any, lines: str | Iterable[str] = ()) -> None:
    """Print the result: ``doc`` as the one JSON document, or the text ``lines``."""
    if as_json:
        emit_json(doc)
        return
    for line in [lines] if isinstance(lines, str) else lines:
        click.echo(line)


# --------------------------------------------------------------------------- quantities


def seconds_option(
    flag: str,
    help: str,
    *,
    positive: bool = False,
    **kw: Any,
) -> Decorator:
    """A duration in seconds (``S``): ``>= 0``, or ``> 0`` with ``positive``; None = unset."""
    return click.option(
        flag,
        type=click.FloatRange(min=0.0, min_open=positive),
        default=None,
        metavar="S",
        help=help,
        **kw,
    )


def rate_option(
    help: str,
    *,
    low: float = 0.0,
    high: float | None = None,
    old: str | None = None,
) -> Decorator:
    """``--rate HZ``: a sample rate, the one name of every rate (``> low``, or within
    ``[low, high]`` when ``high`` is given; None: the config's). ``old``: a former
    spelling kept as a hidden, deprecated alias (:func:`renamed_option`)."""
    kind = click.FloatRange(min=low, max=high, min_open=high is None)
    kw: dict[str, Any] = {"type": kind, "default": None, "metavar": "HZ", "help": help}
    if old is None:
        return click.option("--rate", **kw)
    return renamed_option("--rate", old=old, **kw)


def payload_mass_option(help: str) -> Decorator:
    """``--payload-mass KG``: the payload on the flange (default 0)."""
    return click.option(
        "--payload-mass",
        type=float,
        default=0.0,
        show_default=True,
        metavar="KG",
        help=help,
    )


def detection_payload_options() -> Decorator:
    """``--payload-mass KG --payload-com X,Y,Z --payload-inertia I`` of ``thresholds``,
    ``detect`` and ``monitor``: the payload their observers' model carries instead of
    the one the logs (or the controller) declare (``[detection] payload_*``)."""

    def deco(f: F) -> F:
        f = click.option(
            "--payload-inertia", default=None, metavar="IXX,IYY,IZZ,IXY,IXZ,IYZ",
            help="Its inertia about its centre of mass [kg m^2] (UR's 6 values); "
            "default: a point mass.",
        )(f)  # fmt: skip
        f = click.option(
            "--payload-com", default=None, metavar="X,Y,Z",
            help="Its centre of mass in tool0 [m] (default 0,0,0).",
        )(f)  # fmt: skip
        return click.option(
            "--payload-mass", type=float, default=None, metavar="KG",
            help="The payload the detection assumes [kg], instead of the logs' declaration "
            "(payload_mass, payload_com attributes) or the controller's.",
        )(f)  # fmt: skip

    return deco


def payload_from_options(mass: float | None, com: str | None, inertia: str | None) -> Any:
    """The :class:`~ursafe.model.payload.Payload` of :func:`detection_payload_options`
    (None when ``--payload-mass`` is not given)."""
    from ursafe.model.payload import Payload

    if mass is None:
        if com is not None or inertia is not None:
            raise click.UsageError("--payload-com / --payload-inertia need --payload-mass")
        return None

    def floats(text: str, flag: str, n: int) -> tuple[float, ...]:
        try:
            v = tuple(float(x) for x in text.split(","))
        except ValueError:
            raise click.BadParameter(f"{text!r}: expected {n} numbers", param_hint=flag) from None
        if len(v) != n:
            raise click.BadParameter(f"{text!r}: expected {n} numbers", param_hint=flag)
        return v

    c = floats(com, "'--payload-com'", 3) if com is not None else (0.0, 0.0, 0.0)
    i = list(floats(inertia, "'--payload-inertia'", 6)) if inertia is not None else None
    try:
        return Payload(float(mass), c, i, "command line")
    except ValueError as exc:
        raise click.BadParameter(str(exc), param_hint="'--payload-mass'") from None


#: ``--friction-eps`` of the commands reading a model.json (its precedence:
#: :func:`ursafe.estimation.model_file.resolve_friction_eps`).
FRICTION_EPS_HELP = (
    "Smooth the Coulomb sign as tanh(qd/eps) (0 = sign). Default: model.json, then config."
)
#: ``--observer`` of the commands running the detectors of a thresholds file.
OBSERVER_LABELS_HELP = "Detector of the thresholds file to run (repeatable). Default: all of them."


def friction_eps_option(
    help: str = FRICTION_EPS_HELP,
    *,
    nonnegative: bool = False,
) -> Decorator:
    """``--friction-eps RAD/S``: the smooth sign of Eq. (3), ``tanh(qd/eps)``."""
    return click.option(
        "--friction-eps",
        type=click.FloatRange(min=0.0) if nonnegative else float,
        default=None,
        metavar="RAD/S",
        help=help,
    )


# --------------------------------------------------------------------------- models and logs


def model_argument(name: str = "model_path") -> Decorator:
    """The identified ``MODEL.json`` (the first argument of the detection commands)."""
    return click.argument(name, metavar="MODEL.json", type=FILE)


def logs_argument(metavar: str, name: str = "logs") -> Decorator:
    """One or more logs (HDF5, UR CSV or RTDE CSV)."""
    return click.argument(name, metavar=metavar, nargs=-1, required=True, type=FILE)


def thresholds_option(help: str = "Thresholds JSON.") -> Decorator:
    """``--thresholds FILE`` (required): the file of ``ursafe thresholds``."""
    return click.option("--thresholds", "thresholds_path", required=True, type=FILE, help=help)


def observer_labels_option(help: str = OBSERVER_LABELS_HELP) -> Decorator:
    """``--observer LABEL`` (repeatable): which detectors of a thresholds file run."""
    return click.option("--observer", "observers", multiple=True, metavar="LABEL", help=help)


def load_model_and_thresholds(
    model_path: Path, thresholds_path: Path, friction_eps: float | None = None
) -> tuple[Any, Any, Any, dict[str, Any]]:
    """``(model, drive_gains, model_file, thresholds)`` for replaying or monitoring.

    The thresholds file is read first; its ``friction_eps`` (the smooth sign the bounds
    were computed with) applies unless ``friction_eps`` is given.
    """
    from ursafe.detection.thresholds.file import read_thresholds
    from ursafe.estimation.model_file import load_model
    from ursafe.io import malformed_as_input_error

    with malformed_as_input_error(thresholds_path, "thresholds file"):
        th = read_thresholds(thresholds_path)
    eps = th.get("friction_eps") if friction_eps is None else friction_eps
    mf = load_model(model_path)
    return mf.dynamics(eps), mf.drive_gains, mf, th


def read_log(path: Path) -> Any:
    """A log in any of the three formats; the import notes of a CSV log go to stderr."""
    from ursafe.experiment.importers import load_any_log

    log, notes = load_any_log(path)
    for line in notes:
        progress(line)
    return log

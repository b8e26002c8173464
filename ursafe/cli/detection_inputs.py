"""What the detection commands share: the model and log readers, and their options.

``ursafe thresholds`` (:mod:`ursafe.cli.thresholds`) and ``ursafe detect``
(:mod:`ursafe.cli.detection`) read a model file and logs the same way and take the
same configuration and friction options. The readers are called through this
module (``detection_inputs.load_model(...)``) so that a test can replace them.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import click

from ursafe.cli.options import BUILTIN_DEFAULT, Decorator, config_option, friction_eps_option
from ursafe.cli.options import read_log as _read_options_log

if TYPE_CHECKING:
    import numpy as np

    from ursafe.experiment.log import Log
    from ursafe.observers.dynamics import DynamicsModel


def load_model(
    path: Path, friction_eps: float | None
) -> tuple[DynamicsModel, np.ndarray, np.ndarray]:
    """``(model, drive_gains, pi)`` of ``model.json`` (monkeypatched in tests)."""
    from ursafe.estimation.model_file import load_model as _load

    m = _load(path)
    return m.dynamics(friction_eps), m.drive_gains, m.pi


def read_log(path: Path) -> Log:
    """Read a log (monkeypatched in tests)."""
    return _read_options_log(path)


def same_robot(model_path: Path, log: Log, log_path: Path) -> None:
    """Refuse a log of another robot than the model's."""
    from ursafe.estimation.model_file import check_log_robot

    check_log_robot(model_path, log, str(log_path))


#: ``-c/--config`` of the detection commands.
CONFIG_OPTION = config_option(
    "[observers], [thresholds], [detection]", over=BUILTIN_DEFAULT, name="config_path"
)
#: ``--friction-eps`` of the detection commands.
EPS_OPTION = friction_eps_option()


def _finite(_ctx: click.Context, _param: click.Parameter, value: float | None) -> float | None:
    if value is not None and not math.isfinite(value):
        raise click.BadParameter(f"{value} is not a finite number")
    return value


def nonneg_option(flag: str, help_text: str, metavar: str | None = None) -> Decorator:
    """A finite ``>= 0`` float option defaulting to the config (None)."""
    return click.option(
        flag,
        type=click.FloatRange(min=0.0),
        default=None,
        metavar=metavar,
        help=help_text,
        callback=_finite,
    )

"""The ``ursafe`` console script: a click group collecting every stage's commands.

Each area of the library has its own CLI module exposing ``COMMANDS`` (a list
of click commands or groups); this file only assembles them.
"""

from __future__ import annotations

import importlib

import click

from ursafe import __version__

#: CLI modules, in pipeline order. Each defines ``COMMANDS: list[click.Command]``.
CLI_MODULES = [
    "ursafe.cli.model",
    "ursafe.cli.trajectory",
    "ursafe.cli.experiment",
    "ursafe.cli.identification",
    "ursafe.cli.payload",
    "ursafe.cli.crossval",
    "ursafe.cli.export",
    "ursafe.cli.friction",
    "ursafe.cli.thresholds",
    "ursafe.cli.detection",
    "ursafe.cli.live",
    "ursafe.cli.tuning",
    "ursafe.cli.evaluate",
    "ursafe.cli.fleet",
    "ursafe.cli.pipeline",
]


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="ursafe")
def main() -> None:
    """ursafe: from no dynamic model to collision detection from joint currents.

    The roadmap (paper §2.1-§2.3): regressor and base parameters, excitation
    trajectory, experiment, processing, estimation, validation, observers,
    thresholds, detection. Run ``ursafe COMMAND --help`` for each step.
    """


for _name in CLI_MODULES:
    _mod = importlib.import_module(_name)
    for _cmd in getattr(_mod, "COMMANDS", []):
        main.add_command(_cmd)


if __name__ == "__main__":  # pragma: no cover
    main()

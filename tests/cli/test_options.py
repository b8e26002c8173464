"""The shared click options (ursafe.cli.options) and the published test model."""

from __future__ import annotations

import json

import click
import numpy as np
from click.testing import CliRunner

from ursafe.cli.options import (
    BUILTIN_DEFAULT,
    config_option,
    json_flag,
    options,
    output_option,
    rate_option,
    renamed_option,
    report,
    seconds_option,
)


def _command(*decorators) -> click.Command:
    @click.command("probe")
    @options(*decorators)
    def probe(**kw) -> None:
        click.echo(json.dumps({k: str(v) for k, v in kw.items()}))

    return probe


def test_options_keep_their_order_and_config_brings_robot() -> None:
    cmd = _command(
        seconds_option("--duration", "How long."),
        output_option("The file.", required=False),
        config_option("sections [model]"),
    )
    assert [p.opts[0] for p in cmd.params] == ["--duration", "-o", "-c", "--robot"]
    c = next(p for p in cmd.params if p.name == "config")
    assert c.help == "TOML config merged over configs/ur10e.toml (sections [model])."


def test_config_option_variants() -> None:
    cmd = _command(config_option("[live]", over=BUILTIN_DEFAULT, name="config_path", robot=False))
    (c,) = cmd.params
    assert c.name == "config_path" and c.opts == ["-c", "--config"]
    assert c.help == "TOML config merged over the built-in default ([live])."


def test_config_option_robot_help() -> None:
    cmd = _command(config_option(robot_help="The robot stored in the log."))
    robot = next(p for p in cmd.params if p.opts == ["--robot"])
    assert robot.help == "The robot stored in the log."


def test_rate_option_ranges() -> None:
    cmd = _command(rate_option("A rate."))
    live = _command(rate_option("An RTDE rate.", low=1.0, high=500.0))
    runner = CliRunner()
    assert runner.invoke(cmd, ["--rate", "0"]).exit_code == 2
    assert json.loads(runner.invoke(cmd, ["--rate", "0.5"]).output)["rate"] == "0.5"
    assert runner.invoke(live, ["--rate", "0.5"]).exit_code == 2
    assert runner.invoke(live, ["--rate", "501"]).exit_code == 2
    assert json.loads(runner.invoke(live, ["--rate", "500"]).output)["rate"] == "500.0"
    (p,) = cmd.params
    assert p.opts == ["--rate"] and p.metavar == "HZ"


def test_renamed_option_keeps_the_old_spelling_hidden() -> None:
    cmd = _command(renamed_option("--threads", old="--workers", type=int, default=1, help="T."))
    new, old = cmd.params
    assert new.opts == ["--threads"] and not new.hidden
    assert old.opts == ["--workers"] and old.hidden and not old.expose_value
    runner = CliRunner()
    assert json.loads(runner.invoke(cmd, []).stdout) == {"threads": "1"}
    r = runner.invoke(cmd, ["--workers", "3"])
    assert json.loads(r.stdout) == {"threads": "3"}
    assert r.stderr == (
        "warning: --workers is deprecated and will be removed in the next release: use --threads\n"
    )
    r = runner.invoke(cmd, ["--workers", "3", "--threads", "2"])
    assert r.exit_code == 2 and "give --threads only" in r.stderr
    assert "--workers" not in runner.invoke(cmd, ["--help"]).output


def test_seconds_option_ranges() -> None:
    cmd = _command(
        seconds_option("--duration", "How long."),
        seconds_option("--timeout", "How long.", positive=True),
    )
    runner = CliRunner()
    assert runner.invoke(cmd, ["--duration", "0"]).exit_code == 0
    assert runner.invoke(cmd, ["--timeout", "0"]).exit_code == 2
    res = runner.invoke(cmd, ["--timeout", "1.5"])
    assert json.loads(res.output)["timeout"] == "1.5"


def test_output_option_required_and_folder(tmp_path) -> None:
    cmd = _command(output_option("A folder.", folder=True, name="outdir"))
    runner = CliRunner()
    assert runner.invoke(cmd, []).exit_code == 2
    f = tmp_path / "file"
    f.write_text("x")
    assert runner.invoke(cmd, ["-o", str(f)]).exit_code == 2
    res = runner.invoke(cmd, ["-o", str(tmp_path)])
    assert json.loads(res.output)["outdir"] == str(tmp_path)


def test_report_prints_json_or_text() -> None:
    @click.command()
    @json_flag("As JSON.")
    def cmd(as_json: bool) -> None:
        report(as_json, {"x": np.float64(1.5), "bad": float("nan")}, ["one", "two"])

    runner = CliRunner()
    assert runner.invoke(cmd, []).output == "one\ntwo\n"
    assert json.loads(runner.invoke(cmd, ["--json"]).output) == {"x": 1.5, "bad": None}


def test_published_model(tmp_path) -> None:
    """The paper's Table 2 on the URDF inertials, as pi and as a model.json."""
    from ursafe.estimation.model_file import load_model
    from ursafe.model import load_robot
    from ursafe.testing.models import (
        PAPER_DRIVE_GAINS,
        PAPER_FRICTION,
        PAPER_ROTOR_INERTIA,
        paper_pi,
        write_paper_model,
    )

    robot = load_robot()
    pi = paper_pi(robot).reshape(6, 14)
    np.testing.assert_array_equal(pi[:, :10], robot.pi_urdf.reshape(6, 14)[:, :10])
    np.testing.assert_array_equal(pi[:, 10], PAPER_ROTOR_INERTIA)
    np.testing.assert_array_equal(pi[:, 11:], PAPER_FRICTION)
    mf = load_model(write_paper_model(tmp_path / "model.json", robot))
    np.testing.assert_array_equal(mf.pi, pi.ravel())
    np.testing.assert_array_equal(mf.drive_gains, PAPER_DRIVE_GAINS)
    assert mf.friction_eps == 0.01 and mf.urdf is None

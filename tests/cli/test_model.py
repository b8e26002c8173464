"""CLI of the model stage (`ursafe regressor`, `base`, `model`) and --help everywhere."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from ursafe.cli.main import main

PENDULUM = """<?xml version="1.0"?>
<robot name="cli_pendulum">
  <link name="base"/>
  <link name="arm">
    <inertial>
      <origin xyz="0 0 -0.3"/>
      <mass value="1.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
  </link>
  <joint name="hinge" type="revolute">
    <parent link="base"/>
    <child link="arm"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="10" velocity="2"/>
  </joint>
</robot>
"""


def run(*args: str):
    return CliRunner().invoke(main, list(args), catch_exceptions=True)


def assert_one_line_error(result, *fragments: str) -> None:
    assert result.exit_code != 0
    assert result.exception is None or isinstance(result.exception, SystemExit)
    text = result.output.strip()
    assert "Traceback" not in text
    lines = text.splitlines()
    assert len(lines) == 1, text
    assert lines[0].startswith("error: ")
    for f in fragments:
        assert f in lines[0], (f, lines[0])


def all_commands(group: click.Group, prefix: tuple[str, ...] = ()):
    for name, cmd in group.commands.items():
        yield (*prefix, name), cmd
        if isinstance(cmd, click.Group):
            yield from all_commands(cmd, (*prefix, name))


# --------------------------------------------------------------------------- help


def test_top_level_help() -> None:
    r = run("--help")
    assert r.exit_code == 0
    for name in ("regressor", "base", "model"):
        assert name in r.output


def test_help_on_every_subcommand() -> None:
    cmds = list(all_commands(main))
    assert {("regressor",), ("base",), ("model",)} <= {c for c, _ in cmds}
    for path, _ in cmds:
        r = run(*path, "--help")
        assert r.exit_code == 0, (path, r.output)
        assert r.output.startswith("Usage: "), path
        assert "Traceback" not in r.output


# --------------------------------------------------------------------------- commands


def test_model_report() -> None:
    r = run("model")
    assert r.exit_code == 0, r.output
    assert "robot 'ur10e'" in r.output
    assert "shoulder_pan_joint" in r.output and "wrist_3_joint" in r.output
    assert "58 base parameters (40 rigid + rotor, 18 friction)" in r.output


def test_base_writes_json(tmp_path: Path) -> None:
    out = tmp_path / "sub" / "base.json"
    r = run("base", "-o", str(out))
    assert r.exit_code == 0, r.output
    assert r.output.splitlines()[0].startswith("58 base parameters: 40 rigid-body + rotor inertia")
    assert "pi_b[ 0] = J1 + Izz1 + " in r.output
    d = json.loads(out.read_text())
    assert d["n_base"] == 58 and len(d["combinations"]) == 58
    assert not list(out.parent.glob(".*tmp"))  # written atomically, no leftovers


def test_regressor_writes_module(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("URSAFE_CACHE", str(tmp_path / "cache"))
    urdf = tmp_path / "p.urdf"
    urdf.write_text(PENDULUM)
    out = tmp_path / "gen.py"
    r = run("regressor", "--urdf", str(urdf), "-o", str(out))
    assert r.exit_code == 0, r.output
    assert f"wrote {out}" in r.output
    src = out.read_text()
    assert src.startswith("# GENERATED CODE - DO NOT EDIT.")
    compile(src, str(out), "exec")
    r = run("base", "--urdf", str(urdf), "--samples", "20")
    assert r.exit_code == 0, r.output
    assert r.output.startswith("6 base parameters: 3 rigid-body + rotor inertia, 3 friction")
    assert "= J1 + Iyy1" in r.output  # the rotor inertia named first (pivot tie-break)


# --------------------------------------------------------------------------- errors


@pytest.mark.parametrize("command", ["model", "base", "regressor"])
def test_missing_urdf(tmp_path: Path, command: str) -> None:
    path = tmp_path / "absent.urdf"
    assert_one_line_error(run(command, "--urdf", str(path)), "absent.urdf", "not found")


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ('<robot name="r"><link name="a"></robot>', "malformed URDF"),
        (
            PENDULUM.replace('type="revolute"', 'type="prismatic"'),
            "<joint name='hinge'>: type 'prismatic' is not supported",
        ),
        (
            PENDULUM.replace(
                "</robot>",
                '<link name="b"/><joint name="j2" type="revolute">'
                '<parent link="base"/><child link="b"/>'
                '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>',
            ),
            "branches into two chains of moving joints",
        ),
    ],
)
@pytest.mark.parametrize("command", ["model", "base", "regressor"])
def test_bad_urdf_one_line(tmp_path: Path, command: str, text: str, fragment: str) -> None:
    path = tmp_path / "bad.urdf"
    path.write_text(text)
    out = tmp_path / "out.py"
    extra = ["-o", str(out)] if command == "regressor" else []
    assert_one_line_error(run(command, "--urdf", str(path), *extra), "bad.urdf", fragment)
    assert not out.exists()


def test_base_too_few_samples() -> None:
    assert_one_line_error(run("base", "--samples", "3"), "3 samples give 18 rows")


def test_bad_option_value() -> None:
    r = run("base", "--seed", "zero")
    assert r.exit_code == 2
    assert "Traceback" not in r.output and "'zero' is not a valid integer" in r.output


def test_subprocess_error_has_no_traceback(tmp_path: Path) -> None:
    """The real console entry point (not CliRunner): one line on stderr, exit 4 (bad input)."""
    path = tmp_path / "broken.urdf"
    path.write_text("<robot")
    script = Path(sys.executable).parent / "ursafe"
    cmd = [str(script)] if script.exists() else [sys.executable, "-m", "ursafe.cli.main"]
    p = subprocess.run(
        [*cmd, "model", "--urdf", str(path)], capture_output=True, text=True, timeout=120
    )
    assert p.returncode == 4
    assert p.stdout == ""
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and "broken.urdf" in lines[0]
    assert "Traceback" not in p.stderr
    h = subprocess.run([*cmd, "--help"], capture_output=True, text=True, timeout=120)
    assert h.returncode == 0 and "Usage: " in h.stdout

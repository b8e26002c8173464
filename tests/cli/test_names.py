"""One name per concept across the commands (docs/cli-conventions.md, "Names").

The commands are found by walking the ``ursafe`` click group (``ursafe.cli.main:main``;
the groups ``trajectory`` and ``tune`` only dispatch, their commands are checked), so a
command added later is checked too: ``-c/--config`` everywhere, the one ``--robot``
wherever a robot is touched, ``--rate HZ`` for every sample rate, ``--workers`` for
processes and ``--threads`` for threads. The renamed spellings (``--frequency`` of
``monitor`` and ``record``, the thread count ``--workers`` of ``detect``) are hidden
aliases for one release: they still work and print a deprecation line on stderr.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import click
import numpy as np
import pytest
from click.testing import CliRunner

from ursafe.cli.main import main
from ursafe.config import BUILTIN_ROBOTS, CONFIG_DIR
from ursafe.errors import InputError


def leaf_commands(group: click.Group, prefix: tuple[str, ...] = ()):
    for name, cmd in group.commands.items():
        if isinstance(cmd, click.Group):
            yield from leaf_commands(cmd, (*prefix, name))
        else:
            yield " ".join((*prefix, name)), cmd


COMMANDS: dict[str, click.Command] = dict(leaf_commands(main))
NAMES = sorted(COMMANDS)

#: The commands that touch a robot: each has the shared ``--robot ARM``.
ROBOT_COMMANDS = [
    "base", "crossval", "detect", "drive-gains", "estimate", "evaluate", "export-urdf",
    "fake-robot", "fleet", "friction", "identify", "import", "model", "monitor", "payload",
    "process", "record", "regressor", "reproduce", "reproduce-real", "run", "simulate",
    "thresholds", "trajectory export", "trajectory import", "trajectory optimize",
    "trajectory show", "trajectory sweep", "tune kalman", "tune ndob", "validate",
]  # fmt: skip
#: Commands without ``--robot``, and why (each says so in its help).
NO_ROBOT: dict[str, str] = {
    "simulate-fleet": "simulates UR10e arms: the fleet simulation has the UR10e's model only",
}
#: The renamed spellings: command -> (old flag, new flag, parameter, a value).
RENAMED: dict[str, tuple[str, str, str, str]] = {
    "monitor": ("--frequency", "--rate", "rate", "125"),
    "record": ("--frequency", "--rate", "rate", "125"),
    "detect": ("--workers", "--threads", "threads", "2"),
}
#: The arguments each renamed command needs to parse (files are not opened).
REQUIRED: dict[str, list[str]] = {
    "monitor": ["monitor", "127.0.0.1", "--model", "m.json", "--thresholds", "th.json"],
    "record": ["record", "127.0.0.1", "-o", "r.h5"],
    "detect": ["detect", "m.json", "log.h5", "--thresholds", "th.json"],
}


def _options(cmd: click.Command, hidden: bool = False) -> dict[str, click.Option]:
    return {
        o: p
        for p in cmd.params
        if isinstance(p, click.Option) and (hidden or not p.hidden)
        for o in (*p.opts, *p.secondary_opts)
    }


def _invoke(args: list[str]):
    return CliRunner().invoke(main, args, catch_exceptions=False)


def test_the_walk_finds_every_command() -> None:
    assert {"monitor", "export-urdf", "trajectory optimize", "tune ndob", "fleet"} <= set(NAMES)
    assert len(NAMES) >= 30


def test_every_command_is_classified_for_robot() -> None:
    """A command added later must say whether it touches a robot."""
    assert not set(ROBOT_COMMANDS) & set(NO_ROBOT)
    assert set(ROBOT_COMMANDS) | set(NO_ROBOT) == set(NAMES)


@pytest.mark.parametrize("name", NAMES)
def test_config_on_every_command(name: str) -> None:
    opts = _options(COMMANDS[name])
    assert "-c" in opts and "--config" in opts, f"{name}: no -c/--config"
    assert opts["-c"] is opts["--config"], name


@pytest.mark.parametrize("name", NAMES)
def test_robot_on_every_command_that_touches_one(name: str) -> None:
    cmd = COMMANDS[name]
    opts = _options(cmd)
    if name in NO_ROBOT:
        assert "--robot" not in opts, f"{name} is listed without --robot but has it"
        assert "no --robot" in (cmd.help or ""), f"{name}: its help must say why no --robot"
        return
    assert "--robot" in opts, f"{name}: touches a robot but has no --robot"
    robot = opts["--robot"]
    assert robot.opts == ["--robot"], (name, robot.opts)
    assert isinstance(robot.type, click.Choice), name  # the shared option: a built-in arm
    assert tuple(robot.type.choices) == BUILTIN_ROBOTS, name


@pytest.mark.parametrize("name", NAMES)
def test_one_name_per_rate(name: str) -> None:
    """A sample rate is ``--rate HZ``; no visible ``--frequency`` (or ``--freq``/``--hz``)."""
    for p in COMMANDS[name].params:
        if not isinstance(p, click.Option) or p.hidden:
            continue
        for o in p.opts:
            assert not re.fullmatch(r"--(freq|frequency|hz|sample-rate|log-rate)", o), (name, o)
        if p.metavar == "HZ" or "--rate" in p.opts:
            assert p.opts == ["--rate"] and p.metavar == "HZ", (name, p.opts, p.metavar)


@pytest.mark.parametrize("name", NAMES)
def test_workers_are_processes_threads_are_threads(name: str) -> None:
    opts = _options(COMMANDS[name])
    workers, threads = opts.get("--workers"), opts.get("--threads")
    if workers is not None:
        text = (workers.help or "").lower()
        assert "process" in text, f"{name}: --workers is not processes: {workers.help}"
        assert not text.startswith("thread"), (name, workers.help)
    if threads is not None:
        assert (threads.help or "").lower().startswith("thread"), (name, threads.help)


def test_the_renamed_spellings_are_hidden() -> None:
    for name, (old, new, _param, _value) in RENAMED.items():
        every = _options(COMMANDS[name], hidden=True)
        assert old in every and every[old].hidden, (name, old)
        assert new in _options(COMMANDS[name]), (name, new)
        help_text = CliRunner().invoke(main, [*name.split(), "--help"]).output
        assert old not in help_text, (name, old)


@pytest.mark.parametrize("name", sorted(RENAMED))
def test_old_spellings_still_work_and_warn(name: str, monkeypatch) -> None:
    old, new, param, value = RENAMED[name]
    got: dict[str, Any] = {}
    monkeypatch.setattr(COMMANDS[name], "callback", lambda **kw: got.update(kw))
    r = _invoke([*REQUIRED[name], old, value])
    assert r.exit_code == 0, r.output
    assert float(got[param]) == float(value)
    warning = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert warning == [
        f"warning: {old} is deprecated and will be removed in the next release: use {new}"
    ]
    assert r.stdout == ""
    got.clear()
    r = _invoke([*REQUIRED[name], new, value])
    assert r.exit_code == 0 and float(got[param]) == float(value) and r.stderr == ""
    r = _invoke([*REQUIRED[name], new, value, old, value])
    assert r.exit_code == 2 and f"give {new} only" in r.stderr


def test_record_rate_and_robot_reach_the_session(monkeypatch, tmp_path) -> None:
    """``record --frequency`` (old) reaches the RTDE source; ``--robot`` the recording."""
    import ursafe.cli.live as live

    seen: dict[str, Any] = {}

    def source(client, host, rate, lcfg, inputs=None):
        seen["rate"] = rate
        return SimpleNamespace(frequency=rate or 500.0)

    def recorder(robot, host):
        seen["robot"] = robot
        raise InputError("stopped by the test")

    monkeypatch.setattr(live, "_source", source)
    monkeypatch.setattr(live, "_recorder_factory", recorder)
    out = str(tmp_path / "r.h5")
    r = _invoke(["record", "127.0.0.1", "-o", out, "--frequency", "125", "--robot", "UR5e"])
    assert r.exit_code == 4 and "stopped by the test" in r.stderr
    assert seen == {"rate": 125.0, "robot": "ur5e"}
    assert "--frequency is deprecated" in r.stderr
    r = _invoke(["record", "127.0.0.1", "-o", out])
    assert seen == {"rate": None, "robot": "ur10e"}  # the config's [live] and [model] robot


def test_fake_robot_reports_the_robot(monkeypatch, tmp_path) -> None:
    """``fake-robot --robot ARM``: the Dashboard's answer of that arm (default: the log's)."""
    import ursafe.cli.live as live
    import ursafe.testing.fake_rtde as fake_rtde

    seen: dict[str, Any] = {}

    def controller(log, **kw):
        seen.update(kw)
        raise InputError("stopped by the test")

    monkeypatch.setattr(live, "read_log", lambda p: SimpleNamespace(robot="ur10e", n_samples=1))
    monkeypatch.setattr(fake_rtde, "FakeController", controller)
    log = tmp_path / "log.h5"
    log.write_bytes(b"")
    r = _invoke(["fake-robot", str(log), "--robot", "ur5e"])
    assert r.exit_code == 4 and seen["robot_model"] == fake_rtde.robot_model_name("ur5e")
    r = _invoke(["fake-robot", str(log)])
    assert r.exit_code == 4 and seen["robot_model"] is None  # the fake answers the log's
    r = _invoke(["fake-robot", str(log), "--robot", "ur5e", "--robot-model", "UR5"])
    assert r.exit_code == 2 and "give one" in r.stderr


def test_monitor_robot_must_be_the_models(monkeypatch) -> None:
    """``monitor --robot ARM`` is the robot expected: another arm than the model's is
    refused (exit 4) before anything connects."""
    import ursafe.cli.monitor as monitor

    mf = SimpleNamespace(robot_type="ur10e", where="m.json")
    monkeypatch.setattr(monitor, "load_model_and_thresholds", lambda *a: (None, None, mf, {}))
    r = _invoke([*REQUIRED["monitor"], "--robot", "ur5e", "--no-robot-check"])
    assert r.exit_code == 4, r.output
    assert "--robot ur5e: the model m.json is of a 'ur10e'" in r.stderr


def _pc_model(path: Path, robot_type: str = "ur10e") -> Path:
    from ursafe.estimation.model_file import IdentifiedModel
    from ursafe.testing.models import PAPER_DRIVE_GAINS, paper_pi

    IdentifiedModel(
        pi=paper_pi(),
        drive_gains=np.asarray(PAPER_DRIVE_GAINS),
        method="pc",
        friction_eps=0.01,
        robot_type=robot_type,
    ).save(path)
    return path


def test_export_urdf_robot_and_config(tmp_path) -> None:
    model = _pc_model(tmp_path / "model.json")
    out = tmp_path / "out.urdf"
    r = _invoke(["export-urdf", str(model), "-o", str(out), "--robot", "ur10e", "--json"])
    assert r.exit_code == 0, r.output
    assert Path(json.loads(r.stdout)["source_urdf"]) == CONFIG_DIR / "ur10e.urdf"
    r = _invoke(["export-urdf", str(model), "-o", str(out), "--robot", "ur5e"])
    assert r.exit_code == 4 and "is of a 'ur10e', not of a 'ur5e'" in r.stderr
    r = _invoke(["export-urdf", str(model), "-o", str(out), "--robot", "ur10e",
                 "--urdf", str(CONFIG_DIR / "ur10e.urdf")])  # fmt: skip
    assert r.exit_code == 2 and "give one" in r.stderr
    cfg = tmp_path / "c.toml"
    cfg.write_text('[model]\nrobot = "ur5e"\n')
    r = _invoke(["export-urdf", str(model), "-o", str(out), "-c", str(cfg)])
    assert r.exit_code == 4 and "[model] robot = 'ur5e'" in r.stderr
    cfg.write_text('[model]\ntip = "tool0"\n')  # names no robot: the model's own URDF
    r = _invoke(["export-urdf", str(model), "-o", str(out), "-c", str(cfg), "--json"])
    assert r.exit_code == 0, r.output
    cfg.write_text("[nonsense]\n")
    r = _invoke(["export-urdf", str(model), "-o", str(out), "-c", str(cfg)])
    assert r.exit_code == 4 and "nonsense" in r.stderr  # checked like every -c file


def test_fleet_robot_is_every_models(tmp_path) -> None:
    """``fleet --robot ARM``: a model of another arm is an error of the manifest (exit 4,
    nothing replayed)."""
    _pc_model(tmp_path / "model.json")
    (tmp_path / "th.json").write_text("{}")
    (tmp_path / "a.h5").write_bytes(b"x")
    manifest = tmp_path / "fleet.toml"
    entry = ['name = "arm01"', 'model = "model.json"', 'thresholds = "th.json"', 'logs = ["a.h5"]']
    manifest.write_text("\n".join(["[[robot]]", *entry, ""]))
    out = tmp_path / "out"
    r = _invoke(["fleet", str(manifest), "-o", str(out), "--serial", "--robot", "ur5e"])
    assert r.exit_code == 4, r.output
    assert "robot 'arm01'" in r.stderr and "not of a 'ur5e' (--robot ur5e)" in r.stderr
    assert not out.exists()


def test_detect_threads_reach_the_replay(monkeypatch, tmp_path) -> None:
    """``detect --workers N`` (old) and ``--threads N`` give the replay N threads."""
    import ursafe.cli.detection_inputs as cli
    import ursafe.detection.engine as engine
    import ursafe.detection.thresholds.file as thresholds_file

    seen: list[int] = []

    def detect_logs(model, gains, logs, th, settings, **kw):
        seen.append(kw["workers"])
        raise InputError("stopped by the test")

    monkeypatch.setattr(thresholds_file, "read_thresholds", lambda p: {"detectors": {}})
    monkeypatch.setattr(cli, "load_model", lambda p, eps: (None, None, None))
    monkeypatch.setattr(cli, "read_log", lambda p: SimpleNamespace(robot="ur10e"))
    monkeypatch.setattr(cli, "same_robot", lambda *a: None)
    monkeypatch.setattr(engine, "detect_logs", detect_logs)
    base = ["detect", "m.json", "a.h5", "b.h5", "--thresholds", str(tmp_path / "th.json")]
    for extra, warned in ((["--workers", "2"], True), (["--threads", "3"], False), ([], False)):
        r = _invoke([*base, *extra])
        assert r.exit_code == 4 and "stopped by the test" in r.stderr, r.output
        assert ("--workers is deprecated" in r.stderr) is warned
    assert seen == [2, 3, 1]

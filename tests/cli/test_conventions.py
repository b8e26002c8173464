"""The command-line conventions of docs/cli-conventions.md, checked on every command.

The commands are found by walking the click group, so a command added later is
checked too. Where a convention truly does not apply to a command, the command is
in one of the small exemption tables below, each with the reason; the tables are
documented in docs/cli-conventions.md.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import click
import numpy as np
import pytest
from click.testing import CliRunner

from ursafe.cli.common import handle_errors
from ursafe.cli.main import main


def leaf_commands(group: click.Group, prefix: tuple[str, ...] = ()):
    for name, cmd in group.commands.items():
        if isinstance(cmd, click.Group):
            yield from leaf_commands(cmd, (*prefix, name))
        else:
            yield " ".join((*prefix, name)), cmd


COMMANDS = dict(leaf_commands(main))
NAMES = sorted(COMMANDS)

#: Commands without ``--json``, and why (none today: every command reports something).
NO_JSON: dict[str, str] = {}
#: Commands without ``-c/--config``, and why (none today: every command reads a setting).
NO_CONFIG: dict[str, str] = {}
#: Commands that read logs but not all three formats (CSV, RTDE CSV, HDF5), and why.
LOG_FORMAT_EXEMPT: dict[str, str] = {
    "import": "converts a CSV log (headerless UR or RTDE) to HDF5; an HDF5 log needs no import",
}
#: Arguments that name a log file (checked for the three formats).
LOG_ARGUMENTS = {"raw", "processed", "logs", "log_path", "csv_path", "unloaded", "loaded", "log"}
#: Log-reading commands checked elsewhere, with the test that checks them.
FORMATS_TESTED_ELSEWHERE = {
    "friction": "tests/estimation/test_friction.py (CSV, raw and processed HDF5 logs)",
    "tune kalman": "tests/observers/test_tuning.py (CSV and HDF5 single-joint runs)",
    "drive-gains": "test_drive_gains_and_estimate_read_every_format (slow)",
    "estimate": "test_drive_gains_and_estimate_read_every_format (slow)",
    "fake-robot": "reads its log with load_any_log, the reader of detect (checked here)",
}


def _options(cmd: click.Command) -> dict[str, click.Option]:
    return {o: p for p in cmd.params if isinstance(p, click.Option) for o in p.opts}


def test_the_walk_finds_every_command() -> None:
    """The walk sees the whole group (a guard against a walk that checks nothing)."""
    assert {"model", "process", "detect", "trajectory show", "tune ndob", "run"} <= set(NAMES)
    assert len(NAMES) >= 20


@pytest.mark.parametrize("name", NAMES)
def test_errors_go_through_handle_errors(name: str) -> None:
    """Exit codes: every command is wrapped by ``handle_errors`` (one line, table code)."""
    wrapper = handle_errors(lambda: None)
    assert COMMANDS[name].callback.__code__ is wrapper.__code__, name


@pytest.mark.parametrize("name", NAMES)
def test_every_option_and_command_has_help(name: str) -> None:
    cmd = COMMANDS[name]
    assert (cmd.help or "").strip(), f"{name}: no docstring"
    missing = [p.opts[0] for p in cmd.params if isinstance(p, click.Option) and not p.help]
    assert not missing, f"{name}: options without help text: {missing}"


@pytest.mark.parametrize("name", NAMES)
def test_json_on_every_command_that_reports(name: str) -> None:
    opts = _options(COMMANDS[name])
    if name in NO_JSON:
        assert "--json" not in opts, f"{name} is exempt from --json but has it"
        return
    assert "--json" in opts, f"{name}: no --json"
    assert opts["--json"].is_flag


@pytest.mark.parametrize("name", NAMES)
def test_config_on_every_command(name: str) -> None:
    opts = _options(COMMANDS[name])
    if name in NO_CONFIG:
        return
    assert "-c" in opts and "--config" in opts, f"{name}: no -c/--config"
    assert opts["-c"] is opts["--config"]


@pytest.mark.parametrize("name", NAMES)
def test_figures_only_by_plot(name: str) -> None:
    """A figure file is asked for with ``--plot FILE.png``, never with another option."""
    for p in COMMANDS[name].params:
        if not isinstance(p, click.Option) or p.hidden or "--plot" in p.opts:
            continue
        text = (p.help or "").lower()
        names = " ".join(p.opts).lower()
        assert not re.search(r"\b(png|figure|plot)\b", names), (name, p.opts)
        if "--output" not in p.opts:
            assert not re.search(r"write .*\b(png|figure|plot)\b", text), (name, p.opts, text)
    plot = _options(COMMANDS[name]).get("--plot")
    if plot is not None:
        assert plot.opts == ["--plot"] and plot.metavar == "FILE.png", (name, plot.opts)


@pytest.mark.parametrize("name", NAMES)
def test_output_is_dash_o(name: str) -> None:
    """The main output is ``-o/--output``; no other spelling of an output option."""
    for p in COMMANDS[name].params:
        if not isinstance(p, click.Option):
            continue
        if "-o" in p.opts or "--output" in p.opts:
            assert set(p.opts) == {"-o", "--output"}, (name, p.opts)
        for o in p.opts:
            assert not re.fullmatch(r"--(out|outdir|output[-_].*|dest|destination)", o), (name, o)


@pytest.mark.parametrize("name", NAMES)
def test_one_way_to_name_the_data_folder(name: str) -> None:
    """The folder of the recorded logs is ``--data`` (environment: ``URSAFE_DATA``)."""
    for p in COMMANDS[name].params:
        if not isinstance(p, click.Option):
            continue
        if any(re.fullmatch(r"--data([-_].*)?", o) for o in p.opts):
            assert p.opts == ["--data"], (name, p.opts)
            assert p.envvar == "URSAFE_DATA", (name, p.envvar)


@pytest.mark.parametrize("name", NAMES)
def test_every_log_reading_command_is_checked_for_the_formats(name: str) -> None:
    """A command with a log argument is either in the format test, or exempt (with reason)."""
    args = {p.name for p in COMMANDS[name].params if isinstance(p, click.Argument)}
    if not args & LOG_ARGUMENTS:
        return
    covered = set(FORMAT_CASES) | set(LOG_FORMAT_EXEMPT) | set(FORMATS_TESTED_ELSEWHERE)
    assert name in covered, f"{name} reads a log: add it to FORMAT_CASES (or an exemption)"


# --------------------------------------------------------------------------- behaviour


def _csv_rows(log, n: int | None = None) -> np.ndarray:
    cols = [log.t[:, None], log.q, log.qd, log.current]
    cols += [log.current_target, log.torque_target]
    return np.hstack(cols)[:n]


def _write_headerless(path: Path, log) -> Path:
    data = _csv_rows(log)
    path.write_text("\n".join(",".join(repr(float(v)) for v in row) for row in data) + "\n")
    return path


def _write_rtde(path: Path, log) -> Path:
    names = ["timestamp"]
    for base in ("actual_q", "actual_qd", "actual_current", "target_current", "target_moment"):
        names += [f"{base}_{j}" for j in range(6)]
    data = _csv_rows(log)
    lines = [" ".join(names)] + [" ".join(repr(float(v)) for v in row) for row in data]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture(scope="module")
def formats(identified, tmp_path_factory):
    """The simulated validation run of the identification, as HDF5, UR CSV and RTDE CSV."""
    from ursafe.experiment.log import read_log, write_log

    d = tmp_path_factory.mktemp("formats")
    full = read_log(identified.outdir / "raw" / "validation.h5")
    log = full.select(slice(0, min(full.n_samples, 3000)))  # 6 s at 500 Hz
    if log.torque_target is None:  # the 31-column layout needs it; zeros are plausible
        log.torque_target = np.zeros_like(log.current)
    write_log(d / "val.h5", log)
    return {
        "model": identified.model_path,
        "h5": d / "val.h5",
        "csv": _write_headerless(d / "val.csv", log),
        "rtde": _write_rtde(d / "val-rtde.csv", log),
        "dir": d,
    }


#: command -> arguments ({log} is the log in each format, {model}, {out}: paths)
FORMAT_CASES: dict[str, list[str]] = {
    "process": ["process", "{log}", "-o", "{out}/p.h5", "--json"],
    "validate": ["validate", "{model}", "{log}", "--json"],
    "thresholds": [
        "thresholds", "{model}", "{log}", "--observer", "ndob", "-o", "{out}/th.json", "--json",
    ],
    "detect": ["detect", "{model}", "{log}", "--thresholds", "{th}", "--json"],
    "payload": ["payload", "{log}", "--model", "{model}", "--json"],
}  # fmt: skip


def _invoke(args: list[str]):
    return CliRunner().invoke(main, args, catch_exceptions=False)


@pytest.mark.parametrize("name", sorted(FORMAT_CASES))
def test_log_commands_read_every_format(formats, tmp_path, name: str) -> None:
    """CSV, RTDE CSV and HDF5 give the same result; stdout is the JSON document alone."""
    th = formats["dir"] / "th-ref.json"
    if not th.exists():
        r = _invoke(["thresholds", str(formats["model"]), str(formats["h5"]), "--observer",
                     "ndob", "-o", str(th)])  # fmt: skip
        assert r.exit_code == 0, r.output
    docs = {}
    for fmt in ("h5", "csv", "rtde"):
        out = tmp_path / fmt
        out.mkdir()
        args = [
            a.format(log=formats[fmt], model=formats["model"], out=out, th=th)
            for a in FORMAT_CASES[name]
        ]
        r = _invoke(args)
        assert r.exit_code in (0, 1), (fmt, r.output)  # 1: detect found a collision
        docs[fmt] = json.loads(r.stdout)  # nothing but the JSON document on stdout
    if name == "process":
        assert docs["csv"]["samples"] == docs["h5"]["samples"] == docs["rtde"]["samples"]
    if name == "validate":
        for fmt in ("csv", "rtde"):
            np.testing.assert_allclose(docs[fmt]["rms"], docs["h5"]["rms"], rtol=1e-9)
    if name == "thresholds":
        for fmt in ("csv", "rtde"):
            a, b = docs[fmt]["detectors"]["ndob"], docs["h5"]["detectors"]["ndob"]
            np.testing.assert_allclose(a["upper"], b["upper"], rtol=1e-9)


def test_a_raw_log_is_processed_and_said_so(formats) -> None:
    """A stage that needs a processed log processes a raw one, with a line on stderr."""
    r = _invoke(["validate", str(formats["model"]), str(formats["h5"]), "--json"])
    assert r.exit_code == 0, r.output
    assert "processed here with the [processing] settings" in r.stderr
    assert "processed here" not in r.stdout


@pytest.mark.slow
def test_drive_gains_and_estimate_read_every_format(identified, tmp_path) -> None:
    """The identification runs as UR CSV logs give the same gains and parameters as HDF5.

    A UR CSV log has no place for the payload's centre of mass, which the HDF5 log
    records; both routes are given it on the command line (as a CSV user would).
    """
    from ursafe.estimation.payload_pair import log_payload_com
    from ursafe.experiment.log import read_log

    raw = identified.outdir / "raw"
    paths = {}
    for name in ("identification", "loaded"):
        log = read_log(raw / f"{name}.h5")
        if log.torque_target is None:
            log.torque_target = np.zeros_like(log.current)
        paths[name] = _write_headerless(tmp_path / f"{name}.csv", log)
    com = log_payload_com(read_log(raw / "loaded.h5"))
    assert com is not None
    res = {}
    for fmt, src in (("h5", {k: raw / f"{k}.h5" for k in paths}), ("csv", paths)):
        g = tmp_path / f"gains-{fmt}.json"
        r = _invoke(["drive-gains", str(src["identification"]), str(src["loaded"]),
                     "--payload-mass", "2.805", "--payload-com", ",".join(map(str, com)),
                     "-o", str(g), "--json"])  # fmt: skip
        assert r.exit_code == 0, r.output
        m = tmp_path / f"model-{fmt}.json"
        r2 = _invoke(["estimate", str(src["identification"]), "--drive-gains", str(g),
                      "-o", str(m), "--json"])  # fmt: skip
        assert r2.exit_code == 0, r2.output
        res[fmt] = (json.loads(r.stdout)["drive_gains"], json.loads(r2.stdout)["cond"])
    np.testing.assert_allclose(res["csv"][0], res["h5"][0], rtol=1e-6)
    np.testing.assert_allclose(res["csv"][1], res["h5"][1], rtol=1e-6)


#: Fast invocations: stdout is one JSON document with --json, progress on stderr.
FAST_JSON = {
    "model": ["model", "--json"],
    "base": ["base", "--json"],
    "trajectory show": ["trajectory", "show", "trajectories/default.json", "--json"],
    "trajectory export": ["trajectory", "export", "trajectories/default.json", "--urscript",
                          "-o", "{out}/t.script", "--json"],
    "tune ndob": ["tune", "ndob", "{model}", "--beta", "30", "--json"],
    "simulate": ["simulate", "trajectories/default.json", "--duration", "0.4", "--noise-free",
                 "-o", "{out}/s.h5", "--json"],
    "import": ["import", "{csv}", "-o", "{out}/i.h5", "--json"],
}  # fmt: skip
#: Commands whose --json output is not run in this file, and why (they have --json,
#: checked above, and print through the shared ``emit_json``).
JSON_NOT_RUN = {
    "regressor": "derives the model symbolically and rewrites generated code",
    "trajectory optimize": "minutes of optimisation",
    "trajectory sweep": "a grid of optimisations",
    "trajectory import": "needs the paper's .mat files",
    "drive-gains": "run by test_drive_gains_and_estimate_read_every_format (slow)",
    "estimate": "run by test_drive_gains_and_estimate_read_every_format (slow)",
    "friction": "needs single-joint runs",
    "tune kalman": "needs single-joint runs",
    "evaluate": "a Monte Carlo campaign",
    "identify": "the whole identification",
    "crossval": (
        "an identification per fold; its --json is run by tests/validation/test_crossval.py (slow)"
    ),
    "run": "the whole road",
    "reproduce": "the paper's figures",
    "reproduce-real": "the paper's figures on the real logs",
    "fleet": "a Dask cluster; its --json is run by tests/fleet/test_fleet.py",
    "export-urdf": (
        "needs an identified, physically consistent model (tests/estimation/test_export_urdf.py)"
    ),
    "monitor": "needs a (fake) controller; its --json lines are run by tests/live/test_monitor.py",
    "record": "needs a (fake) controller; run by tests/live/test_monitor.py",
    "fake-robot": "a server that runs until stopped; run by tests/live/test_monitor.py",
    "simulate-fleet": "simulates a fleet; its --json is run by tests/fleet/test_fleet.py",
}


@pytest.mark.parametrize("name", NAMES)
def test_every_command_json_is_run_or_listed(name: str) -> None:
    """A command's --json output is run here (or the command is listed, with the reason)."""
    covered = set(FAST_JSON) | set(FORMAT_CASES) | set(JSON_NOT_RUN) | set(NO_JSON)
    assert name in covered, f"{name}: add a --json invocation to FAST_JSON (or to JSON_NOT_RUN)"


@pytest.mark.parametrize("name", sorted(FAST_JSON))
def test_json_is_alone_on_stdout(formats, tmp_path, name: str) -> None:
    root = Path(__file__).resolve().parents[2]
    fmt = {"model": formats["model"], "out": tmp_path, "csv": formats["csv"]}
    args = [a.format(**fmt) for a in FAST_JSON[name]]
    args = [str(root / a) if a.startswith("trajectories/") else a for a in args]
    r = _invoke(args)
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)  # the whole of stdout is the document
    assert isinstance(doc, dict) and doc


def test_thresholds_result_on_stdout_progress_on_stderr(formats, tmp_path) -> None:
    r = _invoke(["thresholds", str(formats["model"]), str(formats["h5"]), "--observer", "ndob",
                 "-o", str(tmp_path / "th.json")])  # fmt: skip
    assert r.exit_code == 0, r.output
    assert re.search(r"^ndob \(beta=30\): lower \[.*\] upper \[.*\] N m$", r.stdout, re.M), r.stdout
    assert "replaying" in r.stderr and "replaying" not in r.stdout


def test_trajectory_show_figure_by_plot(tmp_path) -> None:
    root = Path(__file__).resolve().parents[2]
    png = tmp_path / "t.png"
    r = _invoke(["trajectory", "show", str(root / "trajectories/default.json"), "--plot", str(png)])
    assert r.exit_code == 0, r.output
    assert png.stat().st_size > 10_000
    assert f"wrote {png}" in r.stderr  # progress on stderr, the check on stdout
    assert "cond(W_b)" in r.stdout

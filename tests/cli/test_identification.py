"""CLI of the identification steps: process, drive-gains, estimate, validate."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from ursafe.cli.main import main
from ursafe.experiment.log import write_log
from ursafe.experiment.simulate import SimulationSettings, simulate
from ursafe.model import load_robot
from ursafe.trajectory.fourier import Trajectory

Q0 = np.array([0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0])


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("ident")
    robot = load_robot()
    rng = np.random.default_rng(5)
    tr = Trajectory(rng.normal(0, 0.2, (6, 5)), rng.normal(0, 0.2, (6, 5)), Q0, 10.0)
    vr = Trajectory(rng.normal(0, 0.15, (6, 4)), rng.normal(0, 0.15, (6, 4)), Q0, 8.0)
    s = SimulationSettings(seed=1)
    paths = {}
    for name, (traj, pm, seed) in {
        "unloaded": (tr, 0.0, 1),
        "loaded": (tr, 2.805, 2),
        "validation": (vr, 0.0, 3),
    }.items():
        log = simulate(
            traj.evaluate, traj.period, s.replace(seed=seed), payload_mass=pm, robot=robot
        )
        paths[name] = d / f"{name}.h5"
        write_log(paths[name], log)
    return d, paths


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.mark.slow
def test_full_identification_via_cli(logs) -> None:
    d, p = logs
    for name in p:
        r = run("process", p[name], "-o", d / f"{name}-p.h5")
        assert r.exit_code == 0, r.output
    r = run(
        "drive-gains",
        d / "unloaded-p.h5",
        d / "loaded-p.h5",
        "--payload-mass",
        2.805,
        "-o",
        d / "gains.json",
    )
    assert r.exit_code == 0, r.output
    gains = json.loads((d / "gains.json").read_text())
    k_true = np.asarray(SimulationSettings().drive_gains)
    np.testing.assert_allclose(gains["drive_gains"], k_true, rtol=0.08)
    for method in ("ols", "wls", "pc"):
        r = run(
            "estimate",
            d / "unloaded-p.h5",
            "--drive-gains",
            d / "gains.json",
            "--method",
            method,
            "-o",
            d / f"model-{method}.json",
        )
        assert r.exit_code == 0, r.output
    model = json.loads((d / "model-pc.json").read_text())
    assert model["schema"] == "ursafe-model/1" and len(model["pi"]) == 84
    assert len(model["links"]) == 6 and len(model["base"]["std"]) == 58
    r = run(
        "validate",
        d / "model-pc.json",
        d / "validation-p.h5",
        "--json",
        "--plot",
        d / "val.png",
    )
    assert r.exit_code == 0, r.output
    out = json.loads(r.output)
    assert len(out["rms"]) == 6 and len(out["rre"]) == 6
    assert all(v < 15.0 for v in out["rre"])  # % relative error on a new trajectory
    assert (d / "val.png").stat().st_size > 1000


_FIX = ["drive-gains", "{proc}", "{proc}", "--payload-mass", "2.8", "--fix-gain"]


@pytest.mark.parametrize(
    "args, message",
    [
        (["estimate", "{d}/missing.h5", "-o", "{d}/m.json"], "missing.h5"),
        (["estimate", "{proc}", "--drive-gains", "{bad}", "-o", "{d}/m.json"], "drive_gains"),
        (["validate", "{bad}", "{proc}"], "lacks 'pi'"),
        (["process", "{bad}", "-o", "{d}/x.h5"], "bad.json"),
        (["process", "{d}/missing.h5", "-o", "{d}/x.h5"], "missing.h5: log file not found"),
        (_FIX + ["1:10", "-o", "{d}/x.h5"], "--fix-gain: expected J=VALUE"),
        (_FIX + ["9=10", "-o", "{d}/x.h5"], "joint 9 does not exist"),
        (_FIX + ["1=10", "--fix-gain", "1=9", "-o", "{d}/x.h5"], "joint 1 given twice"),
    ],
)
def test_cli_errors_are_one_line(logs, args, message) -> None:
    d, p = logs
    proc = d / "unloaded-p.h5"
    if not proc.exists():
        assert run("process", p["unloaded"], "-o", proc).exit_code == 0
    bad = d / "bad.json"
    bad.write_text('{"x": 1}')
    fmt = {"raw": p["unloaded"], "proc": proc, "bad": bad, "d": d}
    r = run(*[a.format(**fmt) for a in args])
    assert r.exit_code != 0
    assert r.output.strip().startswith("error:"), r.output
    assert len(r.output.strip().splitlines()) == 1, r.output
    assert "Traceback" not in r.output
    assert message in r.output
    assert not (d / "m.json").exists() and not (d / "x.h5").exists()


@pytest.mark.parametrize(
    "text, message",
    [("[identify]\nperiods = 'x'\n", "[identify] periods"), ("[identify\n", "malformed TOML")],
)
def test_identify_bad_config_is_one_line(tmp_path, text, message) -> None:
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    r = run("identify", "-c", cfg, "-o", tmp_path / "out")
    assert r.exit_code != 0
    last = r.output.strip().splitlines()[-1]  # progress lines go before it
    assert last.startswith("error:") and message in last
    assert "Traceback" not in r.output

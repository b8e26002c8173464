"""Shared test fixtures: paths to the real UR10e data (skipped when absent)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

# One BLAS thread for the whole session (and, through the environment, for the CLI and
# worker subprocesses it starts). The suite's matrices are small to medium: on a 2-core
# machine two OpenBLAS threads gain ~10 % when it is idle, and spin against any other
# busy process (the simulated identification of the ``identified`` fixture, measured:
# idle 14 s with two threads, 16 s with one; beside one busy process 270 s with two,
# 60 s with one). Same results; an OPENBLAS_NUM_THREADS set by the caller is kept.
if "OPENBLAS_NUM_THREADS" not in os.environ:
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
    import scipy.linalg  # noqa: F401 - load SciPy's OpenBLAS too, then limit both
    from threadpoolctl import threadpool_limits

    _BLAS_LIMIT = threadpool_limits(limits=1, user_api="blas")

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("URSAFE_SHARED", ROOT.parent / "shared"))
REAL_DATA = SHARED / "data" / "ur10e-real"
REFERENCE = SHARED / "reference" / "ur10e"


@pytest.fixture(scope="session")
def real_data() -> Path:
    """Folder of the real UR10e logs; the test is skipped when it is absent."""
    if not REAL_DATA.is_dir():
        pytest.skip(f"real UR10e logs not found at {REAL_DATA}")
    return REAL_DATA


@pytest.fixture(scope="session")
def reference_dir() -> Path:
    if not REFERENCE.is_dir():
        pytest.skip(f"UR10e reference files not found at {REFERENCE}")
    return REFERENCE


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


Q0 = np.array([0.0, -np.pi / 2, 0.0, -np.pi / 2, 0.0, 0.0])


def random_trajectory(seed: int, period: float = 10.0, harmonics: int = 5, scale: float = 0.2):
    """A random (not optimised) Fourier + quintic trajectory around the paper's q0."""
    from ursafe.trajectory.fourier import Trajectory

    r = np.random.default_rng(seed)
    return Trajectory(
        r.normal(0, scale, (6, harmonics)), r.normal(0, scale, (6, harmonics)), Q0, period
    )


@pytest.fixture(scope="session")
def quick_config():
    """The default config (committed trajectories), with a shorter detection stage."""
    from ursafe.config import load_config

    cfg = load_config()
    cfg["run"].update(
        duration=12.0,
        free_runs=[10, 11],
        collisions=[
            "hard:t=6.0,link=4,force=150,duration=0.03,dir=0,0,-1",
            "soft:t=5.0,link=6,force=60,duration=2.0,dir=0,1,0",
        ],
    )
    return cfg


@pytest.fixture(scope="session")
def _identify_run(quick_config, tmp_path_factory):
    """``(result, progress lines)`` of the session's one simulated identification."""
    from ursafe.workflows.identify import run_identify

    out = tmp_path_factory.mktemp("identify")
    lines: list[str] = []
    return run_identify(quick_config, out, lines.append), lines


@pytest.fixture(scope="session")
def identified(_identify_run):
    """An identified model.json of the simulated UR10e (``ursafe identify``, short runs)."""
    return _identify_run[0]


@pytest.fixture(scope="session")
def identify_progress(_identify_run) -> list[str]:
    """The progress lines ``identified``'s identification printed, in order."""
    return list(_identify_run[1])


#: the live tests' hard collision [s] (tests/live/test_monitor_failsafe.py,
#: tests/live/test_register.py)
LIVE_T_HIT = 3.0


@pytest.fixture(scope="session")
def live_sim(tmp_path_factory):
    """A 3 s collision-free run (its ``momentum`` thresholds, the paper's model) and a 4 s
    run with a hard hit at ``LIVE_T_HIT``: what the live tests stream through the fake."""
    from click.testing import CliRunner

    from ursafe.cli.main import main
    from ursafe.experiment.log import read_log
    from ursafe.testing.models import write_paper_model

    traj = Path(__file__).resolve().parents[1] / "trajectories" / "N12T30.json"

    def cli(args):
        r = CliRunner().invoke(main, args)
        assert r.exit_code == 0, r.output

    d = tmp_path_factory.mktemp("live")
    model = write_paper_model(d / "model.json")
    free, coll, th = d / "free.h5", d / "coll.h5", d / "th.json"
    cli(["simulate", str(traj), "-o", str(free), "--duration", "3", "--seed", "1"])
    cli(
        [
            "simulate", str(traj), "-o", str(coll), "--duration", "4", "--seed", "2",
            "--collision", f"hard:t={LIVE_T_HIT},link=4,force=150,duration=0.03,dir=0,0,-1",
        ]
    )  # fmt: skip
    cli(["thresholds", str(model), str(free), "--observer", "momentum", "-o", str(th)])
    return {"dir": d, "model": model, "coll": coll, "th": th, "log": read_log(coll)}

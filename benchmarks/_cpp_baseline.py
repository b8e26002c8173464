"""The paper authors' C++ observer library, built and run in the benchmark's own run.

The library (MIT, ``reference/ext_observer`` of the shared folder, ``ur`` branch) has
``ur/compare.cpp``, which runs its five observers on a UR log and prints the time per
step of each, model terms included. :func:`build` copies it to a temporary folder
(the shared folder is read-only), installs Eigen with apt-get when the headers are
missing and the process may, and runs ``make compare`` (-O2). :func:`run` runs the
program once and parses its output. Nothing here is a typed-in timing: a row whose
baseline could not be measured says why.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
EIGEN_HEADER = Path("/usr/include/eigen3/Eigen/Dense")

#: compare.cpp's output names -> ursafe's observer names
NAMES = {
    "Momentum observer": "momentum",
    "Disturbance observer": "ndob",
    "Sliding mode observer": "sliding",
    "Kalman filter observer": "kalman",
    "Filtered dynamics observer": "filtered",
}
#: compare.cpp's drive gains (tau = K * current), its column layout and tunings
CPP_K = np.array([10.0, 10.6956, 8.4566, 9.0029, 9.48, 10.1232])
CPP_TUNING = {
    "momentum": {"gain": [90.0, 50.0, 50.0, 90.0, 90.0, 40.0]},
    "ndob": {"beta": 50.0, "xi": 18.0, "sigma2": 21.0},
    "sliding": {
        "S1": [20.0, 30.0, 20.0, 30.0, 20.0, 30.0],
        "T1": [2.0 * np.sqrt(s) for s in (20.0, 30.0, 20.0, 30.0, 20.0, 30.0)],
        "S2": 10.0,
        "T2": 2.0 * np.sqrt(10.0),
    },
    "kalman": {"Q_p": 0.002, "Q_tau": 0.3},
    "filtered": {"cutoff": 8.0},
}


def shared_dir() -> Path:
    """The shared read-only folder: ``$URSAFE_SHARED`` or ``../shared`` next to the project."""
    env = os.environ.get("URSAFE_SHARED")
    return Path(env) if env else ROOT.parent / "shared"


def source_dir() -> Path:
    return shared_dir() / "reference" / "ext_observer"


@dataclass
class Build:
    """A built ``compare`` program, or why there is none (``reason``)."""

    program: Path | None
    log: Path | None
    reason: str = ""
    seconds: float = 0.0


def _eigen(notes: list[str]) -> str:
    """'' when Eigen's headers are there (installing them if possible), else why not."""
    if EIGEN_HEADER.is_file():
        return ""
    apt = shutil.which("apt-get")
    if apt is None:
        return "Eigen headers missing and no apt-get to install libeigen3-dev"
    if hasattr(os, "geteuid") and os.geteuid() != 0:
        return "Eigen headers missing; installing libeigen3-dev needs root"
    r = subprocess.run(
        [apt, "install", "-y", "libeigen3-dev"],
        capture_output=True,
        text=True,
        env={**os.environ, "DEBIAN_FRONTEND": "noninteractive"},
    )
    if r.returncode != 0 or not EIGEN_HEADER.is_file():
        tail = (r.stderr or r.stdout).strip().splitlines()[-1:] or ["no output"]
        return f"apt-get install libeigen3-dev failed ({r.returncode}): {tail[0]}"
    notes.append("installed libeigen3-dev with apt-get")
    return ""


_BUILD: Build | None = None


def build() -> Build:
    """Copy the library to a temporary folder and build ``compare`` (once per process)."""
    global _BUILD
    if _BUILD is not None:
        return _BUILD
    import time

    t0 = time.perf_counter()
    src = source_dir()
    if not (src / "ur" / "compare.cpp").is_file():
        _BUILD = Build(None, None, f"C++ library not found at {src}")
        return _BUILD
    if shutil.which("g++") is None or shutil.which("make") is None:
        _BUILD = Build(None, None, "g++ or make not installed")
        return _BUILD
    notes: list[str] = []
    why = _eigen(notes)
    if why:
        _BUILD = Build(None, None, why)
        return _BUILD
    work = Path(tempfile.mkdtemp(prefix="ursafe-ext-observer-")) / "ext_observer"
    shutil.copytree(src, work)
    ur = work / "ur"
    (ur / "bin").mkdir(exist_ok=True)
    r = subprocess.run(["make", "compare"], cwd=ur, capture_output=True, text=True)
    prog = ur / "compare"
    if r.returncode != 0 or not prog.is_file():
        tail = (r.stderr or r.stdout).strip().splitlines()[-1:] or ["no output"]
        _BUILD = Build(None, None, f"make compare failed ({r.returncode}): {tail[0]}")
        return _BUILD
    _BUILD = Build(prog, ur / "ur-static.csv", "; ".join(notes), time.perf_counter() - t0)
    return _BUILD


_LINE = re.compile(r"^(.*?), total \(s\): ([0-9.eE+-]+), average \(ms\): ([0-9.eE+-]+)")


def run(b: Build) -> dict[str, float]:
    """Run ``compare`` once on its log: observer -> seconds per step (its own timer)."""
    if b.program is None or b.log is None:
        raise RuntimeError(b.reason)
    r = subprocess.run(
        [str(b.program), str(b.log)], capture_output=True, text=True, cwd=b.program.parent
    )
    if r.returncode != 0:
        raise RuntimeError(f"compare exited {r.returncode}: {r.stderr.strip()[:200]}")
    out: dict[str, float] = {}
    for line in r.stdout.splitlines():
        m = _LINE.match(line.strip())
        if m and m.group(1) in NAMES:
            out[NAMES[m.group(1)]] = float(m.group(3)) * 1e-3  # ms per step -> s
    if set(out) != set(NAMES.values()):
        raise RuntimeError(f"unexpected output of compare: {r.stdout.strip()[:300]}")
    return out


def read_cpp_log(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(t, q, qd, current)`` of a log in compare.cpp's CSV layout (t, q, qd, current, ...)."""
    a = np.loadtxt(path, delimiter=",", ndmin=2)
    return a[:, 0], a[:, 1:7], a[:, 7:13], a[:, 13:19]

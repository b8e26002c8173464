"""Whole commands as a user runs them: the README's "How long" table comes from these rows.

Each command runs :data:`RUNS` times as a subprocess of this checkout's ``ursafe`` (wall
clock), with its output in a temporary folder; a row gives the median, the range of
the runs and the machine's load average before the first and after the last. The real
logs' commands need the shared folder's ``data/ur10e-real`` (their rows say so when it
is missing). The first ``make`` on a fresh clone is measured once: ``git clone`` of
this checkout into a temporary folder, then ``make .venv/.installed`` there (a virtual
environment and ``pip install -e '.[test]'``, from PyPI or pip's cache). The fast test
suite, the trajectory optimisation and ``make bench`` itself are rows of their own
modules (tests, trajectory) and of the run's total.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _timing import load_note, median

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT.parent / "shared" / "data" / "ur10e-real"
RUNS = 2
#: (row label, arguments after ``ursafe``, needs the real logs)
COMMANDS: list[tuple[str, list[str], bool]] = [
    ("ursafe run", ["run", "-o", "{out}"], False),
    (
        "ursafe identify -c configs/ur10e-real.toml (real logs)",
        ["identify", "-c", "configs/ur10e-real.toml", "--data", str(DATA), "-o", "{out}"],
        True,
    ),
    ("ursafe reproduce", ["reproduce", "-o", "{out}"], False),
    ("ursafe reproduce-real", ["reproduce-real", "--data", str(DATA), "-o", "{out}"], True),
]


def _ursafe() -> list[str]:
    exe = Path(sys.executable).with_name("ursafe")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "ursafe.cli.main"]


def _timed(argv: list[str], cwd: Path, env: dict[str, str] | None = None) -> float:
    t0 = time.perf_counter()
    proc = subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        tail = " ".join((proc.stderr or proc.stdout).strip().splitlines()[-2:])
        raise RuntimeError(f"{' '.join(argv[:2])} exited {proc.returncode}: {tail}")
    return wall


def _command_rows() -> list[dict]:
    rows = []
    for label, args, real in COMMANDS:
        name = f"command: {label}, wall time"
        if real and not DATA.is_dir():
            rows.append({"name": name, "value": float("nan"), "unit": "s",
                         "note": f"not measured: {DATA} not found"})  # fmt: skip
            continue
        before = load_note()
        walls = []
        try:
            with tempfile.TemporaryDirectory() as tmp:
                for k in range(RUNS):
                    out = str(Path(tmp) / f"out{k}")
                    walls.append(_timed([*_ursafe(), *(a.format(out=out) for a in args)], ROOT))
        except (RuntimeError, OSError) as exc:
            rows.append({"name": name, "value": float("nan"), "unit": "s",
                         "note": f"not measured: {exc}"})  # fmt: skip
            continue
        rows.append(
            {
                "name": name,
                "value": median(walls),
                "unit": "s",
                "note": f"{RUNS} runs: {min(walls):.0f}-{max(walls):.0f} s; load before: "
                f"{before}; after: {load_note()}",
            }
        )
    return rows


def _install_row() -> dict:
    name = "command: the first make on a fresh clone (venv and install), wall time"
    git = shutil.which("git")
    if git is None or not (ROOT / ".git").exists():
        return {"name": name, "value": float("nan"), "unit": "s",
                "note": "not measured: no git checkout to clone"}  # fmt: skip
    before = load_note()
    with tempfile.TemporaryDirectory() as tmp:
        clone = Path(tmp) / "ursafe"
        env = dict(os.environ)
        env.pop("VIRTUAL_ENV", None)
        try:
            subprocess.run([git, "clone", "-q", str(ROOT), str(clone)], check=True)
            wall = _timed(["make", ".venv/.installed"], clone, env)
        except (RuntimeError, OSError, subprocess.CalledProcessError) as exc:
            return {"name": name, "value": float("nan"), "unit": "s",
                    "note": f"not measured: {exc}"}  # fmt: skip
    return {
        "name": name,
        "value": wall,
        "unit": "s",
        "note": f"git clone of this checkout, then make .venv/.installed (pip from PyPI or "
        f"its cache); load before: {before}; after: {load_note()}",
    }


def run() -> list[dict]:
    return [_install_row(), *_command_rows()]


if __name__ == "__main__":  # pragma: no cover
    for r in run():
        print(r)

"""The default real-data `ursafe identify` (configs/ur10e-real.toml): wall time and peak memory.

Targets: under 10 minutes and 2 GB on this 2-core machine, also with several
identification runs stacked (the four runs of ``identification/``). Each variant runs in
a fresh subprocess so that its peak resident memory (``ru_maxrss`` of the child) is its
own. Baseline of the several-runs row: the default one-run identify of the same run.
Skipped (a row saying so) when the real logs are not found (``URSAFE_DATA`` or
``../shared/data/ur10e-real``).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ursafe.config import PROJECT_DIR

RUNS = [
    "identification/ur-20_02_10-30sec_12harm.csv",
    "identification/ur-20_02_05-20sec_12harm.csv",
    "identification/ur-20_02_06-20sec_5harm.csv",
    "identification/ur-20_02_10-20sec_7harm.csv",
]


def _identify(data: Path, runs: list[str] | None = None) -> tuple[float, float]:
    """(wall s, peak RSS MB) of one `ursafe identify -c configs/ur10e-real.toml` child,
    with ``runs`` as the identification runs instead of the config's one."""
    with tempfile.TemporaryDirectory() as d:
        cfg = Path(d) / "cfg.toml"
        text = (PROJECT_DIR / "configs" / "ur10e-real.toml").read_text(encoding="utf-8")
        if runs:
            one = f'identification = "{RUNS[0]}"'
            if one not in text:
                raise RuntimeError(f"configs/ur10e-real.toml has no line {one!r}")
            text = text.replace(one, "identification = [" + ", ".join(f'"{r}"' for r in runs) + "]")
        cfg.write_text(text, encoding="utf-8")
        env = {**os.environ, "URSAFE_DATA": str(data), "PYTHONPATH": str(PROJECT_DIR)}
        t0 = time.perf_counter()
        proc = subprocess.Popen(
            # the output folder apart from the config: identify replaces it as a whole
            [
                sys.executable,
                "-m",
                "ursafe.cli.main",
                "identify",
                "-c",
                str(cfg),
                "-o",
                str(Path(d) / "out"),
            ],  # fmt: skip
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        # wait4: this child's own resource usage (RUSAGE_CHILDREN would be the largest
        # child of the whole benchmark run so far, e.g. an earlier module's workers)
        _, status, usage = os.wait4(proc.pid, 0)
        wall = time.perf_counter() - t0
        proc.returncode = os.waitstatus_to_exitcode(status)
        if proc.returncode != 0:
            raise subprocess.CalledProcessError(proc.returncode, proc.args)
    return wall, usage.ru_maxrss / 1024.0  # kB on Linux


def run() -> list[dict]:
    data = Path(
        os.environ.get("URSAFE_DATA", PROJECT_DIR.parent / "shared" / "data" / "ur10e-real")
    )
    if not (data / RUNS[0]).is_file():
        return [
            {
                "name": "real-data `ursafe identify`",
                "value": float("nan"),
                "unit": "s",
                "note": f"skipped: no logs in {data}",
            }
        ]
    t1, m1 = _identify(data)
    t4, m4 = _identify(data, RUNS)
    return [
        {
            "name": "default real-data `ursafe identify` (1 identification run, all steps)",
            "value": t1,
            "unit": "s",
            "note": f"peak memory {m1:.0f} MB; targets < 600 s, < 2048 MB",
        },
        {
            "name": f"real-data `ursafe identify`, {len(RUNS)} identification runs stacked",
            "value": t4,
            "unit": "s",
            "baseline": t1,
            "baseline_unit": "s (1 run)",
            "ratio": t1 / t4,
            "note": f"peak memory {m4:.0f} MB; targets < 600 s, < 2048 MB",
        },
    ]

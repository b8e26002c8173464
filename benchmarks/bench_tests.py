"""The fast test suite (``make test``: ``pytest``, the tests not marked slow), timed as
a whole in a subprocess on this machine. Target: at most 3 minutes. The row says how
many tests ran and where the time goes (the slowest tests and fixture set-ups, from
pytest's ``--durations``); the slow tests (``make test-slow``) are not part of it."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

from _timing import load_note

ROOT = Path(__file__).resolve().parent.parent
TARGET_S = 180.0
_DUR = re.compile(r"^\s*([\d.]+)s (setup|call|teardown)\s+(\S+)", re.M)
_SUMMARY = re.compile(r"(\d+) passed")


def run() -> list[dict]:
    load_before = load_note()
    env = dict(os.environ)
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--durations=8"],
        cwd=ROOT, env=env, capture_output=True, text=True, check=False,
    )  # fmt: skip
    wall = time.perf_counter() - t0
    out = proc.stdout
    if proc.returncode != 0:
        tail = " ".join(out.strip().splitlines()[-3:])
        raise RuntimeError(f"the fast suite failed (exit {proc.returncode}): {tail}")
    m = _SUMMARY.search(out.strip().splitlines()[-1] if out.strip() else "")
    n_passed = int(m.group(1)) if m else 0
    slow = [(float(s), kind, name.split("::")[-1]) for s, kind, name in _DUR.findall(out)]
    top = sum(s for s, _, _ in slow)
    listed = ", ".join(f"{name} {kind} {s:.0f} s" for s, kind, name in slow[:5])
    why = (
        f"{wall / TARGET_S:.2f}x the target: {n_passed} tests; the {len(slow)} slowest steps "
        f"take {top:.0f} s together ({listed}), the shared simulated identification and "
        "the real-data identification among them (each paid once, by the first test that "
        f"needs it); the other {n_passed - len(slow)} tests take {wall - top:.0f} s"
    )
    return [
        {
            "name": "fast test suite (make test), wall time",
            "value": wall,
            "unit": "s",
            "baseline": TARGET_S,
            "baseline_unit": "s (target)",
            "ratio": TARGET_S / wall,
            "note": f"{n_passed} passed; load before: {load_before}, after: {load_note()}",
            "target": {
                "goal": f"<= {TARGET_S:g} s",
                "met": wall <= TARGET_S,
                "why": why,
                "measured": f"{wall:.0f} s",
            },  # fmt: skip
        }
    ]


if __name__ == "__main__":  # pragma: no cover
    for r in run():
        print(r)

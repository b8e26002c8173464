"""docs/performance.md's Targets section (benchmarks/run_all.py): every row with a target
is listed, a missed one with its reason and a met one without."""

from __future__ import annotations

import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parents[2] / "benchmarks"


def test_targets_section_lists_met_and_missed_rows() -> None:
    sys.path.insert(0, str(BENCH))
    try:
        import run_all
    finally:
        sys.path.remove(str(BENCH))
    rows = [
        {"name": "replay", "value": 2.0, "unit": "ms", "ratio": 0.5,
         "target": {"goal": "ratio >= 1", "met": False, "why": "terms | recursion"}},
        {"name": "suite", "value": 170.0, "unit": "s", "ratio": 1.06,
         "target": {"goal": "<= 180 s", "met": True, "why": "not shown", "measured": "170 s"}},
        {"name": "no target", "value": 1.0, "unit": "s"},
    ]  # fmt: skip
    res = [{"module": "bench_demo", "rows": rows, "error": None, "doc": "", "seconds": 1.0}]
    lines = run_all.targets_section(res)
    text = "\n".join(lines)
    assert "1 of 2 targets met" in text
    assert "| demo | replay | ratio >= 1 | 0.50x | **missed** | terms \\| recursion |" in lines
    assert "| demo | suite | <= 180 s | 170 s | met |  |" in lines
    assert "no target" not in text and "not shown" not in text
    assert run_all.targets_section([{**res[0], "rows": rows[2:]}]) == []
    # the section sits after the machine table in the document
    doc = run_all.markdown(res, {"cores": "2"})
    assert doc.index("## Machine") < doc.index("## Targets") < doc.index("## demo")

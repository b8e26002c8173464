"""The README's "How long" table is the last ``make bench``'s (docs/tools/readme_times.py)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _tool():
    spec = importlib.util.spec_from_file_location(
        "readme_times", ROOT / "docs" / "tools" / "readme_times.py"
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_readme_table_is_the_committed_benchs():
    tool = _tool()
    readme = (ROOT / "README.md").read_text()
    perf = (ROOT / "docs" / "performance.md").read_text()
    assert tool.render(readme, perf) == readme, "run `python docs/tools/readme_times.py`"


def test_ranges_loads_and_what_was_not_measured():
    tool = _tool()
    perf = "\n".join(
        [
            "| date | 2026-01-02 03:04 UTC |",
            "| command: ursafe run, wall time | 51.2 s |  |  | 2 runs: 48-55 s; load before: "
            "load average 0.40 / 0.50 / 0.60 on 2 cores; after: load average 1.10 / 0.70 / "
            "0.60 on 2 cores |",
            "| command: ursafe reproduce, wall time | nan s |  |  | not measured: no data |",
            "| fast test suite (make test), wall time | 301.0 s | 180 s (target) | 0.60x | "
            "1000 passed; load before: load average 0.20 / 0.30 / 0.40 on 2 cores |",
            "(3 rows, 100.0 s)",
            "(1 rows, 1300.0 s)",
            "## trajectory",
            "**FAILED** after 60.0 s: `RuntimeError: x`",
        ]
    )
    rows = dict(
        (line.split(" | ")[0].strip("| "), line.split(" | ")[1].rstrip(" |"))
        for line in tool.table(perf).splitlines()[2:]
    )
    assert (
        rows["`ursafe run` (what `make run` runs, after the install)"]
        == "48 s–55 s (load 0.40 → 1.10)"
    )
    assert (
        rows["`ursafe reproduce` (`make reproduce`)"].startswith("not measured")
        and "no data" in rows["`ursafe reproduce` (`make reproduce`)"]
    )
    assert rows["`make test` (the fast suite, after the install)"] == "5 min 01 s (load 0.20)"
    assert rows["`make bench`"] == "24 min (the sum of its sections, 2026-01-02 03:04 UTC)"
    traj = next(v for k, v in rows.items() if k.startswith("`ursafe trajectory optimize"))
    assert traj == "its bench module failed in the last `make bench` (after 60 s)"
    assert (
        "no such row" in rows["`ursafe reproduce-real --data DIR` (`make reproduce-real DATA=DIR`)"]
    )

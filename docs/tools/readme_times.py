"""The README's "How long" table, generated from the last ``make bench`` (docs/performance.md).

``python docs/tools/readme_times.py`` rewrites the table between the README's
``<!--t:how-long-->`` and ``<!--/t-->`` comments (a generated table, which
``docs/tools/docnumbers.py`` checks too) from the rows of
``docs/performance.md`` that time whole commands (the bench modules ``commands``,
``tests`` and ``trajectory``) and from the durations of its sections (``make bench``
itself); ``--check`` only reports whether the README is current (exit 1 when not).
``benchmarks/run_all.py`` runs it after a full run, and a test runs the check, so no
time in the README is typed in. Each time is the measurement's range when the row
has several runs, with the machine's load average (1 min) before and after it.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
#: the markers of a generated table (docs/tools/docnumbers.py's ``<!--t:NAME-->``)
BEGIN, END = "<!--t:how-long-->", "<!--/t-->"
#: (README label, row name in docs/performance.md); the section of a row is its bench
#: module (see :data:`SECTION_OF`)
ROWS = [
    (
        "the first `make` on a fresh clone: create `.venv`, install ursafe with its test extra",
        "command: the first make on a fresh clone (venv and install), wall time",
    ),
    ("`ursafe run` (what `make run` runs, after the install)", "command: ursafe run, wall time"),
    ("`make test` (the fast suite, after the install)", "fast test suite (make test), wall time"),
    (
        "`ursafe identify -c configs/ur10e-real.toml --data DIR` (real logs)",
        "command: ursafe identify -c configs/ur10e-real.toml (real logs), wall time",
    ),
    ("`ursafe reproduce` (`make reproduce`)", "command: ursafe reproduce, wall time"),
    (
        "`ursafe reproduce-real --data DIR` (`make reproduce-real DATA=DIR`)",
        "command: ursafe reproduce-real, wall time",
    ),
    (
        "`ursafe trajectory optimize -N 12 -T 30 --seed 0` (the paper's trajectory, 8 starts "
        "on 2 cores)",
        "trajectory: optimize N=12 T=30 (8 seeded starts, seed 0, 2 workers)",
    ),
]
#: the bench module (section of docs/performance.md) of a row, by the row name's start
SECTION_OF = {"command: ": "commands", "fast test suite": "tests", "trajectory: ": "trajectory"}
_ROW = re.compile(r"^\| (?P<name>[^|]+?) \| (?P<value>[^|]*?) \|(?:[^|]*\|){2} (?P<note>.*) \|$")
_SECTION = re.compile(r"^\((\d+) rows, ([\d.]+) s\)$", re.M)
_FAILED = re.compile(r"^\*\*FAILED\*\* after ([\d.]+) s", re.M)
_HEADING = re.compile(r"^## (\S+)$", re.M)
_LOAD = re.compile(r"load average ([\d.]+) /")
_RANGE = re.compile(r"(\d+) runs: (\d+)-(\d+) s")


def _duration(seconds: float) -> str:
    s = int(round(seconds))
    if s < 90:
        return f"{s} s"
    m, r = divmod(s, 60)
    return f"{m} min {r:02d} s" if m < 20 else f"{int(round(seconds / 60))} min"


def _rows(perf: str) -> dict[str, tuple[str, str]]:
    """Row name -> (value cell, note cell) of every table row of docs/performance.md."""
    out = {}
    for line in perf.splitlines():
        m = _ROW.match(line)
        if m:
            out[m["name"].strip()] = (m["value"].strip(), m["note"].strip())
    return out


def _time_cell(value: str, note: str) -> str:
    num = value.split()[0] if value else "nan"
    try:
        seconds = float(num)
    except ValueError:
        seconds = float("nan")
    if seconds != seconds:  # NaN: not measured
        why = note.split("not measured: ", 1)[-1] if "not measured" in note else "not measured"
        return f"not measured in the last `make bench` ({why})"
    r = _RANGE.search(note)
    text = (
        f"{_duration(float(r[2]))}–{_duration(float(r[3]))}" if r and r[2] != r[3] else None
    ) or _duration(seconds)
    loads = _LOAD.findall(note)
    if loads:
        text += f" (load {loads[0]}" + (f" → {loads[-1]}" if len(loads) > 1 else "") + ")"
    return text


def _failed_sections(perf: str) -> dict[str, float]:
    """Sections of docs/performance.md whose module failed, and after how long."""
    out = {}
    heads = list(_HEADING.finditer(perf))
    for k, h in enumerate(heads):
        body = perf[h.end() : heads[k + 1].start() if k + 1 < len(heads) else len(perf)]
        m = _FAILED.search(body)
        if m:
            out[h[1]] = float(m[1])
    return out


def table(perf: str) -> str:
    """The README's table (between the markers) from the text of docs/performance.md."""
    rows = _rows(perf)
    failed = _failed_sections(perf)
    lines = ["| command | wall time in the last `make bench` |", "|---|---|"]
    for label, name in ROWS:
        section = next((v for k, v in SECTION_OF.items() if name.startswith(k)), "")
        if name not in rows and section in failed:
            after = _duration(failed[section])
            cell = f"its bench module failed in the last `make bench` (after {after})"
        else:
            cell = _time_cell(*rows.get(name, ("", "not measured: no such row")))
        lines.append(f"| {label} | {cell} |")
    total = sum(float(s) for _, s in _SECTION.findall(perf)) + sum(failed.values())
    date = re.search(r"^\| date \| (.+?) \|$", perf, re.M)
    lines.append(
        f"| `make bench` | {_duration(total)} (the sum of its sections"
        + (f", {date[1]}" if date else "")
        + ") |"
    )
    return "\n".join(lines)


def render(readme: str, perf: str) -> str:
    """``readme`` with its table replaced."""
    i = readme.find(BEGIN)
    j = readme.find(END, i)
    if i < 0 or j < i:
        raise SystemExit(f"README.md: no {BEGIN} ... {END} section")
    return readme[: i + len(BEGIN)] + "\n" + table(perf) + "\n" + readme[j:]


def main(argv: list[str]) -> int:
    readme_path, perf_path = ROOT / "README.md", ROOT / "docs" / "performance.md"
    readme, perf = readme_path.read_text(), perf_path.read_text()
    new = render(readme, perf)
    if "--check" in argv:
        if new != readme:
            print("README.md: the 'How long' table is not the last make bench's "
                  "(run `python docs/tools/readme_times.py`)")  # fmt: skip
            return 1
        return 0
    if new != readme:
        readme_path.write_text(new)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

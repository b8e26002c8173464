"""Run every ``benchmarks/bench_*.py`` module and write ``docs/performance.md``.

Each module exposes ``run() -> list[dict]``; a row has the keys ``name``,
``value``, ``unit`` and optionally ``baseline``, ``baseline_unit``, ``ratio``,
``note`` and ``target`` (``{"goal": str, "met": bool, "why": str}``, optionally
``"measured"``, the figure to show instead of the ratio: a row measured
against a target; the document's "Targets" section lists them all, with the reason
given for every missed one). Modules run in pipeline order (model, trajectory, simulate,
observers, identification, then any others alphabetically). A module that fails
to import, raises, or returns malformed rows is reported in its section of the
document (and on stderr) and the others still run.

A full run into ``docs/performance.md`` then updates the README's "How long" table from it
(``docs/tools/readme_times.py``).

Usage::

    python benchmarks/run_all.py [--output docs/performance.md] [--only model,observers]
"""

from __future__ import annotations

import argparse
import datetime as _dt
import importlib
import os
import platform
import subprocess
import sys
import time
import traceback
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
ORDER = ["model", "trajectory", "simulate", "observers", "identification"]
REQUIRED = ("name", "value", "unit")


def discover(only: list[str] | None = None) -> list[str]:
    """Module names ``bench_*`` found next to this file, in pipeline order."""
    names = sorted(p.stem for p in HERE.glob("bench_*.py"))
    short = [n.removeprefix("bench_") for n in names]

    def key(s: str) -> tuple[int, str]:
        return (ORDER.index(s) if s in ORDER else len(ORDER), s)

    short.sort(key=key)
    if only:
        unknown = sorted(set(only) - set(short))
        if unknown:
            raise SystemExit(f"error: no benchmark module bench_{unknown[0]}.py in {HERE}")
        short = [s for s in short if s in only]
    return [f"bench_{s}" for s in short]


def machine_info() -> dict[str, str]:
    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        usable = os.cpu_count() or 0
    info = {
        "CPU": cpu,
        "cores": f"{usable} usable ({os.cpu_count()} logical)",
        "Python": platform.python_version(),
        "OS": f"{platform.system()} {platform.release()}",
        "date": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
    }
    try:
        info["load average (1, 5, 15 min) at the start"] = " / ".join(
            f"{x:.2f}" for x in os.getloadavg()
        )
    except OSError:  # pragma: no cover - not available
        pass
    for mod in ("numpy", "scipy", "pinocchio"):
        try:
            info[mod] = importlib.import_module(mod).__version__
        except Exception:  # noqa: BLE001 - optional, report what is there
            info[mod] = "not installed"
    return info


def validate(rows: object) -> list[dict]:
    if not isinstance(rows, list):
        raise TypeError(f"run() returned {type(rows).__name__}, expected a list of dicts")
    for k, row in enumerate(rows):
        if not isinstance(row, dict):
            raise TypeError(f"row {k} is {type(row).__name__}, expected a dict")
        missing = [key for key in REQUIRED if key not in row]
        if missing:
            raise TypeError(f"row {k} ({row.get('name', '?')}) lacks {', '.join(missing)}")
        float(row["value"])
    return rows


def run_module(name: str) -> dict:
    """Import and run one module; never raises (except KeyboardInterrupt)."""
    t0 = time.perf_counter()
    result: dict = {"module": name, "rows": [], "error": None, "doc": ""}
    try:
        mod = importlib.import_module(name)
        result["doc"] = (mod.__doc__ or "").strip()
        result["rows"] = validate(mod.run())
    except KeyboardInterrupt:
        raise
    except BaseException as exc:  # noqa: BLE001 - one module's failure is not fatal
        tb = traceback.extract_tb(exc.__traceback__)
        where = f" ({Path(tb[-1].filename).name}:{tb[-1].lineno})" if tb else ""
        result["error"] = f"{type(exc).__name__}: {exc}{where}".replace("\n", " ")
        result["traceback"] = traceback.format_exc()
    result["seconds"] = time.perf_counter() - t0
    return result


def fmt(x: object) -> str:
    if x is None or x == "":
        return ""
    if isinstance(x, float | int) and not isinstance(x, bool):
        return f"{x:.4g}"
    return str(x)


def fmt_ratio(x: object) -> str:
    return f"{x:.2f}x" if isinstance(x, float | int) and not isinstance(x, bool) else fmt(x)


def row_cells(row: dict) -> list[str]:
    base = row.get("baseline")
    base_txt = f"{fmt(base)} {row.get('baseline_unit', row['unit'])}" if base is not None else ""
    return [
        str(row["name"]),
        f"{fmt(row['value'])} {row['unit']}",
        base_txt,
        fmt_ratio(row.get("ratio")),
        str(row.get("note", "")).replace("|", "\\|").replace("\n", " "),
    ]


def print_table(results: list[dict]) -> None:
    for res in results:
        print(f"\n== {res['module']} ({res['seconds']:.1f} s)")
        if res["error"]:
            print(f"   FAILED: {res['error']}")
            continue
        for row in res["rows"]:
            name, value, base, ratio, _ = row_cells(row)
            print(f"   {name:52.52s} {value:>18s} {base:>18s} {ratio:>8s}")


def targets_section(results: list[dict]) -> list[str]:
    """The rows with a target: met or missed, by how much, and why a miss happens."""
    rows = [(res, r) for res in results for r in res["rows"] if isinstance(r.get("target"), dict)]
    if not rows:
        return []
    n_met = sum(bool(r["target"]["met"]) for _, r in rows)
    out = [
        "",
        "## Targets",
        "",
        f"{n_met} of {len(rows)} targets met in this run (each row's own section has its"
        " baseline and notes). A missed target says by how much (the measured ratio against"
        " the goal) and why, from what this run measured.",
        "",
        "| section | benchmark | goal | measured | met | why (when missed) |",
        "|---|---|---|---:|---|---|",
    ]
    for res, r in rows:
        tg = r["target"]
        if "measured" in tg:
            measured = str(tg["measured"])
        elif r.get("ratio") is not None:
            measured = fmt_ratio(r["ratio"])
        else:
            measured = f"{fmt(r['value'])} {r['unit']}"
        why = "" if tg["met"] else str(tg.get("why", "")).replace("|", "\\|")
        out.append(
            f"| {res['module'].removeprefix('bench_')} | {r['name']} | {tg['goal']} | "
            f"{measured} | {'met' if tg['met'] else '**missed**'} | {why} |"
        )
    return out


def markdown(results: list[dict], info: dict[str, str]) -> str:
    lines = [
        "# Performance",
        "",
        "Generated by `make bench` (`python benchmarks/run_all.py --output docs/performance.md`);"
        " do not edit by hand. Every baseline is measured in the same run as the value it"
        " is compared with (the paper authors' C++ library is built from the shared folder,"
        " Pinocchio is called in a loop), in interleaved repetitions, and the table shows"
        " medians; the machine may be shared (its load is noted below and in the rows), so"
        " treat differences of a few tens of percent as noise. Each module defines its"
        " `ratio` (see its section).",
        "",
        "## Machine",
        "",
        "| | |",
        "|---|---|",
    ]
    lines += [f"| {k} | {v} |" for k, v in info.items()]
    lines += targets_section(results)
    for res in results:
        title = res["module"].removeprefix("bench_")
        lines += ["", f"## {title}", ""]
        for para in res["doc"].split("\n\n") if res["doc"] else []:
            lines += [" ".join(para.split()), ""]
        if res["error"]:
            lines += [
                f"**FAILED** after {res['seconds']:.1f} s: `{res['error']}`",
                "",
                "The other modules ran; see `python benchmarks/run_all.py --only "
                f"{title}` for the traceback.",
            ]
            continue
        lines += [
            "| benchmark | ours | baseline | ratio | note |",
            "|---|---:|---:|---:|---|",
        ]
        lines += ["| " + " | ".join(row_cells(r)) + " |" for r in res["rows"]]
        lines += ["", f"({len(res['rows'])} rows, {res['seconds']:.1f} s)"]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--output", "-o", type=Path, default=ROOT / "docs" / "performance.md")
    ap.add_argument("--only", default="", help="comma-separated module names (e.g. model)")
    args = ap.parse_args(argv)
    for p in (str(ROOT), str(HERE)):
        if p not in sys.path:
            sys.path.insert(0, p)
    only = [s.strip().removeprefix("bench_") for s in args.only.split(",") if s.strip()]
    names = discover(only or None)
    if not names:
        print(f"error: no bench_*.py modules in {HERE}", file=sys.stderr)
        return 1
    info = machine_info()
    results = []
    for name in names:
        print(f"running {name} ...", file=sys.stderr, flush=True)
        res = run_module(name)
        if res["error"]:
            print(res.get("traceback", ""), file=sys.stderr)
            print(f"{name} FAILED: {res['error']}", file=sys.stderr)
        results.append(res)
    try:
        info["load average (1, 5, 15 min) at the end"] = " / ".join(
            f"{x:.2f}" for x in os.getloadavg()
        )
    except OSError:  # pragma: no cover - not available
        pass
    print_table(results)
    from ursafe.io import write_text  # atomic: temp file + rename

    write_text(args.output, markdown(results, info))
    n_failed = sum(1 for r in results if r["error"])
    print(f"\nwrote {args.output} ({len(results)} modules, {n_failed} failed)")
    if not only and args.output.resolve() == (ROOT / "docs" / "performance.md").resolve():
        # a full run of the committed document: the README's times follow it
        tool = ROOT / "docs" / "tools" / "readme_times.py"
        done = subprocess.run([sys.executable, str(tool)], check=False)
        print("README.md: 'How long' table " + ("updated" if done.returncode == 0 else "FAILED"))
    return 0


if __name__ == "__main__":
    sys.exit(main())

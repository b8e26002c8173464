"""The fleet manifest: per robot its model, thresholds and logs (``ursafe-fleet/1``).

TOML::

    schema = "ursafe-fleet/1"          # optional
    [[robot]]
    name = "arm01"
    model = "arm01/model.json"          # ursafe-model/1 (ursafe estimate / identify)
    thresholds = "arm01/thresholds.json"  # ursafe-thresholds/1 (ursafe thresholds)
    logs = ["arm01/logs/*.h5",          # files or globs (HDF5, UR CSV, RTDE CSV) ...
            { path = "arm01/day2.csv", start = "2026-01-06T06:00:00Z" }]  # ... with a start

CSV (one row per log or glob; a header ``robot,model,thresholds,log[,start]``)::

    robot,model,thresholds,log,start
    arm01,arm01/model.json,arm01/thresholds.json,arm01/logs/*.h5,
    arm01,arm01/model.json,arm01/thresholds.json,arm01/day2.csv,2026-01-06T06:00:00Z

Relative paths are relative to the manifest's folder. ``start`` (ISO 8601, UTC when
no offset is given) is the wall-clock time of the log's first sample; without it the
log's own ``start_time`` attribute is used if it has one (``ursafe simulate-fleet``
writes it), else the events are placed on the robot's operating hours (the logs of
a robot one after the other, in manifest order). Globs are sorted; a glob that
matches nothing, a robot without logs, two robots of one name or one log listed
twice are errors of the manifest (exit 4, nothing is replayed, the message names both
entries). A log is listed twice when two entries are the same path, the same file
under two paths (a hard link, a symbolic link: one device and inode) or two files of
the same content (a copy: same size and SHA-256), which would be counted twice in
the fleet's events and hours (:func:`duplicate_logs`). A listed file that
is missing is not: it is replayed like any other and fails on its own, recorded in
the failure list.
"""

from __future__ import annotations

import csv
import glob
import io
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ursafe.errors import InputError

__all__ = [
    "MANIFEST_SCHEMA",
    "FleetLog",
    "Manifest",
    "RobotEntry",
    "duplicate_logs",
    "read_manifest",
]

MANIFEST_SCHEMA = "ursafe-fleet/1"
_CSV_COLUMNS = ("robot", "model", "thresholds", "log")


@dataclass(frozen=True)
class FleetLog:
    """One log of the fleet: ``path`` (absolute), ``start`` (ISO 8601 or None)."""

    path: str
    start: str | None = None


@dataclass
class RobotEntry:
    """One robot: its ``name``, ``model`` and ``thresholds`` files and its ``logs``."""

    name: str
    model: str
    thresholds: str
    logs: list[FleetLog] = field(default_factory=list)


@dataclass
class Manifest:
    """A parsed manifest (:func:`read_manifest`)."""

    path: Path
    robots: list[RobotEntry]

    @property
    def n_logs(self) -> int:
        return sum(len(r.logs) for r in self.robots)

    def named_inputs(self) -> list[tuple[str, Path]]:
        """Every input file with where the manifest names it (for
        :func:`ursafe.outputs.check_outputs`)."""
        out: list[tuple[str, Path]] = [("the manifest", self.path)]
        for r in self.robots:
            out.append((f"{self.path}: robot {r.name!r} model", Path(r.model)))
            out.append((f"{self.path}: robot {r.name!r} thresholds", Path(r.thresholds)))
            out += [(f"{self.path}: robot {r.name!r} log", Path(lg.path)) for lg in r.logs]
        return out

    def inputs(self) -> set[Path]:
        """Every input file (to refuse an output that would overwrite one)."""
        out = {self.path.resolve()}
        for r in self.robots:
            out |= {Path(r.model).resolve(), Path(r.thresholds).resolve()}
            out |= {Path(lg.path).resolve() for lg in r.logs}
        return out


def _resolve(base: Path, value: str) -> str:
    p = Path(os.path.expanduser(value))
    return str(p if p.is_absolute() else base / p)


def _check_start(where: str, start: Any) -> str | None:
    if start is None or start == "":
        return None
    from ursafe.workflows.fleet_sim import start_time

    try:
        return start_time(str(start)).isoformat()
    except InputError:
        raise InputError(f"{where}: start {start!r} is not an ISO 8601 time") from None


def _expand(where: str, base: Path, pattern: str, start: str | None) -> list[FleetLog]:
    full = _resolve(base, pattern)
    if glob.has_magic(full):
        found = sorted(p for p in glob.glob(full) if Path(p).is_file())
        if not found:
            raise InputError(f"{where}: no file matches {pattern!r}")
        if start is not None and len(found) > 1:
            raise InputError(f"{where}: one start time for the {len(found)} files of {pattern!r}")
        return [FleetLog(p, start) for p in found]
    return [FleetLog(full, start)]


def _text(where: str, value: Any, key: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise InputError(f"{where}: {key!r} must be a non-empty string, got {value!r}")
    return value.strip()


def _from_toml(p: Path, doc: dict[str, Any]) -> list[RobotEntry]:
    schema = doc.get("schema", MANIFEST_SCHEMA)
    if schema != MANIFEST_SCHEMA:
        raise InputError(f"{p}: unknown manifest schema {schema!r} (expected {MANIFEST_SCHEMA!r})")
    unknown = sorted(set(doc) - {"schema", "robot"})
    if unknown:
        raise InputError(f"{p}: unknown key(s) {', '.join(unknown)} (expected schema, [[robot]])")
    items = doc.get("robot")
    if not isinstance(items, list) or not items:
        raise InputError(f"{p}: no [[robot]] entries")
    base = p.parent
    robots = []
    for k, item in enumerate(items, 1):
        where = f"{p}: robot {k}"
        if not isinstance(item, dict):
            raise InputError(f"{where}: expected a table")
        extra = sorted(set(item) - {"name", "model", "thresholds", "logs"})
        if extra:
            raise InputError(f"{where}: unknown key(s) {', '.join(extra)}")
        name = _text(where, item.get("name"), "name")
        where = f"{p}: robot {name!r}"
        model = _resolve(base, _text(where, item.get("model"), "model"))
        th = _resolve(base, _text(where, item.get("thresholds"), "thresholds"))
        logs_in = item.get("logs")
        if isinstance(logs_in, str | dict):
            logs_in = [logs_in]
        if not isinstance(logs_in, list) or not logs_in:
            raise InputError(f"{where}: 'logs' must be a non-empty list of files or globs")
        logs: list[FleetLog] = []
        for entry in logs_in:
            if isinstance(entry, str):
                logs += _expand(where, base, _text(where, entry, "logs"), None)
            elif isinstance(entry, dict):
                bad = sorted(set(entry) - {"path", "start"})
                if bad:
                    raise InputError(f"{where}: log entry with unknown key(s) {', '.join(bad)}")
                start = _check_start(where, entry.get("start"))
                logs += _expand(where, base, _text(where, entry.get("path"), "path"), start)
            else:
                raise InputError(f"{where}: a log must be a path or {{path, start}}, got {entry!r}")
        robots.append(RobotEntry(name, model, th, logs))
    return robots


def _from_csv(p: Path, text: str) -> list[RobotEntry]:
    rows = list(csv.reader(io.StringIO(text)))
    rows = [r for r in rows if any(c.strip() for c in r) and not r[0].lstrip().startswith("#")]
    if not rows:
        raise InputError(f"{p}: empty manifest")
    header = [c.strip().lower() for c in rows[0]]
    missing = [c for c in _CSV_COLUMNS if c not in header]
    if missing:
        raise InputError(
            f"{p}: CSV manifest needs the columns {', '.join(_CSV_COLUMNS)}[, start]; "
            f"missing {', '.join(missing)}"
        )
    col = {c: header.index(c) for c in header}
    base = p.parent
    by_name: dict[str, RobotEntry] = {}
    for line_no, row in enumerate(rows[1:], 2):
        where = f"{p}, line {line_no}"
        if len(row) < len(header):
            row = row + [""] * (len(header) - len(row))
        cell = {c: row[i].strip() for c, i in col.items()}
        name = _text(where, cell["robot"], "robot")
        model = _resolve(base, _text(where, cell["model"], "model"))
        th = _resolve(base, _text(where, cell["thresholds"], "thresholds"))
        r = by_name.setdefault(name, RobotEntry(name, model, th))
        if (r.model, r.thresholds) != (model, th):
            raise InputError(f"{where}: robot {name!r} with another model or thresholds file")
        start = _check_start(where, cell.get("start"))
        r.logs += _expand(where, base, _text(where, cell["log"], "log"), start)
    return list(by_name.values())


def read_manifest(path: str | os.PathLike[str]) -> Manifest:
    """Read and check a fleet manifest (TOML, or CSV by the ``.csv`` suffix).

    Raises
    ------
    InputError
        A missing or malformed file, a missing key, a glob matching nothing, a bad
        start time, two robots of one name, a log listed twice (one path, one file
        under two paths, or one content: :func:`duplicate_logs`).
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such manifest file")
    if p.suffix.lower() == ".csv":
        try:
            text = p.read_text(encoding="utf-8-sig")
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(f"{p}: cannot read the manifest ({exc})") from None
        robots = _from_csv(p, text)
    else:
        from ursafe.io import read_toml

        robots = _from_toml(p, read_toml(p))
    names = [r.name for r in robots]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(f"{p}: robot name(s) listed twice: {', '.join(dup)}")
    dups = duplicate_logs(robots)
    if dups:
        (ra, a), (rb, b), why = dups[0]
        more = f" (and {len(dups) - 1} more pair(s))" if len(dups) > 1 else ""
        raise InputError(
            f"{p}: a log listed twice: {a} (robot {ra}) and {b} (robot {rb}) {why}{more};"
            " list it once"
        )
    return Manifest(path=p, robots=robots)


#: bytes hashed first to tell same-size files apart (the whole file only if these agree)
_HEAD_BYTES = 1 << 20


def _digest(path: str, limit: int | None) -> str | None:
    import hashlib

    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            left = limit
            while left is None or left > 0:
                chunk = f.read(1 << 20 if left is None else min(1 << 20, left))
                if not chunk:
                    break
                h.update(chunk)
                if left is not None:
                    left -= len(chunk)
    except OSError:
        return None
    return h.hexdigest()


Entry = tuple[str, str]  # (robot, log path as listed)


def duplicate_logs(robots: list[RobotEntry]) -> list[tuple[Entry, Entry, str]]:
    """Pairs of manifest entries that are one log: ``((robot, path), (robot, path), why)``.

    In manifest order (by the later entry of each pair, the earlier one first); ``why``
    says how they are the same: one path, one file under two paths (device and inode: a
    hard or symbolic link), or one content (same size and SHA-256; the first MiB of the
    files of one size is hashed, the whole file only when those agree). Missing,
    unreadable and empty files are left to fail (or be empty) on their own.
    """
    entries = [(r.name, lg.path) for r in robots for lg in r.logs]
    found: list[tuple[int, int, str]] = []
    first: dict[tuple[Any, ...], int] = {}
    sizes: dict[int, int] = {}  # entry -> size, the first entry of each file only
    for k, (_robot, path) in enumerate(entries):
        real = os.path.normpath(os.path.abspath(path))  # as written (links not followed)
        try:
            st = os.stat(path)
            key: tuple[Any, ...] = ("file", st.st_dev, st.st_ino)
        except OSError:
            st, key = None, ("path", real)
        if key in first:
            j = first[key]
            same_path = os.path.normpath(os.path.abspath(entries[j][1])) == real
            found.append((j, k, "are the same path" if same_path else
                          "are one file under two paths (a hard or symbolic link)"))  # fmt: skip
            continue
        first[key] = k
        if st is not None and st.st_size > 0:
            sizes[k] = st.st_size
    by_size: dict[int, list[int]] = {}
    for k, size in sizes.items():
        by_size.setdefault(size, []).append(k)
    for size, ks in by_size.items():
        heads: dict[str, list[int]] = {}
        for k in ks if len(ks) > 1 else []:
            d = _digest(entries[k][1], _HEAD_BYTES)
            if d is not None:
                heads.setdefault(d, []).append(k)
        for head, group in heads.items():
            seen: dict[str, int] = {}
            for k in group if len(group) > 1 else []:
                d = head if size <= _HEAD_BYTES else _digest(entries[k][1], None)
                if d is None:
                    continue
                if d in seen:
                    found.append((seen[d], k, "have the same content"))
                else:
                    seen[d] = k
    found.sort(key=lambda x: (x[1], x[0]))
    return [(entries[j], entries[k], why) for j, k, why in found]

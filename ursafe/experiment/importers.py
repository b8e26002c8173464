"""Importers: real UR10e CSV logs to ``ursafe-log/1``.

Two kinds of CSV are recognised, by their first non-blank line:

* **Headerless UR10e logs** (the paper's authors' logs in ``../shared/data/ur10e-real``):
  comma separated, one sample a row, with 31, 25 or 19 columns

  ====== ===================================================================
  31     t, q(6), qd(6), current(6), current_target(6), torque_target(6)
  25     t, q(6), qd(6), current(6), extra(6) (undocumented; stored as ``extra``)
  19     t, q(6), qd(6), current(6)
  ====== ===================================================================

  The column count of a file is the most common field count of its rows.

* **RTDE recorder CSVs** (UR's ``record.py`` or ``ur_rtde``): a header row with
  field names such as ``timestamp``, ``actual_q_0..5``, ``actual_qd_0..5``,
  ``actual_current_0..5``, ``target_current_0..5``, ``target_moment_0..5``;
  delimiter ``,``, ``;``, tab or spaces. Other fields are kept as extras
  ``rtde/<name>``.

Every row that cannot be trusted is skipped, counted and reported in an
:class:`ImportReport`, never silently: blank lines, a wrong number of fields
(merged or split rows), unparseable or non-finite numbers, implausible values
(beyond :data:`DEFAULT_LIMITS`, e.g. the 1e154 garbage of the real logs), a
truncated last line (no end of line and a last number with fewer digits than
in the rows before it), and time stamps that do not
increase (duplicates, out-of-order rows: the longest strictly increasing run of
rows is kept). Time stays in the log's own time base (controller time, not
shifted to start at 0).
"""

from __future__ import annotations

import dataclasses
import json
import os
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ursafe.errors import InputError
from ursafe.experiment.csv_rows import REASON_BLANK as REASON_BLANK
from ursafe.experiment.csv_rows import REASON_DUPLICATE as REASON_DUPLICATE
from ursafe.experiment.csv_rows import REASON_FIELDS as REASON_FIELDS
from ursafe.experiment.csv_rows import REASON_NONFINITE as REASON_NONFINITE
from ursafe.experiment.csv_rows import REASON_ORDER as REASON_ORDER
from ursafe.experiment.csv_rows import REASON_PARSE as REASON_PARSE
from ursafe.experiment.csv_rows import REASON_RANGE as REASON_RANGE
from ursafe.experiment.csv_rows import REASON_UNTERMINATED as REASON_UNTERMINATED
from ursafe.experiment.csv_rows import _order_time, _parse_rows, _Rows, _split_lines
from ursafe.experiment.log import PLAUSIBLE_LIMITS, Log

#: Plausibility limits |x| <= limit per column group; a row beyond them is bad. The
#: same limits as every log reader (:data:`ursafe.experiment.log.PLAUSIBLE_LIMITS`).
DEFAULT_LIMITS: dict[str, float] = {
    **{k: v for k, v in PLAUSIBLE_LIMITS.items() if k not in ("qdd", "tau_ext")},
    "extra": 1e6,  # unknown units
}

#: Column layout of the headerless UR10e logs: column count -> [(group, width)].
HEADERLESS_LAYOUTS: dict[int, list[tuple[str, int]]] = {
    31: [
        ("t", 1),
        ("q", 6),
        ("qd", 6),
        ("current", 6),
        ("current_target", 6),
        ("torque_target", 6),
    ],
    25: [("t", 1), ("q", 6), ("qd", 6), ("current", 6), ("extra", 6)],
    19: [("t", 1), ("q", 6), ("qd", 6), ("current", 6)],
}

#: RTDE field base names -> log dataset (``timestamp`` -> ``t``).
RTDE_FIELDS: dict[str, str] = {
    "actual_q": "q",
    "actual_qd": "qd",
    "actual_current": "current",
    "target_current": "current_target",
    "target_moment": "torque_target",
}
RTDE_REQUIRED = ("q", "qd", "current")


@dataclasses.dataclass
class ImportReport:
    """What an import kept and skipped.

    Attributes
    ----------
    path : str
        The CSV file.
    format : str
        ``"ur10e-31"``, ``"ur10e-25"``, ``"ur10e-19"`` or ``"rtde"``.
    columns : int
        Number of fields of a good row.
    total_rows : int
        Lines of the file after the header (blank lines included).
    kept_rows, bad_rows : int
        ``kept_rows + bad_rows == total_rows``.
    reasons : dict of str to int
        Bad rows per reason.
    examples : dict of str to list of int
        The first few 1-based line numbers per reason.
    t_start, t_end, median_dt, max_dt : float
        Time range and steps of the kept rows [s].
    """

    path: str
    format: str
    columns: int
    total_rows: int
    kept_rows: int
    bad_rows: int
    reasons: dict[str, int]
    examples: dict[str, list[int]]
    t_start: float
    t_end: float
    median_dt: float
    max_dt: float
    notes: list[str] = dataclasses.field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """The report as a JSON-able dict."""
        return dataclasses.asdict(self)

    def lines(self) -> list[str]:
        """A human-readable report, one line per item."""
        out = [
            f"{self.path}: {self.format} ({self.columns} columns)",
            f"  rows: {self.total_rows} total, {self.kept_rows} kept, {self.bad_rows} skipped",
        ]
        for reason, count in self.reasons.items():
            ex = ", ".join(map(str, self.examples.get(reason, [])))
            more = ", ..." if count > len(self.examples.get(reason, [])) else ""
            out.append(f"  skipped {count:6d}  {reason} (line {ex}{more})")
        out.append(
            f"  time: {self.t_start:.6g} .. {self.t_end:.6g} s (controller time), "
            f"median dt {self.median_dt:.4g} s, max dt {self.max_dt:.4g} s"
        )
        out += [f"  note: {n}" for n in self.notes]
        return out


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


def _looks_like_header(line: str) -> bool:
    """True if at least two fields are names (``timestamp``, ``actual_q_0``...)."""
    delim = _header_delimiter(line)
    tokens = [x.strip() for x in (line.split(delim) if delim else line.split())]
    return sum(1 for x in tokens if x.isidentifier() and not _is_number(x)) >= 2


def _header_delimiter(line: str) -> str | None:
    for d in (",", ";", "\t"):
        if d in line:
            return d
    return None


def _read_lines(p: Path) -> tuple[list[str], bool]:
    """The lines of the text file ``p`` and whether its last one is unterminated
    (InputError for a missing, unreadable or binary file)."""
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{p}: CSV file not found") from None
    except IsADirectoryError:
        raise InputError(f"{p}: is a directory, not a CSV file") from None
    if b"\x00" in raw[:4096]:
        raise InputError(f"{p}: not a text CSV file (binary content)")
    text = raw.decode("utf-8", errors="replace")
    return _split_lines(text)


@dataclasses.dataclass
class _Layout:
    """The columns of a CSV file: its format name, the column groups (``t``, ``q``,
    ...) and the extra columns by name, the number of fields, the data lines (numbered
    from 1), the lines before an RTDE header, how a line splits into fields and every
    column's plausibility limit."""

    fmt: str
    groups: dict[str, list[int]]
    extras_names: dict[str, list[int]]
    n_fields: int
    data_lines: list[tuple[int, str]]
    before: list[int]
    split: Callable[[str], list[str]]
    limits_by_col: np.ndarray


def _rtde_layout(
    p: Path,
    first: tuple[int, str],
    numbered: list[tuple[int, str]],
    lim: dict[str, float],
    rows: _Rows,
) -> _Layout:
    """The layout of an RTDE CSV with its header row ``first`` (the lines before it are
    counted as blank rows in ``rows``)."""
    header_no, header = first
    delim = _header_delimiter(header)
    names = [h.strip() for h in (header.split(delim) if delim else header.split())]
    groups, extras_names = _rtde_groups(p, names)
    n_fields = len(names)
    data_lines = [(i, ln) for i, ln in numbered if i > header_no]
    before = [i for i, _ in numbered if i < header_no]
    for i in before:
        rows.bad(REASON_BLANK, i)

    def split(line: str) -> list[str]:
        return line.split(delim) if delim else line.split()

    col_group = {c: g for g, cols in groups.items() for c in cols}
    limits_by_col = np.array(
        [lim.get(col_group.get(c, ""), np.inf) for c in range(n_fields)], dtype=np.float64
    )
    return _Layout("rtde", groups, extras_names, n_fields, data_lines, before, split, limits_by_col)


def _headerless_layout(p: Path, numbered: list[tuple[int, str]], lim: dict[str, float]) -> _Layout:
    """The layout of a headerless UR10e log, from the number of fields most rows have
    (InputError when it is none of :data:`HEADERLESS_LAYOUTS`)."""
    counts = Counter(len(ln.split(",")) for _, ln in numbered if ln.strip())
    n_fields = counts.most_common(1)[0][0]
    if n_fields not in HEADERLESS_LAYOUTS:
        raise InputError(
            f"{p}: unrecognised CSV layout: most rows have {n_fields} fields, expected "
            "31, 25 or 19 (headerless UR10e log) or a header row (RTDE recorder)"
        )
    groups: dict[str, list[int]] = {}
    col = 0
    for name, width in HEADERLESS_LAYOUTS[n_fields]:
        groups[name] = list(range(col, col + width))
        col += width

    def split(line: str) -> list[str]:
        return line.split(",")

    limits_by_col = np.concatenate(
        [np.full(w, lim[g], dtype=np.float64) for g, w in HEADERLESS_LAYOUTS[n_fields]]
    )
    return _Layout(f"ur10e-{n_fields}", groups, {}, n_fields, numbered, [], split, limits_by_col)


def _time_first(data: np.ndarray, layout: _Layout) -> np.ndarray:
    """An RTDE file's columns with the time column first (for the ordering step);
    ``layout``'s groups and extra columns renumbered in place."""
    groups, n_fields = layout.groups, layout.n_fields
    order = [groups["t"][0]] + [c for c in range(n_fields) if c != groups["t"][0]]
    remap = {c: j for j, c in enumerate(order)}
    layout.groups = {g: [remap[c] for c in cols] for g, cols in groups.items()}
    layout.extras_names = {k: [remap[c] for c in cols] for k, cols in layout.extras_names.items()}
    return data[:, order]


def _extras(data: np.ndarray, layout: _Layout) -> dict[str, np.ndarray]:
    """The log's extras: the headerless ``extra`` group and the RTDE extra columns
    (``rtde/NAME``; six joint temperatures as the log format's ``joint_temperature``)."""
    extras: dict[str, np.ndarray] = {}
    if "extra" in layout.groups:
        extras["extra"] = data[:, layout.groups["extra"]]
    for name, cols in layout.extras_names.items():
        arr = data[:, cols]
        if name == "joint_temperatures" and len(cols) == 6:  # the log format's extra
            extras["joint_temperature"] = arr
            continue
        extras[f"rtde/{name}"] = arr[:, 0] if len(cols) == 1 else arr
    return extras


def _import_report(
    p: Path, layout: _Layout, total: int, t: np.ndarray, rows: _Rows
) -> ImportReport:
    """The :class:`ImportReport` of the kept rows' times ``t`` out of ``total``."""
    dt = np.diff(t)
    reasons = dict(sorted(rows.reasons.items(), key=lambda kv: -kv[1]))
    return ImportReport(
        path=str(p),
        format=layout.fmt,
        columns=layout.n_fields,
        total_rows=total,
        kept_rows=len(t),
        bad_rows=int(sum(rows.reasons.values())),
        reasons=reasons,
        examples={k: rows.examples[k] for k in reasons},
        t_start=float(t[0]),
        t_end=float(t[-1]),
        median_dt=float(np.median(dt)) if len(dt) else 0.0,
        max_dt=float(dt.max()) if len(dt) else 0.0,
    )


def import_csv(
    path: str | os.PathLike[str],
    payload_mass: float = 0.0,
    robot: str = "ur10e",
    limits: dict[str, float] | None = None,
) -> tuple[Log, ImportReport]:
    """Read a real UR10e CSV log (headerless 31/25/19 columns, or RTDE with header).

    Parameters
    ----------
    path : path-like
        The CSV file.
    payload_mass : float
        Payload on the flange during the run [kg] (the loaded runs used for
        the drive gains, paper Eq. 9-10), stored as the log's ``payload_mass``.
    robot : str
        Robot name stored in the log.
    limits : dict, optional
        Plausibility limits overriding :data:`DEFAULT_LIMITS` (keys ``t``,
        ``q``, ``qd``, ``current``, ``current_target``, ``torque_target``,
        ``torque``, ``extra``).

    Returns
    -------
    log : Log
        The kept rows; ``t`` in the file's own time base.
    report : ImportReport
        Row counts and reasons for every skipped row.

    Raises
    ------
    InputError
        The file is missing or unreadable, its layout is not recognised, or no
        good row is left.
    """
    p = Path(path)
    lim = {**DEFAULT_LIMITS, **(limits or {})}
    if payload_mass is None or not np.isfinite(payload_mass) or payload_mass < 0:
        raise InputError(f"--payload-mass must be finite and >= 0, got {payload_mass}")
    lines, unterminated = _read_lines(p)
    numbered = list(enumerate(lines, start=1))
    first = next(((i, ln) for i, ln in numbered if ln.strip()), None)
    if first is None:
        raise InputError(f"{p}: empty CSV file")
    unterminated_line = len(lines) if unterminated else None
    rows = _Rows()
    if _looks_like_header(first[1]):
        layout = _rtde_layout(p, first, numbered, lim, rows)
    else:
        layout = _headerless_layout(p, numbered, lim)
    data, line_nos = _parse_rows(
        layout.data_lines,
        unterminated_line,
        layout.n_fields,
        layout.split,
        layout.limits_by_col,
        rows,
    )
    if layout.fmt == "rtde":
        data = _time_first(data, layout)
    keep = _order_time(data, line_nos, rows) if len(data) else np.zeros(0, dtype=np.intp)
    data = data[keep]
    total = len(layout.data_lines) + len(layout.before)
    if len(data) == 0:
        raise InputError(f"{p}: no usable rows ({total} rows, all skipped: {dict(rows.reasons)})")
    groups = layout.groups

    def grp(name: str) -> np.ndarray | None:
        return data[:, groups[name]] if name in groups else None

    t = data[:, groups["t"][0]]
    extras = _extras(data, layout)
    report = _import_report(p, layout, total, t, rows)
    declared, payload_attr = _csv_payload(p, extras, float(payload_mass), report.notes)
    log = Log(
        t=t,
        q=data[:, groups["q"]],
        qd=data[:, groups["qd"]],
        current=data[:, groups["current"]],
        current_target=grp("current_target"),
        torque_target=grp("torque_target"),
        extras=extras,
        robot=robot,
        payload_mass=declared,
        source=f"imported from {p.name} ({layout.fmt})",
        attrs={
            "import_report": json.dumps(
                {k: v for k, v in report.to_dict().items() if k not in ("examples",)}
            ),
            **payload_attr,
        },
    )
    return log, report


def _csv_payload(
    p: Path, extras: dict[str, np.ndarray], given: float, notes: list[str]
) -> tuple[float, dict[str, str]]:
    """The payload an RTDE CSV declares (``payload``, ``payload_cog_0..2``,
    ``payload_inertia_0..5`` columns: the first row's, as the log declares one
    payload; a change within the file is warned about) unless ``--payload-mass`` gave
    one; returns the mass and the ``payload_com`` / ``payload_inertia`` attributes."""
    from ursafe.model.payload import payload_attrs, sample_payload

    mass = extras.get("rtde/payload")
    if given > 0 or mass is None or mass.ndim != 1:
        return given, {}
    cog, inertia = extras.get("rtde/payload_cog"), extras.get("rtde/payload_inertia")
    sample = {
        "payload_mass": float(mass[0]),
        "payload_com": None if cog is None else cog[0],
        "payload_inertia": None if inertia is None else inertia[0],
    }
    pl = sample_payload(sample, "csv")
    if pl is None:
        notes.append("its payload columns are implausible: no payload declared")
        return given, {}
    if np.ptp(mass) > 1e-6 or (cog is not None and float(np.ptp(cog, axis=0).max()) > 1e-6):
        notes.append(
            f"the payload changes within the file; the log declares its first ({pl.describe()})"
        )
    return pl.mass, payload_attrs(pl)


def _rtde_groups(p: Path, names: list[str]) -> tuple[dict[str, list[int]], dict[str, list[int]]]:
    """Map RTDE header names to log groups (columns) and extra fields."""
    lower = [n.lower() for n in names]
    groups: dict[str, list[int]] = {}
    t_col = next((i for i, n in enumerate(lower) if n in ("timestamp", "time", "t")), None)
    if t_col is None:
        raise InputError(f"{p}: CSV header has no 'timestamp' field (RTDE recorder format)")
    groups["t"] = [t_col]
    used = {t_col}
    for base, dest in RTDE_FIELDS.items():
        cols = [lower.index(f"{base}_{j}") if f"{base}_{j}" in lower else -1 for j in range(6)]
        if all(c >= 0 for c in cols):
            groups[dest] = cols
            used.update(cols)
        elif any(c >= 0 for c in cols):
            missing = [f"{base}_{j}" for j, c in enumerate(cols) if c < 0]
            raise InputError(f"{p}: CSV header lacks {', '.join(missing)}")
    missing_req = [d for d in RTDE_REQUIRED if d not in groups]
    if missing_req:
        inv = {v: k for k, v in RTDE_FIELDS.items()}
        need = ", ".join(f"{inv[d]}_0..5" for d in missing_req)
        raise InputError(f"{p}: CSV header lacks the fields {need} (RTDE recorder format)")
    extras: dict[str, list[int]] = {}
    for i, n in enumerate(names):
        if i in used or not n:
            continue
        base, _, idx = n.rpartition("_")
        key = base if (base and idx.isdigit()) else n
        key = key.replace("/", "_")
        extras.setdefault(key, []).append(i)
    return groups, extras


def csv_row_times(path: str | os.PathLike[str], rows: tuple[int, int]) -> tuple[float, float]:
    """Time stamps (first field) of two 1-based lines of a CSV log.

    Row windows such as the paper's authors' (rows 635-3510 of a log) count lines of
    the file, dirty ones included; converted to times, they select the same stretch
    of motion after the importer has skipped bad rows. For headerless UR logs (the
    time stamp in the first field); see :func:`csv_has_header` for the others.
    """
    want: dict[int, float | None] = {rows[0]: None, rows[1]: None}
    with open(path, "rb") as fh:  # lines end at "\n" only, as the importer counts them
        for k, raw in enumerate(fh, start=1):
            if k in want:
                line = raw.decode("utf-8", errors="replace")
                try:
                    want[k] = float(line.replace(";", ",").split(",")[0])
                except ValueError:
                    raise InputError(f"{path}: row {k} has no readable time stamp") from None
            if k >= rows[1]:
                break
    if want[rows[1]] is None:
        raise InputError(f"{path}: has fewer than {rows[1]} rows")
    return want[rows[0]], want[rows[1]]  # type: ignore[return-value]


def csv_has_header(path: str | os.PathLike[str]) -> bool:
    """True when the CSV's first line is a header (an RTDE recording), not data."""
    with open(path, "rb") as fh:
        first = fh.readline().decode("utf-8", errors="replace")
    return _looks_like_header(first)


def load_any_log(path: str | os.PathLike[str], payload_mass: float = 0.0) -> tuple[Log, list[str]]:
    """Read an ``ursafe-log/1`` HDF5 log, or import a UR CSV log (``.csv``) or a ROS 2 bag
    (:mod:`ursafe.experiment.rosbag`, default settings) on the fly.

    Returns the :class:`~ursafe.experiment.log.Log` and notes for the user (the CSV
    import report: kept and skipped rows; the ``warning:`` lines of
    :func:`~ursafe.experiment.log.log_warnings`). ``payload_mass`` is recorded for CSV
    imports (an HDF5 log carries its own).
    """
    from ursafe.experiment.log import log_warnings, read_log

    p = Path(path)
    if p.suffix.lower() == ".csv":
        log, report = import_csv(p, payload_mass=payload_mass)
        return log, [*report.lines(), *log_warnings(log, str(p))]
    from ursafe.experiment.rosbag import is_bag

    if is_bag(p):  # a ROS 2 bag with the default [ros] settings (effort = current)
        from ursafe.experiment.rosbag import import_bag

        log, bag_report = import_bag(p, payload_mass=payload_mass)
        return log, [*bag_report.lines(), *log_warnings(log, str(p))]
    log = read_log(p)
    return log, log_warnings(log, str(p))

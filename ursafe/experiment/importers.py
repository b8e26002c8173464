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

import bisect
import collections
import dataclasses
import json
import os
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from ursafe.errors import InputError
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

#: Reasons a row is skipped (keys of :attr:`ImportReport.reasons`).
REASON_BLANK = "blank line"
REASON_FIELDS = "wrong number of fields"
REASON_PARSE = "unparseable value"
REASON_NONFINITE = "non-finite value"
REASON_RANGE = "implausible value"
REASON_UNTERMINATED = "truncated last line"
REASON_DUPLICATE = "duplicate time stamp"
REASON_ORDER = "time out of order"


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


class _Rows:
    """Bookkeeping of bad rows while parsing."""

    def __init__(self, n_examples: int = 5) -> None:
        self.reasons: Counter[str] = Counter()
        self.examples: dict[str, list[int]] = {}
        self.n_examples = n_examples

    def bad(self, reason: str, line_no: int) -> None:
        self.reasons[reason] += 1
        ex = self.examples.setdefault(reason, [])
        if len(ex) < self.n_examples:
            ex.append(line_no)


def _split_lines(text: str) -> tuple[list[str], bool]:
    """Lines of ``text`` and whether the last one lacks its end of line."""
    lines = text.split("\n")
    terminated = lines[-1] == ""
    if terminated:
        lines.pop()
    return [ln.rstrip("\r") for ln in lines], not terminated


def _longest_increasing(t: np.ndarray) -> np.ndarray:
    """Indices of a longest strictly increasing subsequence of ``t`` (O(n log n))."""
    n = len(t)
    if n == 0:
        return np.zeros(0, dtype=np.intp)
    if np.all(np.diff(t) > 0):
        return np.arange(n)
    tails: list[float] = []
    tails_idx: list[int] = []
    prev = np.full(n, -1, dtype=np.intp)
    for i, v in enumerate(t.tolist()):
        k = bisect.bisect_left(tails, v)
        if k < len(tails) and tails[k] == v:
            continue  # a repeated time stamp: the earlier row stays in the run
        if k == len(tails):
            tails.append(v)
            tails_idx.append(i)
        else:
            tails[k] = v
            tails_idx[k] = i
        prev[i] = tails_idx[k - 1] if k > 0 else -1
    out = []
    i = tails_idx[-1]
    while i >= 0:
        out.append(i)
        i = prev[i]
    return np.array(out[::-1], dtype=np.intp)


def _decimals(field: str) -> int:
    """Digits after the decimal point of a number as written (exponent ignored)."""
    mant = field.strip().lower().split("e")[0]
    return len(mant.split(".", 1)[1]) if "." in mant else 0


def _parse_rows(
    lines: list[tuple[int, str]],
    unterminated_line: int | None,
    n_fields: int,
    split: Any,
    limits_by_col: np.ndarray,
    rows: _Rows,
) -> tuple[np.ndarray, list[int]]:
    """Parse data lines into an (n, n_fields) array, recording bad rows."""
    values: list[list[float]] = []
    line_nos: list[int] = []
    # digits after the point of the last field of the latest good rows: an
    # unterminated last line whose last field is shorter was cut mid-number
    recent_decimals: collections.deque[int] = collections.deque(maxlen=50)
    for line_no, line in lines:
        if not line.strip():
            rows.bad(REASON_BLANK, line_no)
            continue
        fields = split(line)
        if len(fields) != n_fields:
            short_last = line_no == unterminated_line and len(fields) < n_fields
            rows.bad(REASON_UNTERMINATED if short_last else REASON_FIELDS, line_no)
            continue
        try:
            row = [float(x) for x in fields]
        except ValueError:
            rows.bad(REASON_PARSE, line_no)
            continue
        arr = np.asarray(row)
        if not np.all(np.isfinite(arr)):
            rows.bad(REASON_NONFINITE, line_no)
            continue
        if np.any(np.abs(arr) > limits_by_col):
            rows.bad(REASON_RANGE, line_no)
            continue
        n_dec = _decimals(fields[-1])
        if line_no == unterminated_line and recent_decimals and n_dec < min(recent_decimals):
            rows.bad(REASON_UNTERMINATED, line_no)
            continue
        recent_decimals.append(n_dec)
        values.append(row)
        line_nos.append(line_no)
    data = np.asarray(values, dtype=np.float64).reshape(len(values), n_fields)
    return data, line_nos


def _order_time(data: np.ndarray, line_nos: list[int], rows: _Rows) -> np.ndarray:
    """Keep the longest strictly increasing run of time stamps (column 0)."""
    t = data[:, 0]
    keep = _longest_increasing(t)
    if len(keep) < len(t):
        mask = np.zeros(len(t), dtype=bool)
        mask[keep] = True
        kept_t = set(t[keep].tolist())
        for i in np.flatnonzero(~mask):
            reason = REASON_DUPLICATE if t[i] in kept_t else REASON_ORDER
            rows.bad(reason, line_nos[i])
    return keep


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
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{p}: CSV file not found") from None
    except IsADirectoryError:
        raise InputError(f"{p}: is a directory, not a CSV file") from None
    if b"\x00" in raw[:4096]:
        raise InputError(f"{p}: not a text CSV file (binary content)")
    text = raw.decode("utf-8", errors="replace")
    lines, unterminated = _split_lines(text)
    numbered = list(enumerate(lines, start=1))
    first = next(((i, ln) for i, ln in numbered if ln.strip()), None)
    if first is None:
        raise InputError(f"{p}: empty CSV file")
    unterminated_line = len(lines) if unterminated else None
    rows = _Rows()

    has_header = _looks_like_header(first[1])
    groups: dict[str, list[int]] = {}
    before: list[int] = []
    if has_header:
        fmt = "rtde"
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
    else:
        counts = Counter(len(ln.split(",")) for _, ln in numbered if ln.strip())
        n_fields = counts.most_common(1)[0][0]
        if n_fields not in HEADERLESS_LAYOUTS:
            raise InputError(
                f"{p}: unrecognised CSV layout: most rows have {n_fields} fields, expected "
                "31, 25 or 19 (headerless UR10e log) or a header row (RTDE recorder)"
            )
        fmt = f"ur10e-{n_fields}"
        col = 0
        for name, width in HEADERLESS_LAYOUTS[n_fields]:
            groups[name] = list(range(col, col + width))
            col += width
        extras_names = {}
        data_lines = numbered

        def split(line: str) -> list[str]:
            return line.split(",")

        limits_by_col = np.concatenate(
            [np.full(w, lim[g], dtype=np.float64) for g, w in HEADERLESS_LAYOUTS[n_fields]]
        )

    data, line_nos = _parse_rows(
        data_lines, unterminated_line, n_fields, split, limits_by_col, rows
    )
    if fmt == "rtde":
        # the time column first, for the ordering step
        order = [groups["t"][0]] + [c for c in range(n_fields) if c != groups["t"][0]]
        data = data[:, order]
        remap = {c: j for j, c in enumerate(order)}
        groups = {g: [remap[c] for c in cols] for g, cols in groups.items()}
        extras_names = {k: [remap[c] for c in cols] for k, cols in extras_names.items()}
    keep = _order_time(data, line_nos, rows) if len(data) else np.zeros(0, dtype=np.intp)
    data = data[keep]
    total = len(data_lines) + len(before)
    if len(data) == 0:
        raise InputError(f"{p}: no usable rows ({total} rows, all skipped: {dict(rows.reasons)})")

    def grp(name: str) -> np.ndarray | None:
        return data[:, groups[name]] if name in groups else None

    def need(name: str) -> np.ndarray:  # a group every layout has (t, q, qd, current)
        return data[:, groups[name]]

    t = data[:, groups["t"][0]]
    extras: dict[str, np.ndarray] = {}
    if "extra" in groups:
        extras["extra"] = need("extra")
    for name, cols in extras_names.items():
        arr = data[:, cols]
        if name == "joint_temperatures" and len(cols) == 6:  # the log format's extra
            extras["joint_temperature"] = arr
            continue
        extras[f"rtde/{name}"] = arr[:, 0] if len(cols) == 1 else arr
    dt = np.diff(t)
    reasons = dict(sorted(rows.reasons.items(), key=lambda kv: -kv[1]))
    report = ImportReport(
        path=str(p),
        format=fmt,
        columns=n_fields,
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
    declared, payload_attr = _csv_payload(p, extras, float(payload_mass), report.notes)
    log = Log(
        t=t,
        q=need("q"),
        qd=need("qd"),
        current=need("current"),
        current_target=grp("current_target"),
        torque_target=grp("torque_target"),
        extras=extras,
        robot=robot,
        payload_mass=declared,
        source=f"imported from {p.name} ({fmt})",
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

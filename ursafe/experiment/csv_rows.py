"""The data rows of a CSV log: fields parsed and checked, bad rows counted by reason,
the kept rows put in time order (used by :func:`ursafe.experiment.importers.import_csv`)."""

from __future__ import annotations

import bisect
import collections
from collections import Counter
from collections.abc import Callable

import numpy as np

#: Reasons a row is skipped (keys of
#: :attr:`ursafe.experiment.importers.ImportReport.reasons`).
REASON_BLANK = "blank line"
REASON_FIELDS = "wrong number of fields"
REASON_PARSE = "unparseable value"
REASON_NONFINITE = "non-finite value"
REASON_RANGE = "implausible value"
REASON_UNTERMINATED = "truncated last line"
REASON_DUPLICATE = "duplicate time stamp"
REASON_ORDER = "time out of order"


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
    split: Callable[[str], list[str]],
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

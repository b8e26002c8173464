"""The sample check of the live loop: its one-comparison path and the field-by-field
path say the same thing (:func:`ursafe.live.result.check_sample`)."""

from __future__ import annotations

import numpy as np
import pytest

from ursafe.experiment.log import PLAUSIBLE_LIMITS
from ursafe.live.result import _all_plausible, check_sample

FIELDS = ("q", "qd", "current", "current_target", "torque_target")


def _sample(rng: np.random.Generator) -> dict:
    s: dict = {"t": float(rng.uniform(0, 1e4))}
    for k in FIELDS:
        s[k] = rng.uniform(-0.9, 0.9, 6) * PLAUSIBLE_LIMITS[k]
    return s


def _slow(sample: dict) -> str | None:
    """The field-by-field path alone (a time stamp that is not a float skips the other)."""
    s = dict(sample)
    s["t"] = np.float64(s["t"]) if isinstance(s["t"], float) else s["t"]
    assert not _all_plausible(s)
    return check_sample(s)


@pytest.mark.parametrize("seed", range(5))
def test_both_paths_agree(seed):
    rng = np.random.default_rng(seed)
    for _ in range(200):
        s = _sample(rng)
        kind = rng.integers(6)
        k = FIELDS[rng.integers(len(FIELDS))]
        j = int(rng.integers(6))
        if kind == 1:
            s[k] = s[k].copy()
            s[k][j] = np.nan
        elif kind == 2:
            s[k] = s[k].copy()
            s[k][j] = np.inf * (1 if rng.random() < 0.5 else -1)
        elif kind == 3:
            s[k] = s[k].copy()
            s[k][j] = 1.5 * PLAUSIBLE_LIMITS[k]
        elif kind == 4:
            s[k] = s[k][:5]
        elif kind == 5 and k in ("current_target", "torque_target"):
            del s[k]
        got = check_sample(s)
        assert got == _slow(s)
        assert (got is None) == (kind in (0, 5))  # 5: an optional field left out, or nothing


def test_time_stamps():
    rng = np.random.default_rng(9)
    s = _sample(rng)
    for t, bad in ((float("nan"), True), (float("inf"), True), (2e10, True), (-5.0, False)):
        s["t"] = t
        assert (check_sample(s) is not None) == bad
    s["t"] = "x"
    assert check_sample(s) == "timestamp = 'x'"

"""The live view's plain values and its bins: what the server reduces the ring to.

:func:`plain` and :func:`values` make JSON-able Python of NumPy values (non-finite
floats as None); :class:`Bins` is the ring of time bins of one clock generation that
:class:`~ursafe.live.view.core.LiveView`'s server side fills from the samples.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["Bins", "DECIMALS", "plain", "r", "values"]

#: decimals of the values sent to the page [N m]
DECIMALS = 3


def plain(x: Any) -> Any:
    """``x`` as JSON-able plain Python: NumPy scalars and arrays converted, non-finite
    floats as None, keys as strings."""
    if isinstance(x, dict):
        return {str(k): plain(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return plain(x.tolist())
    if isinstance(x, np.generic):
        return plain(x.item())
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if x is None or isinstance(x, str | int | bool):
        return x
    return str(x)


def values(a: NDArray[np.float64]) -> list[Any]:
    """An array as nested lists, rounded, non-finite values as None."""
    r = np.round(a, DECIMALS)
    ok = np.isfinite(r)
    if bool(ok.all()):
        out: list[Any] = r.tolist()
        return out
    o = r.astype(object)
    o[~ok] = None
    res: list[Any] = o.tolist()
    return res


def r(x: float | None, decimals: int = 6) -> float | None:
    if x is None or not math.isfinite(x):
        return None
    return round(float(x), decimals)


class Bins:
    """The bins of the current generation: a ring of ``capacity`` bins, by bin index
    (``floor(t / width)``), each with (n_labels, n_joints) values."""

    def __init__(self, capacity: int, n_labels: int, n_joints: int) -> None:
        shape = (capacity, n_labels, n_joints)
        self.capacity = capacity
        self.ids = np.zeros(capacity, dtype=np.int64)
        self.lo_est = np.full(shape, np.nan)
        self.hi_est = np.full(shape, np.nan)
        self.lower = np.full(shape, np.nan)
        self.upper = np.full(shape, np.nan)
        self.out = np.zeros(shape, dtype=bool)
        self.count = 0  # bins stored in all (the ring holds the last `capacity`)
        self.gen = -1

    def clear(self, gen: int) -> None:
        self.count = 0
        self.gen = gen

    @property
    def last_id(self) -> int | None:
        return int(self.ids[(self.count - 1) % self.capacity]) if self.count else None

    def upsert(
        self,
        ids: NDArray[np.int64],
        lo_est: NDArray[np.float64],
        hi_est: NDArray[np.float64],
        lower: NDArray[np.float64],
        upper: NDArray[np.float64],
        out: NDArray[np.bool_],
    ) -> None:
        """Store bins (increasing ids); one with the last stored id replaces it (the
        bin that was still filling)."""
        last = self.last_id
        for k in range(ids.size):
            b = int(ids[k])
            if last is not None and b < last:
                continue
            if last is not None and b == last:
                j = (self.count - 1) % self.capacity
            else:
                j = self.count % self.capacity
                self.count += 1
            self.ids[j] = b
            self.lo_est[j], self.hi_est[j] = lo_est[k], hi_est[k]
            self.lower[j], self.upper[j], self.out[j] = lower[k], upper[k], out[k]
            last = b

    def since(self, first_id: int | None) -> NDArray[np.int64]:
        """Ring slots of the stored bins with ids >= ``first_id``, oldest first."""
        n = min(self.count, self.capacity)
        slots = (np.arange(self.count - n, self.count) % self.capacity).astype(np.int64)
        if first_id is None or n == 0:
            return slots
        return slots[self.ids[slots] >= first_id]

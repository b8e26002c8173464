"""Bounded reading of an HDF5 log's datasets (:func:`ursafe.experiment.log.read_log`).

Before a dataset is read, its declared shape and dtype are checked against the caps
(:func:`check_declared`): stored in the file itself, at most :data:`MAX_READ_BYTES`,
at most :data:`MAX_EXPANSION` times its bytes in the file. The datasets without a
fixed meaning are read on first use (:class:`LazyExtras`).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ursafe.errors import InputError

#: Cap on the memory the datasets of one log may take once read [bytes]: the declared
#: shapes and dtypes are checked against it before anything is read (4 GiB: a 25-column
#: UR log of about 8 h at 500 Hz). A larger log must be split (docs/log-format.md).
MAX_READ_BYTES = 4 * 2**30
#: A dataset larger than :data:`EXPANSION_FLOOR` once read may be at most this many
#: times its bytes in the file (measurement data compress a few times, not a thousand:
#: a 4.9 MB file declaring a 4 GiB dataset is refused, not read).
MAX_EXPANSION = 64
#: Size [bytes] below which a dataset's expansion is not checked (labels of zeros
#: compress far better than any signal, and cost little).
EXPANSION_FLOOR = 64 * 2**20


def _attr_str(value: Any) -> str:
    if isinstance(value, bytes):
        return value.decode("utf-8", errors="replace")
    if isinstance(value, np.ndarray) and value.shape == ():
        return _attr_str(value.item())
    return str(value)


def _attr_value(value: Any) -> Any:
    if isinstance(value, bytes):
        return value.decode("utf-8", errors="replace")
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return json.dumps(value.tolist())
    return value


def _human(n: int) -> str:
    for unit, size in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("kB", 1000)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n} B"


def _declared_bytes(ds: h5py.Dataset) -> int:
    """The memory ``ds`` takes once read, from its declared shape and dtype (no read)."""
    shape = ds.shape or ()
    return math.prod(int(d) for d in shape) * int(ds.dtype.itemsize)


def check_declared(where: str, name: str, ds: h5py.Dataset) -> int:
    """Refuse, before reading, a dataset that cannot be a log's; returns its size in bytes.

    Checks: stored in the file itself (no external or virtual storage, which would read
    other files); a declared size of at most :data:`MAX_READ_BYTES`; above
    :data:`EXPANSION_FLOOR`, at most :data:`MAX_EXPANSION` times its bytes in the file.
    """
    try:
        external = ds.external
        virtual = ds.is_virtual
    except (AttributeError, OSError, RuntimeError, ValueError):
        external, virtual = None, False
    if external or virtual:
        raise InputError(
            f"{where}: dataset '{name}' is stored outside the file ("
            + ("external" if external else "virtual")
            + " storage); a log holds its data itself"
        )
    nbytes = _declared_bytes(ds)
    shape = "x".join(str(int(d)) for d in (ds.shape or ())) or "scalar"
    if nbytes > MAX_READ_BYTES:
        raise InputError(
            f"{where}: dataset '{name}' declares {shape} values of {ds.dtype} ="
            f" {_human(nbytes)}, more than a log may hold ({_human(MAX_READ_BYTES)},"
            " ursafe.experiment.log.MAX_READ_BYTES); not read"
        )
    if nbytes > EXPANSION_FLOOR:
        try:
            stored = int(ds.id.get_storage_size())
        except (OSError, RuntimeError, ValueError):
            stored = 0
        if nbytes > MAX_EXPANSION * stored:
            raise InputError(
                f"{where}: dataset '{name}' declares {_human(nbytes)} ({shape} of {ds.dtype})"
                f" but holds {_human(stored)} in the file (at most {MAX_EXPANSION}x"
                " expansion is accepted): not a measurement; not read"
            )
    return nbytes


class LazyExtras(dict):  # type: ignore[type-arg]
    """The extra datasets of a log read from a file, each read on first use.

    A ``dict`` whose values not yet used stay in the file: ``ursafe detect`` and the
    fleet never read a dataset they do not use (a large or hostile extra costs nothing).
    On first access (``log.extras[name]``, ``.get``, ``.items()``, ``dict(...)``) the
    dataset is checked (:func:`check_declared`) and read. Reading needs the file
    unchanged: a file replaced or removed since is an :class:`InputError`.
    """

    def __init__(self, path: Path, names: list[str], stamp: tuple[int, int]):
        super().__init__({n: None for n in names})
        self._path = path
        self._pending = set(names)
        self._stamp = stamp

    def _load(self, name: str) -> None:
        p = self._path
        try:
            st = p.stat()
        except OSError:
            raise InputError(f"{p}: the log is gone; its dataset '{name}' cannot be read") from None
        if (st.st_size, st.st_mtime_ns) != self._stamp:
            raise InputError(f"{p}: changed since it was opened; dataset '{name}' not read")
        try:
            with h5py.File(p, "r") as f:
                ds = f[name]
                check_declared(str(p), name, ds)
                value = ds[()]
        except InputError:
            raise
        except (OSError, KeyError, RuntimeError, ValueError, TypeError) as exc:
            raise InputError(f"{p}: dataset '{name}' is not readable ({exc})") from None
        self._pending.discard(name)
        dict.__setitem__(self, name, np.asarray(value))

    def __getitem__(self, name: str) -> Any:
        if name in self._pending:
            self._load(name)
        return dict.__getitem__(self, name)

    def get(self, name: str, default: Any = None) -> Any:
        return self[name] if name in self else default

    def _all(self) -> None:
        for name in sorted(self._pending):
            self._load(name)

    def __setitem__(self, name: str, value: Any) -> None:
        self._pending.discard(name)
        dict.__setitem__(self, name, value)

    def __delitem__(self, name: str) -> None:
        self._pending.discard(name)
        dict.__delitem__(self, name)

    def pop(self, name: str, *default: Any) -> Any:
        if name in self._pending:
            self._load(name)
        return dict.pop(self, name, *default)

    def values(self) -> Any:
        self._all()
        return dict.values(self)

    def items(self) -> Any:
        self._all()
        return dict.items(self)

    def copy(self) -> dict[str, Any]:
        self._all()
        return dict(dict.items(self))

    def __iter__(self) -> Any:
        return dict.__iter__(self)

    def __eq__(self, other: object) -> bool:
        self._all()
        return dict.__eq__(self, other)

    __hash__ = None

    def __repr__(self) -> str:
        return f"LazyExtras({sorted(dict.keys(self))}, not yet read: {sorted(self._pending)})"

    def __reduce__(self) -> Any:  # pickled (a fleet result) with every value read
        return (dict, (self.copy(),))

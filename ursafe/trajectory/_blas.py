"""Run a block with single-threaded BLAS (the optimiser's matrices are small).

Measured on the 2-core machine under load: SLSQP plus the small products of the
objective run ~4x *slower* with 2 OpenBLAS threads than with 1, and the thread
count changes the rounding (so the same seed would not give the same result on
machines with different core counts). Uses ``threadpoolctl`` when installed, else
calls the ``*_set_num_threads`` entry points of the OpenBLAS builds that NumPy and
SciPy bundle (found in ``/proc/self/maps``); does nothing where neither works.
"""

from __future__ import annotations

import contextlib
import ctypes
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

_NAMES = (
    ("scipy_openblas_get_num_threads64_", "scipy_openblas_set_num_threads64_"),
    ("scipy_openblas_get_num_threads", "scipy_openblas_set_num_threads"),
    ("openblas_get_num_threads64_", "openblas_set_num_threads64_"),
    ("openblas_get_num_threads", "openblas_set_num_threads"),
)


def _openblas_handles() -> list[tuple[Any, Any]]:  # (get, set) ctypes functions
    maps = Path("/proc/self/maps")
    if not maps.exists():
        return []
    try:
        paths = sorted(set(re.findall(r"(/\S*openblas\S*\.so\S*)", maps.read_text())))
    except OSError:
        return []
    out = []
    for p in paths:
        try:
            lib = ctypes.CDLL(p)
        except OSError:
            continue
        for get, set_ in _NAMES:
            if hasattr(lib, get) and hasattr(lib, set_):
                out.append((getattr(lib, get), getattr(lib, set_)))
                break
    return out


@contextlib.contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Limit BLAS to one thread inside the block (restored afterwards)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        threadpool_limits = None
    if threadpool_limits is not None:
        with threadpool_limits(limits=1, user_api="blas"):
            yield
        return
    handles = _openblas_handles()
    saved = []
    for get, set_ in handles:
        try:
            saved.append((set_, int(get())))
            set_(1)
        except Exception:  # pragma: no cover - exotic builds
            continue
    try:
        yield
    finally:
        for set_, n in saved:
            set_(n)

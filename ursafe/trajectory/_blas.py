"""Run a block with single-threaded BLAS (the optimiser's matrices are small).

Measured on the 2-core machine under load: SLSQP plus the small products of the
objective run ~4x *slower* with 2 OpenBLAS threads than with 1, and the thread
count changes the rounding (so the same seed would not give the same result on
machines with different core counts). ``threadpoolctl`` (a dependency) sets the
thread count of every BLAS that NumPy and SciPy load.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from threadpoolctl import threadpool_limits


@contextlib.contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Limit BLAS to one thread inside the block (restored afterwards)."""
    with threadpool_limits(limits=1, user_api="blas"):
        yield

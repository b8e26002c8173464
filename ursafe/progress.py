"""Progress lines for long steps: a step counter and an estimate of the time left.

Every long-running library function takes a ``progress`` callable (``print``-like,
one line per call; the CLI passes :func:`ursafe.cli.common.progress`, which writes to
stderr). This module formats those lines the same way everywhere:

* :class:`Steps` numbers the stages of a multi-stage workflow ``[k/n] name`` with no
  gaps, whatever stages a configuration skips, and adds the elapsed time;
* :func:`eta` formats "``done`` of ``total``, elapsed, about ``left`` s left" for a loop
  whose work is proportional to ``done`` (a linear extrapolation: an estimate, said so).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence


def _seconds(x: float) -> str:
    """``42 s`` or ``3 min 05 s``."""
    x = max(0.0, float(x))
    if x < 60:
        return f"{x:.0f} s"
    m, s = divmod(int(round(x)), 60)
    return f"{m} min {s:02d} s"


def eta(done: float, total: float, elapsed: float) -> str:
    """``"elapsed 12 s, ~36 s left"``: linear extrapolation of ``elapsed`` over ``done/total``.

    Parameters
    ----------
    done, total : float
        Work done so far and in all (any unit: samples, simulated seconds, restarts).
    elapsed : float
        Wall-clock seconds spent on ``done``.
    """
    if done <= 0 or total <= 0:
        return f"elapsed {_seconds(elapsed)}"
    left = elapsed * (total - done) / done
    return f"elapsed {_seconds(elapsed)}, ~{_seconds(left)} left"


class Steps:
    """Numbered stages ``[k/n]`` of a workflow, without gaps, with the time so far.

    Parameters
    ----------
    names : sequence of str
        The stages this run will go through, in order (only those it will run).
    say : callable
        Where the lines go (``print``-like).
    prefix : str
        Put before the counter, e.g. ``"identify "``.
    """

    def __init__(self, names: Sequence[str], say: Callable[[str], None], prefix: str = "") -> None:
        self.names = list(names)
        self.say = say
        self.prefix = prefix
        self.k = 0
        self.t0 = time.perf_counter()

    def next(self, name: str, detail: str = "") -> None:
        """Announce stage ``name`` (must be the next one of :attr:`names`)."""
        if self.k >= len(self.names) or self.names[self.k] != name:
            raise ValueError(f"stage {name!r} is not the next of {self.names} (at {self.k})")
        self.k += 1
        elapsed = time.perf_counter() - self.t0
        when = f" (elapsed {_seconds(elapsed)})" if self.k > 1 else ""
        extra = f" {detail}" if detail else ""
        self.say(f"{self.prefix}[{self.k}/{len(self.names)}] {name}{extra}{when}")

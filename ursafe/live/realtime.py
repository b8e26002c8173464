"""Real-time scheduling for the monitor, where the operating system permits it.

``ursafe monitor --realtime`` asks Linux for what a real-time process gets: a fixed
CPU (``sched_setaffinity``: the monitor is not moved between cores, its caches stay
warm), the ``SCHED_FIFO`` policy at a modest priority (the monitor runs before every
ordinary process on that core as soon as a packet arrives; it sleeps between packets,
so it does not starve the core) and locked memory (``mlockall``: no page fault on the
decision's path). Each request may be refused (no ``CAP_SYS_NICE`` in a container, no
such CPU, another operating system): a refusal is reported in one line and the monitor
runs on as an ordinary process; it is never fatal. None of this makes the monitor a
safety-rated function (docs/monitor.md, "What the monitor does not promise").
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
from dataclasses import dataclass, field

__all__ = ["RealtimeStatus", "release_realtime", "request_realtime"]

#: SCHED_FIFO priority asked (1..99): above ordinary processes, below the kernel's
#: own real-time threads (which run at 50 and above on PREEMPT_RT kernels)
DEFAULT_PRIORITY = 10
_MCL_CURRENT, _MCL_FUTURE = 1, 2


@dataclass
class RealtimeStatus:
    """What was granted: ``cpu`` (None: not pinned), ``fifo_priority`` (None: ordinary
    scheduling), ``memory_locked``, and one line per refusal in ``refused``."""

    cpu: int | None = None
    fifo_priority: int | None = None
    memory_locked: bool = False
    refused: list[str] = field(default_factory=list)

    def text(self) -> str:
        """One line for the status output."""
        got = []
        if self.cpu is not None:
            got.append(f"pinned to CPU {self.cpu}")
        if self.fifo_priority is not None:
            got.append(f"SCHED_FIFO priority {self.fifo_priority}")
        if self.memory_locked:
            got.append("memory locked")
        line = "realtime: " + (", ".join(got) if got else "nothing granted")
        if self.refused:
            line += "; refused: " + "; ".join(self.refused) + " (running on without it)"
        return line

    def to_dict(self) -> dict[str, object]:
        return {
            "cpu": self.cpu,
            "fifo_priority": self.fifo_priority,
            "memory_locked": self.memory_locked,
            "refused": list(self.refused),
        }


def _last_cpu() -> int | None:
    try:
        cpus = sorted(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return None
    return cpus[-1] if cpus else None


def _memlock_unlimited() -> bool:
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_MEMLOCK)
    except (ImportError, OSError, ValueError, AttributeError):
        return False
    return bool(soft == resource.RLIM_INFINITY)


def request_realtime(
    cpu: int | None = None, priority: int = DEFAULT_PRIORITY, lock_memory: bool = True
) -> RealtimeStatus:
    """Ask for a fixed CPU, ``SCHED_FIFO`` at ``priority`` and locked memory.

    Parameters
    ----------
    cpu : the CPU to pin the process to (default: the last one it may run on; a
        controller simulator or other work can take the others).
    priority : ``SCHED_FIFO`` priority, 1..99.
    lock_memory : also ``mlockall(MCL_CURRENT | MCL_FUTURE)``.

    Returns
    -------
    RealtimeStatus
        Never raises for a refusal: each is a line of ``refused``.
    """
    st = RealtimeStatus()
    if not 1 <= int(priority) <= 99:
        raise ValueError(f"realtime priority must be 1..99, got {priority}")
    target = _last_cpu() if cpu is None else int(cpu)
    if target is None:
        st.refused.append("CPU affinity: not available on this system")
    else:
        try:
            os.sched_setaffinity(0, {target})
            st.cpu = target
        except (AttributeError, OSError, ValueError) as exc:
            st.refused.append(f"CPU affinity {target}: {exc}")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
        st.fifo_priority = int(priority)
    except (AttributeError, OSError) as exc:
        st.refused.append(f"SCHED_FIFO: {exc}")
    if lock_memory and not _memlock_unlimited():
        # MCL_FUTURE under a finite limit would make later allocations fail
        st.refused.append("mlockall: RLIMIT_MEMLOCK is not unlimited")
    elif lock_memory:
        name = ctypes.util.find_library("c")
        try:
            libc = ctypes.CDLL(name, use_errno=True)
            if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) == 0:
                st.memory_locked = True
            else:
                st.refused.append(f"mlockall: {os.strerror(ctypes.get_errno())}")
        except (OSError, AttributeError, TypeError) as exc:
            st.refused.append(f"mlockall: {exc}")
    return st


def release_realtime() -> None:
    """Back to ordinary scheduling (``SCHED_OTHER``) and every CPU; memory unlocked.
    For a process that asked for real time for a part of its life (the benchmark)."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (AttributeError, OSError):
        pass
    try:
        os.sched_setaffinity(0, range(os.cpu_count() or 1))
    except (AttributeError, OSError):
        pass
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
        libc.munlockall()
    except (OSError, AttributeError, TypeError):
        pass

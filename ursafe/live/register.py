"""The register reaction: a collision written into an RTDE input register.

``ursafe monitor --on-collision-register N`` sets up an RTDE *input* recipe at each
connection (``I`` setup before ``S`` start, UR's RTDE guide) and writes, through data
packages (``U`` with the input recipe's id), one general-purpose input register that a
thread of the running PolyScope program reads (``read_input_boolean_register(N)`` or
``read_input_integer_register(N)``) to stop, retract or slow down.

**Which RTDE variable** (UR's names and ranges):

=========================  ===========================================  ============
``--register-kind``, ``N`` RTDE input variable                          set / reset
=========================  ===========================================  ============
``bit``, 64..127           ``input_bit_register_N`` (BOOL)              true / false
``bit``, 0..31             ``input_bit_registers0_to_31`` (UINT32)      bit N set / 0
``bit``, 32..63            ``input_bit_registers32_to_63`` (UINT32)     bit N-32 / 0
``int``, 0..47             ``input_int_register_N`` (INT32)             code / 0
=========================  ===========================================  ============

Boolean registers 0..63 exist on RTDE only as two 32-bit words: the monitor writes the
whole word (the word's other 31 bits are written 0), and UR reserves that range (and
integer registers 0..23) for the fieldbus / PLC interfaces: on a cell that uses them
the controller answers ``IN_USE`` and the monitor stops (exit 4). Registers 64..127
(bits) and 24..47 (integers) are the ones UR leaves to external RTDE clients.

**The code** (``int``): the first joint (1..6) out of band at the sample where the
collision was declared (:attr:`~ursafe.live.events.Onset.joints`); 0 means no
collision.

**The rule** (:class:`RegisterReaction`), on the controller's clock (its time stamps,
not the PC's): the register is **set** at the sample where a collision is declared
(each later declaration writes again: the int register then holds the latest code);
it is **reset** at the first sample whose time stamp is at least ``hold`` seconds after
the sample at which the last open event closed (``merge_gap`` after its last sample out
of band, the monitor's ``event`` line); a collision declared during the hold keeps it
set and the hold starts again when that event closes. At every (re)connection the
register is written with its current state (0 at the start: a stale value from an
earlier run is cleared); when the session ends (Ctrl-C, ``--duration``,
``--idle-exit``) it is reset. While the stream is lost nothing can be written: the
controller keeps what it last received.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from ursafe.errors import InputError

__all__ = ["KINDS", "RegisterReaction", "register_variable"]

#: ``--register-kind`` values.
KINDS = ("bit", "int")


def register_variable(n: int, kind: str = "bit") -> tuple[str, str]:
    """``(RTDE input variable, RTDE type)`` of register ``n`` of ``kind`` (module
    docstring's table).

    Raises
    ------
    InputError
        ``n`` outside 0..127 (bit) / 0..47 (int), or an unknown kind.
    """
    if kind == "bit":
        if 64 <= n <= 127:
            return f"input_bit_register_{n}", "BOOL"
        if 0 <= n <= 31:
            return "input_bit_registers0_to_31", "UINT32"
        if 32 <= n <= 63:
            return "input_bit_registers32_to_63", "UINT32"
        raise InputError(f"boolean input register {n}: RTDE has 0..127")
    if kind == "int":
        if 0 <= n <= 47:
            return f"input_int_register_{n}", "INT32"
        raise InputError(f"integer input register {n}: RTDE has 0..47")
    raise InputError(f"register kind {kind!r}: one of {', '.join(KINDS)}")


@dataclass
class RegisterReaction:
    """Sets and resets one input register by the rule of the module docstring.

    ``write(values) -> bool`` sends the input data package (a sequence per variable,
    here one); :meth:`bind` gives it once the source is known. ``on_write(record)``
    is told every write (``{"type": "register", "register", "value", "t", "why",
    "ok"}``), after the write.
    """

    n: int
    kind: str = "bit"
    hold: float = 1.0
    write: Callable[[list[tuple[Any, ...]]], bool] | None = None
    on_write: Callable[[dict[str, Any]], None] | None = None
    #: every write: ``(t, value, why, ok)`` (``t``: the controller time stamp, None at
    #: a connection before any sample)
    log: list[tuple[float | None, int, str, bool]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.name, self.rtde_type = register_variable(self.n, self.kind)
        if not self.hold >= 0:
            raise InputError(f"register hold {self.hold!r}: must be >= 0 s")
        self.value = 0  # what the controller was last told
        self._open = 0  # collisions declared and not closed yet
        self._closing = False  # the last open event closed: the hold starts at this sample
        self._reset_at: float | None = None  # controller time at which it is reset
        self._t: float | None = None  # the time stamp of the latest sample

    @property
    def variables(self) -> list[str]:
        """The input recipe's variables."""
        return [self.name]

    def set_value(self, onset: Any) -> int:
        """The value written for a declared collision."""
        if self.kind == "int":
            return int(onset.joints[0]) if onset.joints else int(onset.peak_joint)
        if self.rtde_type == "BOOL":
            return 1
        return 1 << (self.n % 32)

    def _write(self, value: int, why: str, t: float | None) -> None:
        ok = False
        if self.write is not None:
            v: Any = bool(value) if self.rtde_type == "BOOL" else int(value)
            ok = bool(self.write([(v,)]))
        self.value = value
        self.log.append((t, value, why, ok))
        if self.on_write is not None:
            self.on_write(
                {
                    "type": "register",
                    "register": self.name,
                    "value": value,
                    "t": t,
                    "why": why,
                    "ok": ok,
                }
            )

    # ---------------------------------------------------------------- the loop's calls
    def connected(self) -> None:
        """A (re)connection: the controller is told the current state."""
        self._write(self.value, "connected", self._t)

    def onset(self, onset: Any) -> None:
        """A collision declared at ``onset.t``: set (at once, before anything else)."""
        self._open += 1
        self._closing = False
        self._reset_at = None
        self._t = float(onset.t)
        self._write(self.set_value(onset), "collision", self._t)

    def closed(self, event: Any) -> None:  # noqa: ARG002 - the rule needs only the count
        """An event closed: when none is open any more, the hold starts at this sample
        (:meth:`sample`)."""
        self._open = max(0, self._open - 1)
        if self._open == 0 and self.value != 0:
            self._closing = True

    def sample(self, t: float) -> None:
        """After each sample's decision: start the hold, or reset when it is over."""
        self._t = t
        if self._closing:
            self._closing = False
            self._reset_at = t + self.hold
        if self._reset_at is not None and t >= self._reset_at - 1e-9:
            self._reset_at = None
            self._write(0, "reset", t)

    def end(self) -> None:
        """The session ends: reset (a monitor that stopped must not leave a collision)."""
        if self.value != 0:
            self._write(0, "end", self._t)

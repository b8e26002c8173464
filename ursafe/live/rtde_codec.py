"""The RTDE codec: packets, recipe types and data packages, one module for both ends.

ursafe's RTDE client (:mod:`ursafe.live.rtde_socket`) and the fake controller
(:mod:`ursafe.testing.fake_rtde`) read and write RTDE through these functions, so the
two cannot disagree on a type's layout. The protocol is UR's "Real-Time Data Exchange
(RTDE) Guide", protocol version 2: every packet is a big-endian header ``uint16 size``
(header included) + ``uint8 type``, then the payload; a data package (``U``) is
``uint8 recipe id`` + the recipe's values, big-endian, in the recipe's order.

The types a recipe can hold (:data:`TYPES`) are those the guide documents for output
and input variables alike (the ``STRING`` of text messages is never in a recipe):

=================  ==========  =====================================================
RTDE type          struct      values
=================  ==========  =====================================================
``BOOL``           ``?``       1 (0 or 1)
``UINT8``          ``B``       1
``UINT32``         ``I``       1
``UINT64``         ``Q``       1
``INT32``          ``i``       1
``DOUBLE``         ``d``       1
``VECTOR3D``       ``3d``      3
``VECTOR6D``       ``6d``      6
``VECTOR6INT32``   ``6i``      6
``VECTOR6UINT32``  ``6I``      6
=================  ==========  =====================================================

A setup reply names ``NOT_FOUND`` for a variable the controller does not have (and,
for an input, ``IN_USE`` for one another client writes): neither is in :data:`TYPES`.
Output (``O``) and input (``I``) setup replies have the same form, so
:func:`parse_setup`, :func:`encode_data` and :func:`decode_data` serve both
directions.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

__all__ = [
    "HEADER",
    "PROTOCOL_VERSION",
    "TYPES",
    "Recipe",
    "RTDEProtocolError",
    "count",
    "data_struct",
    "decode_data",
    "encode_data",
    "is_float",
    "pack_packet",
    "parse_setup",
    "setup_types",
    "split_packet",
    "zeros",
]

#: The RTDE protocol version spoken (the RTDE Guide's version 2).
PROTOCOL_VERSION = 2

#: The packet header: ``uint16 size`` (header included) + ``uint8 type``.
HEADER = struct.Struct(">HB")

#: RTDE type name -> struct format of its values (big-endian, no byte-order prefix).
TYPES: dict[str, str] = {
    "BOOL": "?",
    "UINT8": "B",
    "UINT32": "I",
    "UINT64": "Q",
    "INT32": "i",
    "DOUBLE": "d",
    "VECTOR3D": "3d",
    "VECTOR6D": "6d",
    "VECTOR6INT32": "6i",
    "VECTOR6UINT32": "6I",
}


class RTDEProtocolError(ConnectionError):
    """The peer sent something that is not RTDE protocol version 2: the connection
    cannot be trusted any more."""


def count(rtde_type: str) -> int:
    """How many values a variable of ``rtde_type`` holds (1, 3 or 6)."""
    f = TYPES[rtde_type]
    return int(f[:-1]) if len(f) > 1 else 1


def is_float(rtde_type: str) -> bool:
    """Whether ``rtde_type`` holds doubles (else integers or booleans)."""
    return TYPES[rtde_type].endswith("d")


def zeros(rtde_type: str) -> tuple[Any, ...]:
    """The zero value of ``rtde_type`` (``0.0`` for doubles, ``0`` otherwise)."""
    return ((0.0,) if is_float(rtde_type) else (0,)) * count(rtde_type)


def pack_packet(kind: bytes, payload: bytes = b"") -> bytes:
    """One packet: the header (size, type) and ``payload``."""
    return HEADER.pack(HEADER.size + len(payload), kind[0]) + payload


def split_packet(buf: bytes) -> tuple[tuple[bytes, bytes] | None, bytes]:
    """``((type, body), rest)`` for the first complete packet of ``buf``, or
    ``(None, buf)`` while it is incomplete.

    Raises
    ------
    RTDEProtocolError
        The size field is below 3 (no packet is that short; reading on would loop).
    """
    if len(buf) < HEADER.size:
        return None, buf
    size, kind = HEADER.unpack(buf[: HEADER.size])
    if size < HEADER.size:
        raise RTDEProtocolError(f"packet size field {size} < 3 (type {kind})")
    if len(buf) < size:
        return None, buf
    return (bytes([kind]), bytes(buf[HEADER.size : size])), bytes(buf[size:])


@dataclass(frozen=True)
class Recipe:
    """A recipe as the controller set it up: its id, the struct of its data package
    (recipe id included), and per variable its name, offset and count in the unpacked
    values (after the id)."""

    recipe_id: int
    struct: struct.Struct
    slices: tuple[tuple[str, int, int], ...]
    types: tuple[str, ...]


def data_struct(types: Sequence[str]) -> struct.Struct:
    """The struct of a data package of ``types`` (uint8 recipe id + the values).

    Raises
    ------
    KeyError
        A type that is not in :data:`TYPES` (e.g. ``NOT_FOUND``).
    """
    return struct.Struct(">B" + "".join(TYPES[t] for t in types))


def setup_types(body: bytes, n: int) -> list[str]:
    """The types of a setup reply (``O`` or ``I``: uint8 recipe id + the types,
    comma-separated) for ``n`` variables, as the reply names them (``NOT_FOUND``
    included).

    Raises
    ------
    RTDEProtocolError
        Empty, not ASCII, or another number of types than ``n``.
    """
    if len(body) < 1:
        raise RTDEProtocolError("empty output setup reply")
    try:
        types = body[1:].decode("ascii").split(",")
    except UnicodeDecodeError:
        raise RTDEProtocolError("output setup reply is not ASCII") from None
    if len(types) != n:
        raise RTDEProtocolError(f"output setup reply lists {len(types)} types for {n} variables")
    return types


def parse_setup(body: bytes, variables: Sequence[str]) -> Recipe:
    """The recipe of a setup reply (``O`` or ``I``: uint8 recipe id + the types,
    comma-separated) for ``variables``.

    Raises
    ------
    RTDEProtocolError
        Empty, not ASCII, or another number of types than variables.
    ConnectionError
        A variable the controller does not have (``NOT_FOUND``, ``IN_USE``, or a type
        not in :data:`TYPES`).
    """
    types = setup_types(body, len(variables))
    bad = [n for n, t in zip(variables, types, strict=True) if t not in TYPES]
    if bad:
        raise ConnectionError(f"variables not available: {bad}")
    slices, pos = [], 0
    for n, t in zip(variables, types, strict=True):
        k = count(t)
        slices.append((n, pos, k))
        pos += k
    return Recipe(body[0], data_struct(types), tuple(slices), tuple(types))


def encode_data(st: struct.Struct, recipe_id: int, values: Sequence[Sequence[Any]]) -> bytes:
    """The body of a data package (``U``): ``recipe_id`` and each variable's values
    (a sequence per variable, in the recipe's order) packed by ``st``
    (:func:`data_struct`)."""
    flat = [x for v in values for x in v]
    return st.pack(recipe_id, *flat)


def decode_data(body: bytes, recipe: Recipe) -> dict[str, tuple[Any, ...]]:
    """The values of a data package (``U`` body: uint8 recipe id + the values).

    Raises
    ------
    RTDEProtocolError
        Its length or recipe id is not the recipe's.
    """
    if len(body) != recipe.struct.size:
        raise RTDEProtocolError(
            f"data package of {len(body)} bytes, the recipe has {recipe.struct.size}"
        )
    vals = recipe.struct.unpack(body)
    if vals[0] != recipe.recipe_id:
        raise RTDEProtocolError(f"data package of recipe {vals[0]}, set up {recipe.recipe_id}")
    vals = vals[1:]
    return {n: vals[p : p + k] for n, p, k in recipe.slices}

"""Generic code generation: SymPy expressions -> plain NumPy / plain-float Python.

Nothing here knows about a particular robot. Each generated function takes the
joint-space inputs as rows (``q[i]`` is joint i), so the same source serves

* the **batch** flavour, where ``q`` is a (n, N) array and every operation is one
  vectorised NumPy call over the N samples (no Python loop over samples), and
* the **scalar** flavour, where ``q`` is a sequence of n floats and every
  operation is a plain float operation (the fast path for streaming observers:
  a NumPy call per operation would cost ~1 us each).

Common subexpressions are extracted with :func:`sympy.cse` per function.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import sympy as sp
from sympy.printing.str import StrPrinter


class _Printer(StrPrinter):
    def _print_Pow(self, expr: sp.Pow, rational: bool = False) -> str:  # noqa: ARG002
        b, e = expr.as_base_exp()
        if e == 2:
            return f"{self.parenthesize(b, 100)}*{self.parenthesize(b, 100)}"
        if e == -1:
            return f"1.0/{self.parenthesize(b, 100)}"
        return super()._print_Pow(expr)

    def _print_Float(self, expr: sp.Float) -> str:
        return repr(float(expr))

    def _print_Rational(self, expr: sp.Rational) -> str:
        return repr(float(expr))

    def _print_Integer(self, expr: sp.Integer) -> str:
        return str(int(expr))


_PRINTER = _Printer()

_SYMBOL_RE = re.compile(r"^(s|c|qd|qdd|sg|p)(\d+)$")


@dataclass
class Function:
    """One function to generate.

    ``outputs`` are (target, expression) pairs; in the batch flavour ``target`` is
    the index into the output buffer (e.g. ``"3, 1"``), in the scalar flavour the
    outputs are returned as a flat list in the given order.
    """

    name: str
    args: list[str]  # subset of "q", "qd", "qdd", "sg", "P"
    outputs: list[tuple[str, sp.Expr]]
    doc: str


def _prologue(symbols: set[sp.Symbol], batch: bool) -> list[str]:
    lines = []
    sin = "np.sin" if batch else "sin"
    cos = "np.cos" if batch else "cos"

    def key(s: sp.Symbol) -> tuple[str, int]:
        m = _SYMBOL_RE.match(s.name)
        assert m, s.name
        return m.group(1), int(m.group(2))

    for s in sorted(symbols, key=key):
        kind, idx = key(s)
        if kind == "s":
            lines.append(f"s{idx} = {sin}(q[{idx}])")
        elif kind == "c":
            lines.append(f"c{idx} = {cos}(q[{idx}])")
        elif kind == "p":
            lines.append(f"p{idx} = P[{idx}]")
        else:
            lines.append(f"{kind}{idx} = {kind}[{idx}]")
    return lines


def emit(fn: Function, batch: bool) -> str:
    """Source text of one generated function (batch or scalar flavour)."""
    exprs = [e for _, e in fn.outputs]
    reps, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("x"), order="canonical")
    free: set[sp.Symbol] = set()
    for e in exprs:
        free |= e.free_symbols
    args = ", ".join(fn.args + (["out"] if batch else []))
    lines = [f"def {fn.name}({args}):", f'    """{fn.doc}"""']
    body = _prologue(free, batch)
    for sym, e in reps:
        body.append(f"{sym} = {_PRINTER.doprint(e)}")
    if batch:
        for (target, _), e in zip(fn.outputs, reduced, strict=True):
            body.append(f"out[{target}] = {_PRINTER.doprint(e)}")
        body.append("return out")
    else:
        items = ", ".join(_PRINTER.doprint(e) for e in reduced)
        body.append(f"return [{items}]")
    lines += ["    " + b for b in body]
    return "\n".join(lines) + "\n"


def module_source(header: str, functions: list[Function], constants: str = "") -> str:
    """A whole generated module: header, imports, constants, batch and scalar functions."""
    parts = [
        header.rstrip() + "\n",
        "from math import cos, sin\n\nimport numpy as np\n",
        constants,
    ]
    for fn in functions:
        parts.append("\n" + emit(fn, batch=True))
        scalar = Function(fn.name + "_1", fn.args, fn.outputs, fn.doc + " (one sample, floats)")
        parts.append("\n" + emit(scalar, batch=False))
    return "\n".join(parts)

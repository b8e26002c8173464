"""Generic code generation: SymPy expressions -> plain NumPy / plain-float Python.

Nothing here knows about a particular robot. Each generated function takes the
joint-space inputs as rows (``q[i]`` is joint i), so the same source serves

* the **batch** flavour, where ``q`` is a (n, N) array and every operation is one
  vectorised NumPy call over the N samples (no Python loop over samples), and
* the **scalar** flavour, where ``q`` is a sequence of n floats and every
  operation is a plain float operation (the fast path for streaming observers:
  a NumPy call per operation would cost ~1 us each).

Common subexpressions are extracted with :func:`sympy.cse` per function.

The batch flavour is written as three-address code: every NumPy operation writes
its result in place (``np.multiply(a, b, out=w3)``) into rows of one work array,
reused as soon as a value is dead, instead of allocating a temporary per
operation. Scalar subexpressions (products and sums of parameters only) stay plain
Python floats. Each batch function takes an optional ``work`` array of shape
``(f.nbuf, N)`` (``f.nbuf`` is set on the function) so a caller that processes a
long log in chunks allocates it once.

The scalar flavour is the same program on floats, its temporaries inlined back
into expressions parenthesised in the program's order: one sample computed by
the scalar kernel and by the batch kernel rounds identically (a streaming
observer and the batch replay of the same log see bit-identical model terms).
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from ursafe.model.three_address import _PRINTER, _InPlace, _key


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


def emit(fn: Function, batch: bool) -> str:
    """Source text of one generated function (batch or scalar flavour)."""
    return emit_pair(fn, fn.name, fn.doc)[0 if batch else 1]


def emit_pair(fn: Function, scalar_name: str, scalar_doc: str) -> tuple[str, str]:
    """(batch, scalar) source of ``fn`` from one CSE and one three-address program.

    The scalar flavour is that program on floats, so streaming (scalar) and batch
    kernels round identically, operation for operation.
    """
    exprs = [e for _, e in fn.outputs]
    reps, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("x"), order="canonical")
    prog = _InPlace(fn, reps, reduced)
    return prog.source(), prog.scalar_source(scalar_name, scalar_doc)


# --------------------------------------------------------------------------------------
# kernels of one straight-line program, parameter-only values hoisted
# --------------------------------------------------------------------------------------
@dataclass
class Family:
    """Kernels whose outputs are written over one straight-line program.

    ``program`` is a list of ``(symbol, expression)`` in dependency order (e.g. a
    recursion over the links, :func:`ursafe.model.symbolic.derive_recursive`); the
    ``functions``' outputs are expressions of the inputs, the parameters ``params``
    and the program's symbols. Every value that depends on the parameters only is
    computed once per parameter vector by ``<consts>(P)``, which returns the tuple
    ``K`` the kernels take in place of ``P`` (their ``args`` name it ``"K"``): a
    streaming kernel then does only the arithmetic that depends on the sample.
    """

    consts: str
    consts_doc: str
    program: list[tuple[sp.Symbol, sp.Expr]]
    params: tuple[sp.Symbol, ...]
    functions: list[Function]


def _live(
    defs: dict[sp.Symbol, sp.Expr], roots: list[sp.Expr], order: dict[sp.Symbol, int]
) -> set[sp.Symbol]:
    """The program symbols the ``roots`` depend on."""
    live: set[sp.Symbol] = set()
    stack = [x for e in roots for x in e.free_symbols if x in defs]
    while stack:
        x = stack.pop()
        if x not in live:
            live.add(x)
            stack += [t for t in defs[x].free_symbols if t in defs]
    return live


class _Hoisted:
    """A family's program split into parameter-only values (K) and per-sample ones.

    A per-sample expression's parameter-only parts are grouped into one constant
    (``k + x`` for ``p5 + 0.2 p7 + x``, ``k x`` for ``0.6 p5 x``), so that each costs
    one operation per sample.
    """

    def __init__(self, fam: Family) -> None:
        self.defs = dict(fam.program)
        self.order = {x: i for i, (x, _) in enumerate(fam.program)}
        roots = [e for fn in fam.functions for _, e in fn.outputs]
        live = _live(self.defs, roots, self.order)
        self.const: set[sp.Symbol] = set(fam.params)
        self.const_defs: list[tuple[sp.Symbol, sp.Expr]] = []
        self.var_defs: dict[sp.Symbol, sp.Expr] = {}
        self._new: list[tuple[sp.Symbol, sp.Expr]] = []
        self._names: dict[sp.Expr, sp.Symbol] = {}
        for x, e in fam.program:
            if x not in live:
                continue
            if e.free_symbols <= self.const:
                self.const.add(x)
                self.const_defs.append((x, e))
            else:
                e = self._group(e)
                self.const_defs += self._new
                self._new = []
                self.var_defs[x] = e
        self.outputs = []
        for fn in fam.functions:
            outs = [(t, self._group(e)) for t, e in fn.outputs]
            self.const_defs += self._new
            self._new = []
            self.outputs.append(outs)
        # K: the constants the per-sample code reads, in order of first use
        used: dict[sp.Symbol, None] = {}
        for e in [*self.var_defs.values(), *(e for outs in self.outputs for _, e in outs)]:
            for x in sorted(e.free_symbols & self.const, key=self._rank):
                used[x] = None
        self.k_of = {x: sp.Symbol(f"k{i}", real=True) for i, x in enumerate(used)}

    def _rank(self, x: sp.Symbol) -> tuple[int, str]:
        return (self.order.get(x, -1), x.name)

    def _is_const(self, e: sp.Expr) -> bool:
        return bool(e.is_Number) or e.free_symbols <= self.const

    def _hoist(self, e: sp.Expr) -> sp.Expr:
        if e in self._names:
            return self._names[e]
        x = sp.Symbol(f"h{len(self._names)}", real=True)
        self._names[e] = x
        self._new.append((x, e))
        self.const.add(x)
        return x

    def _group(self, e: sp.Expr) -> sp.Expr:
        if e.is_Atom or self._is_const(e):
            return e
        if e.is_Add:
            cs = [a for a in e.args if self._is_const(a)]
            vs = [self._group(a) for a in e.args if not self._is_const(a)]
            if len(cs) > 1 or (cs and not cs[0].is_Atom):
                cs = [self._hoist(sp.Add(*cs))]
            return sp.Add(*cs, *vs)
        if e.is_Mul:
            c = sp.Mul(*[a for a in e.args if self._is_const(a)])
            vs = [self._group(a) for a in e.args if not self._is_const(a)]
            if not (c.is_Number or c.is_Atom):  # e.g. 0.6 p5 or -p5: one constant
                c = self._hoist(c)
            return sp.Mul(c, *vs)
        return e.func(*[self._group(a) for a in e.args])

    def consts_source(self, fam: Family) -> str:
        """``<consts>(P)``: the constants K from the parameter vector (plain floats)."""
        defs = dict(self.const_defs)
        need = _live(defs, list(self.k_of), self.order)
        need |= {x for x in self.k_of if x in defs}
        params = sorted(
            {x for x in self.k_of if x not in defs}
            | {t for x in need for t in defs[x].free_symbols if t not in defs},
            key=_key,
        )
        idx = {_key(x)[1] for x in params}
        n_params = len(fam.params)
        body = []
        if idx:
            names = [f"p{i}" if i in idx else "_" for i in range(n_params)]
            body.append(f"{', '.join(names)}, = P")
        for x, e in self.const_defs:
            if x in need:
                body.append(f"{x.name} = {_PRINTER.doprint(e)}")
        body.append(f"return ({''.join(x.name + ', ' for x in self.k_of)})")
        lines = [f"def {fam.consts}(P):", f'    """{fam.consts_doc}"""']
        lines += ["    " + b for b in body]
        lines.append(f"{fam.consts}.size = {len(self.k_of)}")
        return "\n".join(lines) + "\n"

    def program(
        self, outputs: list[tuple[str, sp.Expr]]
    ) -> tuple[list[tuple[sp.Symbol, sp.Expr]], list[sp.Expr], set[sp.Symbol]]:
        """(statements, outputs, inputs) of one kernel: its part of the program, one CSE
        over it, in dependency order, the symbols renamed x0, x1, ... and k0, k1, ..."""
        live = _live(self.var_defs, [e for _, e in outputs], self.order)
        var = [(x, self.var_defs[x]) for x in sorted(live, key=self._rank)]
        exprs = [e for _, e in var] + [e for _, e in outputs]
        reps, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("y"), order="none")
        defs = dict(reps) | dict(zip([x for x, _ in var], reduced[: len(var)], strict=True))
        rank = {x: i for i, (x, _) in enumerate(reps)}
        rank |= {x: len(reps) + i for i, (x, _) in enumerate(var)}
        done: set[sp.Symbol] = set()
        stmts: list[tuple[sp.Symbol, sp.Expr]] = []

        def visit(x: sp.Symbol) -> None:
            if x in done or x not in defs:
                return
            done.add(x)
            for t in sorted(defs[x].free_symbols & defs.keys(), key=rank.__getitem__):
                visit(t)
            stmts.append((x, defs[x]))

        outs = reduced[len(var) :]
        for e in outs:
            for t in sorted(e.free_symbols & defs.keys(), key=rank.__getitem__):
                visit(t)
        names = {x: sp.Symbol(f"x{i}", real=True) for i, (x, _) in enumerate(stmts)}
        names |= self.k_of
        stmts = [(names[x], e.xreplace(names)) for x, e in stmts]
        outs = [e.xreplace(names) for e in outs]
        free: set[sp.Symbol] = set()
        for e in [*(e for _, e in stmts), *outs]:
            free |= e.free_symbols
        return stmts, outs, free - {x for x, _ in stmts}


def family_source(fam: Family) -> list[str]:
    """The consts function, then each kernel's batch and scalar flavours."""
    hoisted = _Hoisted(fam)
    parts = [hoisted.consts_source(fam)]
    for fn, outs in zip(fam.functions, hoisted.outputs, strict=True):
        stmts, reduced, inputs = hoisted.program(outs)
        prog = _InPlace(fn, stmts, reduced, inputs=inputs, n_consts=len(hoisted.k_of), compact=True)
        parts += [
            prog.source(),
            prog.scalar_source(fn.name + "_1", fn.doc + " (one sample, floats)"),
        ]
    return parts


def module_source(
    header: str,
    functions: list[Function],
    constants: str = "",
    families: list[Family] | None = None,
) -> str:
    """A whole generated module: header, imports, constants, batch and scalar functions."""
    parts = [
        header.rstrip() + "\n",
        "from math import cos, sin\n\nimport numpy as np\n",
        constants,
    ]
    for fn in functions:
        batch, scalar = emit_pair(fn, fn.name + "_1", fn.doc + " (one sample, floats)")
        parts += ["\n" + batch, "\n" + scalar]
    for fam in families or []:
        parts += ["\n" + src for src in family_source(fam)]
    return "\n".join(parts)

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

import re
from dataclasses import dataclass

import sympy as sp
from sympy.printing.str import StrPrinter


class _Printer(StrPrinter):
    def _print_Pow(self, expr: sp.Pow, rational: bool = False) -> str:  # noqa: ARG002
        b, e = expr.as_base_exp()
        if e == 2:  # parenthesised: a square may stand in a product or a quotient
            return f"({self.parenthesize(b, 100)}*{self.parenthesize(b, 100)})"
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

_SYMBOL_RE = re.compile(r"^(s|c|qd|qdd|sg|p|k)(\d+)$")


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


def _key(s: sp.Symbol) -> tuple[str, int]:
    m = _SYMBOL_RE.match(s.name)
    assert m, s.name
    return m.group(1), int(m.group(2))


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


class _InPlace:
    """Batch flavour as in-place three-address code over a pool of work rows."""

    def __init__(
        self,
        fn: Function,
        reps: list[tuple[sp.Symbol, sp.Expr]],
        reduced: list[sp.Expr],
        inputs: set[sp.Symbol] | None = None,
        n_consts: int = 0,
        compact: bool = False,
    ) -> None:
        self.fn = fn
        self.reps = reps
        self.reduced = reduced
        self.free_rows: list[str] = []
        self.n_rows = 0
        self.body: list[str] = []
        self._src: str | None = None
        free: set[sp.Symbol] = set()
        if inputs is None:
            for e in [e for _, e in fn.outputs]:
                free |= e.free_symbols
        else:
            free = set(inputs)
        self.inputs = sorted(free, key=_key)
        #: length of the constants tuple K (hoisted kernels), unpacked in one statement
        self.n_consts = n_consts
        #: scalar flavour: single-use values inlined, the outputs in the returned list
        #: (fewer local variables: CPython's operations on locals past the 256th are slower)
        self.compact = compact
        # values that vary over the samples (everything but the parameters P, constants K)
        self.arrays = {s for s in free if _key(s)[0] not in ("p", "k")}

    # ----- work rows ------------------------------------------------------
    def alloc(self) -> str:
        if self.free_rows:
            return self.free_rows.pop()
        self.n_rows += 1
        return f"w{self.n_rows - 1}"

    def release(self, row: str) -> None:
        self.free_rows.append(row)

    def scalar(self, e: sp.Expr) -> bool:
        return not (e.free_symbols & self.arrays)

    def op(self, fn: str, *args: str) -> None:
        *ins, out = args
        self.body.append(f"np.{fn}({', '.join(ins)}, out={out})")

    # ----- expressions ----------------------------------------------------
    def value(self, e: sp.Expr, dest: str | None = None) -> tuple[str, bool]:
        """Emit code for the array expression ``e``: (name holding it, owned temp?)."""
        if e.is_Symbol:
            if dest is None:
                return e.name, False
            self.body.append(f"np.copyto({dest}, {e.name})")
            return dest, True
        if e.is_Pow:
            return self._pow(e, dest)
        if e.is_Mul:
            return self._mul(e, dest)
        if e.is_Add:
            return self._add(e, dest)
        raise NotImplementedError(f"cannot generate in-place code for {type(e).__name__}")

    def _target(self, dest: str | None, vals: list[tuple[str, bool]]) -> str:
        if dest is not None:
            return dest
        for v, own in vals:
            if own:
                return v
        return self.alloc()

    def _done(self, t: str, vals: list[tuple[str, bool]]) -> None:
        for v, own in vals:
            if own and v != t:
                self.release(v)

    def _pow(self, e: sp.Pow, dest: str | None) -> tuple[str, bool]:
        b, x = e.as_base_exp()
        v = self.value(b)
        t = self._target(dest, [v])
        if x == 2:
            self.op("multiply", v[0], v[0], t)
        elif x == -1:
            self.op("divide", "1.0", v[0], t)
        else:
            self.op("power", v[0], _PRINTER.doprint(x), t)
        self._done(t, [v])
        return t, True

    def _mul(self, e: sp.Mul, dest: str | None) -> tuple[str, bool]:
        coef = sp.Mul(*[f for f in e.args if self.scalar(f)])
        vals = [self.value(f) for f in e.args if not self.scalar(f)]
        t = self._target(dest, vals)
        if len(vals) == 1:
            if coef == -1:
                self.op("negative", vals[0][0], t)
            else:
                self.op("multiply", vals[0][0], _PRINTER.doprint(coef), t)
        else:
            names = [v for v, _ in vals]
            if t in names:  # the target holds a factor: consume it first
                names.remove(t)
                names.insert(0, t)
            self.op("multiply", names[0], names[1], t)
            for v in names[2:]:
                self.op("multiply", t, v, t)
            if coef == -1:
                self.op("negative", t, t)
            elif coef != 1:
                self.op("multiply", t, _PRINTER.doprint(coef), t)
        self._done(t, vals)
        return t, True

    def _add(self, e: sp.Add, dest: str | None) -> tuple[str, bool]:
        const = [a for a in e.args if self.scalar(a)]
        terms = []
        for a in e.args:
            if not self.scalar(a):
                c, r = a.as_coeff_Mul()
                terms.append((-1, r) if c == -1 else (1, a))
        terms.sort(key=lambda st: st[0] < 0)  # a positive term first when there is one
        sign0, e0 = terms[0]
        v0 = self.value(e0 if sign0 > 0 else -e0)
        rest = terms[1:]
        if dest is None and v0[1]:
            t = v0[0]
        elif rest:
            sign1, e1 = rest.pop(0)
            v1 = self.value(e1)
            t = self._target(dest, [v0, v1])
            self.op("add" if sign1 > 0 else "subtract", v0[0], v1[0], t)
            self._done(t, [v0, v1])
        elif const:  # one term plus a constant: added straight into the target
            t = dest if dest is not None else self.alloc()
            self.op("add", v0[0], _PRINTER.doprint(sp.Add(*const)), t)
            self._done(t, [v0])
            return t, True
        else:
            t = dest if dest is not None else self.alloc()
            self.body.append(f"np.copyto({t}, {v0[0]})")
            self._done(t, [v0])
        for sign, ei in rest:
            v = self.value(ei)
            self.op("add" if sign > 0 else "subtract", t, v[0], t)
            self._done(t, [v])
        if const:
            self.op("add", t, _PRINTER.doprint(sp.Add(*const)), t)
        return t, True

    # ----- the function ---------------------------------------------------
    def source(self) -> str:
        if self._src is None:
            self._src = self._build()
        return self._src

    def _build(self) -> str:
        fn = self.fn
        pro = []
        consts = {idx for kind, idx in map(_key, self.inputs) if kind == "k"}
        if consts:
            ks = [f"k{i}" if i in consts else "_" for i in range(self.n_consts)]
            pro.append(f"{', '.join(ks)}, = K")
        for s in self.inputs:
            kind, idx = _key(s)
            if kind in ("s", "c"):
                f = "sin" if kind == "s" else "cos"
                pro.append(f"{s.name} = np.{f}(q[{idx}], out={self.alloc()})")
            elif kind != "k":
                pro.append(f"{s.name} = {'P' if kind == 'p' else kind}[{idx}]")
        stmts = [(sym, e) for sym, e in self.reps]
        stmts += [(target, e) for (target, _), e in zip(fn.outputs, self.reduced, strict=True)]
        last: dict[sp.Symbol, int] = {}
        for i, (_, e) in enumerate(stmts):
            for s in e.free_symbols:
                last[s] = i
        rows: dict[sp.Symbol, str] = {}
        for i, (target, e) in enumerate(stmts):
            P = _PRINTER.doprint
            if isinstance(target, str):  # an output entry
                if self.scalar(e) or e.is_Symbol:
                    self.body.append(f"out[{target}] = {P(e)}")
                else:
                    self.body.append(f"o = out[{target}]")
                    self.value(e, dest="o")
            elif self.scalar(e):
                self.body.append(f"{target} = {P(e)}")
            else:
                v, own = self.value(e)
                if not own:
                    row = self.alloc()
                    self.body.append(f"np.copyto({row}, {v})")
                    v = row
                self.body.append(f"{target} = {v}")
                rows[target] = v
                self.arrays.add(target)
            for s in [s for s in rows if last.get(s) == i]:
                self.release(rows.pop(s))
        first = next(a for a in fn.args if a not in ("P", "K"))
        names = ", ".join(f"w{k}" for k in range(self.n_rows))
        lines = [
            f"def {fn.name}({', '.join(fn.args)}, out, work=None):",
            f'    """{fn.doc}"""',
        ]
        if self.n_rows:
            lines += [
                "    if work is None:",
                f"        work = np.empty(({self.n_rows}, {first}.shape[-1]))",
                f"    {names}, = work[:{self.n_rows}]",
            ]
        lines += ["    " + b for b in pro + self.body]
        lines.append("    return out")
        lines.append(f"{fn.name}.nbuf = {self.n_rows}")
        self._pro = pro
        return "\n".join(lines) + "\n"

    def scalar_source(self, name: str, doc: str) -> str:
        """The scalar flavour: the batch program's operations, in the same order, on floats.

        Temporaries are inlined back into expressions whose parenthesisation follows
        the batch program (left-to-right chains stay flat), so that a streaming step
        and the batch replay round identically while the scalar code stays as short as
        the nested form.
        """
        self.source()  # builds the program
        index = {t: i for i, (t, _) in enumerate(self.fn.outputs)}
        expr: dict[str, tuple[str, int]] = {}  # row or "o" -> (text, precedence)
        body: list[str] = []
        cur: list[int | None] = [None]

        def get(a: str) -> tuple[str, int]:
            if a in expr:
                return expr[a]
            return (a, _ATOM) if _SIMPLE.match(a) and not a.startswith("-") else (f"({a})", _ATOM)

        outs: dict[int, str] = {}
        uses: dict[str, int] = {}
        if self.compact:
            for line in self._pro + self.body:
                if not _ALIAS.match(line):
                    for x in _XNAME.findall(line):
                        uses[x] = uses.get(x, 0) + 1

        def output(i: int, text: str) -> None:
            if self.compact:
                outs[i] = text
            else:
                body.append(f"o{i} = {text}")

        def flush() -> None:
            if cur[0] is not None:
                output(cur[0], expr.pop("o")[0])
                cur[0] = None

        for line in self._pro + self.body:
            m = _TRIG.match(line)
            if m:
                body.append(f"{m.group(1)} = {m.group(2)}({m.group(3)})")
                continue
            m = _NP_OP.match(line)
            if m:
                fn, args = m.group(1), m.group(2).split(", ")
                if fn == "copyto":
                    expr[args[0]] = get(args[1])
                    continue
                out = args[-1][len("out=") :]
                expr[out] = _compose(fn, [get(a) for a in args[:-1]])
                continue
            m = _OUT_VIEW.match(line)
            if m:
                flush()
                cur[0] = index[m.group(1)]
                continue
            m = _OUT_SET.match(line)
            if m:
                flush()
                output(index[m.group(1)], get(m.group(2))[0] if self.compact else m.group(2))
                continue
            m = _ALIAS.match(line)
            if m and m.group(2) in expr:  # a CSE value computed in a row: name it
                if self.compact and uses.get(m.group(1), 0) <= 1:
                    expr[m.group(1)] = expr[m.group(2)]  # used once: inlined there
                    continue
                body.append(f"{m.group(1)} = {expr[m.group(2)][0]}")
                expr[m.group(2)] = (m.group(1), _ATOM)
                continue
            body.append(line)  # inputs, parameters, scalar subexpressions
        flush()
        if self.compact:
            items = ", ".join(outs[i] for i in range(len(self.fn.outputs)))
        else:
            items = ", ".join(f"o{i}" for i in range(len(self.fn.outputs)))
        lines = [f"def {name}({', '.join(self.fn.args)}):", f'    """{doc}"""']
        lines += ["    " + b for b in body]
        lines.append(f"    return [{items}]")
        return "\n".join(lines) + "\n"


_ADD, _MUL, _NEG, _POW, _ATOM = 1, 2, 3, 4, 5
_BINARY = {
    "add": ("+", _ADD),
    "subtract": ("-", _ADD),
    "multiply": ("*", _MUL),
    "divide": ("/", _MUL),
    "power": ("**", _POW),
}


def _compose(fn: str, ins: list[tuple[str, int]]) -> tuple[str, int]:
    """Text of ``fn(*ins)`` with the parentheses that keep the batch's evaluation order.

    Python evaluates ``a + b + c`` as ``(a + b) + c``: a left operand of the same
    level needs no parentheses; a right operand of the same level does.
    """

    def wrap(x: tuple[str, int], ok: bool) -> str:
        return x[0] if ok else f"({x[0]})"

    if fn == "negative":
        (a,) = ins
        return f"-{wrap(a, a[1] >= _POW)}", _NEG
    op, level = _BINARY[fn]
    a, b = ins
    if level == _POW:
        return f"{wrap(a, a[1] == _ATOM)} ** {wrap(b, b[1] == _ATOM)}", _POW
    left = wrap(a, a[1] >= level)
    right = wrap(b, b[1] > level)
    return f"{left} {op} {right}", level


_NP_OP = re.compile(r"^np\.(\w+)\((.*)\)$")
_TRIG = re.compile(r"^(\w+) = np\.(sin|cos)\((q\[\d+\]), out=\w+\)$")
_OUT_VIEW = re.compile(r"^o = out\[(.+)\]$")
_OUT_SET = re.compile(r"^out\[(.+?)\] = (.+)$")
_ALIAS = re.compile(r"^(x\d+) = (w\d+)$")
_SIMPLE = re.compile(r"^-?[\w.]+$")
_XNAME = re.compile(r"\bx\d+\b")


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

"""The three-address program behind :mod:`ursafe.model.codegen`: SymPy expressions
after CSE as in-place NumPy operations over a pool of work rows (the batch flavour)
and the same program on plain floats (the scalar flavour), parenthesised in the
program's order so that both round identically."""

from __future__ import annotations

import re
from typing import TYPE_CHECKING

import sympy as sp
from sympy.printing.str import StrPrinter

if TYPE_CHECKING:
    from ursafe.model.codegen import Function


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


def _key(s: sp.Symbol) -> tuple[str, int]:
    m = _SYMBOL_RE.match(s.name)
    assert m, s.name
    return m.group(1), int(m.group(2))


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

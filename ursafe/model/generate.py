"""Robot adapter: derive a URDF's model symbolically and write the generated module.

``generate_module_source(urdf)`` returns the full text of the generated NumPy
module for a URDF: the regressor Y(q, qd, qdd) (paper Eq. 2), M(q), p = M qd,
C^T(q, qd) qd, C(q, qd) qd, g(q) and friction, each in a batch and a scalar
flavour (see :mod:`ursafe.model.codegen`); and the observers' kernels
(``observer_terms``, ``observer_inertia``, ``observer_momentum``,
``observer_coriolis``): the same terms
from one program of recursions over the links
(:func:`~ursafe.model.symbolic.derive_recursive`), its parameter-only values computed
once per parameter vector by ``observer_constants(P)``. ``ursafe regressor`` writes it to
``ursafe/model/_generated_<name>.py``; a test regenerates it and compares the
text, so the committed code never drifts from its generator.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import sympy as sp

from ursafe.model.codegen import Family, Function, module_source
from ursafe.model.symbolic import (
    PARAMS_PER_LINK,
    derive_dynamics,
    derive_recursive,
    derive_regressor,
)
from ursafe.model.urdf import Chain, load_urdf

GENERATOR_VERSION = "5"
PACKAGE_MODEL_DIR = Path(__file__).resolve().parent


def generated_path(name: str) -> Path:
    """Where the committed generated module of robot ``name`` lives."""
    return PACKAGE_MODEL_DIR / f"_generated_{name}.py"


def _vector(name: str, args: list[str], exprs: Any, doc: str) -> Function:
    """A generated function returning one entry per joint, ``out[i] = exprs[i]``."""
    return Function(name, args, [(f"{i}", e) for i, e in enumerate(exprs)], doc)


#: offsets in a link's parameters of its mass and first moments (m, hx, hy, hz): the
#: unit parameters of an undeclared payload on the last link
PAYLOAD_UNITS = (9, 6, 7, 8)


def _payload_outputs(dyn: Any, n: int) -> list[tuple[str, Any]]:
    """``(c, k, i)`` entries of :data:`PAYLOAD_UNITS`' momentum (c = 0) and
    ``C^T qd - g`` (c = 1) columns: the terms are linear in the parameters, so each is the
    derivative with respect to the unit parameter."""
    last = PARAMS_PER_LINK * (n - 1)
    terms = [dyn.p, [dyn.CTqd[i] - dyn.g[i] for i in range(n)]]
    return [
        (f"{c}, {k}, {i}", sp.diff(terms[c][i], dyn.P[last + off]))
        for c in range(2)
        for k, off in enumerate(PAYLOAD_UNITS)
        for i in range(n)
    ]


#: rows of the ``observer_terms`` kernel's output: M (n x n, row-major), p, C^T qd, g, F
OBSERVER_TERMS = ("M", "p", "ct", "g", "friction")
#: rows of the ``observer_inertia`` kernel's output: M (n x n, row-major), g
OBSERVER_INERTIA = ("M", "g")
#: rows of the ``observer_momentum`` kernel's output: p, C^T qd - g, F
OBSERVER_MOMENTUM = ("p", "ctg", "friction")


def _observer_family(chain: Chain, gravity: tuple[float, float, float]) -> Family:
    """The observers' kernels over one recursive program (shared constants K)."""
    rec = derive_recursive(chain, gravity)
    n = chain.n
    S, P = rec.sym, rec.P
    M = [rec.M[(max(i, j), min(i, j))] for i in range(n) for j in range(n)]
    F = [
        P[PARAMS_PER_LINK * i + 11] * S.qd[i]
        + P[PARAMS_PER_LINK * i + 12] * S.sg[i]
        + P[PARAMS_PER_LINK * i + 13]
        for i in range(n)
    ]
    ctg = [rec.CTqd[i] - rec.g[i] for i in range(n)]

    def rows(*blocks: list[Any]) -> list[tuple[str, Any]]:
        flat = [e for b in blocks for e in b]
        return [(f"{k}", e) for k, e in enumerate(flat)]

    return Family(
        "observer_constants",
        "The constants K of the observer_* kernels from the parameter vector P: every"
        " value that depends on P only (one call per parameter vector).",
        rec.defs,
        P,
        [
            Function(
                "observer_terms",
                ["q", "qd", "sg", "K"],
                rows(M, rec.p, rec.CTqd, rec.g, F),
                "The observers' model terms in one pass, from recursions over the links:"
                " out rows M(q) (n x n, row-major; rotor inertia J included), p = M qd"
                " (Eq. 22), C(q, qd)^T qd (Eq. 23), g(q), friction fv qd + fc sg + f0"
                " (Eq. 3); K = observer_constants(P).",
            ),
            Function(
                "observer_inertia",
                ["q", "K"],
                rows(M, rec.g),
                "M(q) (n x n, row-major; rotor inertia J included) and g(q) from the"
                " composite rigid body recursion (the terms of q only);"
                " K = observer_constants(P).",
            ),
            Function(
                "observer_momentum",
                ["q", "qd", "sg", "K"],
                rows(rec.p, ctg, F),
                "The momentum observers' terms, from recursions over the links: out rows"
                " p = M qd (Eq. 22), C^T qd - g (Eq. 23), friction (Eq. 3);"
                " K = observer_constants(P).",
            ),
            Function(
                "observer_coriolis",
                ["q", "qd", "K"],
                rows(rec.Cqd),
                "C(q, qd) qd (Eq. 1, the NDOB's Eq. 18) by Newton-Euler with qdd = 0 and"
                " no gravity; K = observer_constants(P).",
            ),
        ],
    )


def _functions(chain: Chain, gravity: tuple[float, float, float]) -> tuple[list[Function], str]:
    der = derive_regressor(chain, gravity)
    dyn = derive_dynamics(chain, der)
    n = chain.n
    nz = [(i, p) for i in range(n) for p in range(PARAMS_PER_LINK * n) if der.Y[i, p] != 0]
    fns = [
        Function(
            "regressor",
            ["q", "qd", "qdd", "sg"],
            [(f"{p}, {i}", der.Y[i, p]) for i, p in nz],
            "Nonzero entries of Y(q, qd, qdd) (paper Eq. 2); out[p, i] is Y[i, p].",
        ),
        Function(
            "mass_matrix",
            ["q", "P"],
            [(f"{i}, {j}", e) for (i, j), e in dyn.M.items()],
            "Lower triangle of M(q) (rotor inertia J included); out[i, j], i >= j.",
        ),
        _vector(
            "momentum", ["q", "qd", "P"], dyn.p, "Generalised momentum p = M(q) qd (paper Eq. 22)."
        ),
        _vector(
            "coriolis_transpose",
            ["q", "qd", "P"],
            dyn.CTqd,
            "C(q, qd)^T qd = dT/dq (paper Eq. 23).",
        ),
        Function(
            "momentum_terms",
            ["q", "qd", "P"],
            [(f"0, {i}", e) for i, e in enumerate(dyn.p)]
            + [(f"1, {i}", dyn.CTqd[i] - dyn.g[i]) for i in range(n)],
            "The momentum observers' model terms in one pass: out[0] = p = M(q) qd"
            " (Eq. 22), out[1] = C^T(q, qd) qd - g(q) (Eq. 23).",
        ),
        Function(
            "payload_terms",
            ["q", "qd", "P"],
            _payload_outputs(dyn, n),
            "The momentum-form terms of the last link's mass and first moments, per unit"
            " parameter k (m, hx, hy, hz): out[0, k] = dp/dP_k, out[1, k] ="
            " d(C^T qd - g)/dP_k (Eq. 22-23); independent of P (the drift's payload columns).",
        ),
        _vector("coriolis", ["q", "qd", "P"], dyn.Cqd, "C(q, qd) qd (paper Eq. 1)."),
        _vector("gravity", ["q", "P"], dyn.g, "Gravity torque g(q) (paper Eq. 1)."),
        Function(
            "friction",
            ["qd", "sg", "P"],
            [
                (
                    f"{i}",
                    dyn.P[PARAMS_PER_LINK * i + 11] * der.sym.qd[i]
                    + dyn.P[PARAMS_PER_LINK * i + 12] * der.sym.sg[i]
                    + dyn.P[PARAMS_PER_LINK * i + 13],
                )
                for i in range(n)
            ],
            "Friction fv qd + fc sg + f0, sg = sign(qd) or a smooth sign (paper Eq. 3).",
        ),
    ]
    lower = [(i, j) for (i, j) in dyn.M]
    constants = (
        f"N_DOF = {n}\n"
        f"N_PARAMS = {PARAMS_PER_LINK * n}\n"
        f"GRAVITY = {tuple(float(g) for g in gravity)!r}\n"
        f"#: (row, column) of each nonzero regressor entry, in output order\n"
        f"REGRESSOR_NONZERO = {tuple(nz)!r}\n"
        f"#: (i, j) of each mass-matrix entry returned, in output order (i >= j)\n"
        f"MASS_LOWER = {tuple(lower)!r}\n"
    )
    return fns, constants


def generate_module_source(
    urdf: str | os.PathLike[str],
    gravity: tuple[float, float, float] = (0.0, 0.0, -9.81),
    tip: str | None = None,
) -> str:
    """Full text of the generated model module for ``urdf`` (its chain to ``tip``)."""
    chain = load_urdf(urdf, tip=tip)
    fns, constants = _functions(chain, gravity)
    family = _observer_family(chain, gravity)
    header = (
        f"# GENERATED CODE - DO NOT EDIT.\n"
        f"# Generated by ursafe.model.generate (generator version {GENERATOR_VERSION},"
        f" sympy {sp.__version__})\n"
        f"# from URDF {Path(urdf).name!r} (robot {chain.name!r},"
        f" sha256 {chain.sha256}).\n"
        f"# Regenerate with `ursafe regressor`; tests/model/test_codegen.py checks this file is\n"
        f"# exactly what the generator produces.\n"
        f'"""Generated dynamic model of {chain.name}:'
        f' batch (NumPy) and scalar (float) kernels."""\n'
        f"# ruff: noqa\n\n"
        f"URDF_SHA256 = {chain.sha256!r}\n"
        f"GENERATOR_VERSION = {GENERATOR_VERSION!r}\n"
    )
    return module_source(header, fns, constants, [family])


def load_generated(path: str | os.PathLike[str]) -> ModuleType:
    """Import a generated module from a file path."""
    path = Path(path)
    name = f"ursafe_generated_{path.stem}"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    sys.modules[name] = mod
    return mod

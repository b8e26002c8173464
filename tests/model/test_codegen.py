"""Generated code never drifts from its generator; the code generator itself."""

from __future__ import annotations

import hashlib

import numpy as np
import sympy as sp

from ursafe.config import DEFAULT_URDF
from ursafe.model import load_robot
from ursafe.model.codegen import Family, Function, emit, module_source
from ursafe.model.generate import GENERATOR_VERSION, generate_module_source, generated_path


def test_committed_module_is_what_the_generator_produces() -> None:
    """Regenerate from configs/ur10e.urdf (about 10 s) and compare byte for byte: the
    committed generated code is what the generator writes (kept in the fast suite)."""
    committed = generated_path("ur10e")
    src = generate_module_source(DEFAULT_URDF)
    assert src.encode() == committed.read_bytes(), (
        "ursafe/model/_generated_ur10e.py is stale: run `ursafe regressor`"
    )


def test_generated_module_header() -> None:
    robot = load_robot()
    gen = robot.gen
    sha = hashlib.sha256(DEFAULT_URDF.read_bytes()).hexdigest()
    assert gen.URDF_SHA256 == sha == robot.chain.sha256
    assert gen.GENERATOR_VERSION == GENERATOR_VERSION
    assert gen.N_DOF == 6 and gen.N_PARAMS == 84
    assert gen.GRAVITY == (0.0, 0.0, -9.81)
    head = generated_path("ur10e").read_text().splitlines()[:6]
    assert head[0] == "# GENERATED CODE - DO NOT EDIT."
    assert any(sha in line for line in head)
    for name in (
        "regressor",
        "mass_matrix",
        "momentum",
        "coriolis_transpose",
        "coriolis",
        "gravity",
        "friction",
        "observer_terms",
        "observer_inertia",
        "observer_momentum",
        "observer_coriolis",
    ):
        assert callable(getattr(gen, name)) and callable(getattr(gen, name + "_1"))
    # the observer kernels' constants: one tuple per parameter vector
    K = gen.observer_constants(tuple(robot.pi_urdf.tolist()))
    assert isinstance(K, tuple) and len(K) == gen.observer_constants.size
    # the regressor kernel writes exactly the structurally nonzero entries
    assert len(gen.REGRESSOR_NONZERO) == len(set(gen.REGRESSOR_NONZERO))
    assert len(gen.MASS_LOWER) == 21


def test_generated_batch_kernel_is_vectorised() -> None:
    """No Python loop over samples: the source has no `for` at all."""
    src = generated_path("ur10e").read_text()
    assert "\n    for " not in src and " range(" not in src


def test_emit_batch_and_scalar_agree() -> None:
    s0, c0 = sp.symbols("s0 c0", real=True)
    qd0, qd1, p0, p1 = sp.symbols("qd0 qd1 p0 p1", real=True)
    e0 = p0 * (s0 * qd0) ** 2 + p1 * c0 * qd1 + 0.5 * s0 * qd0
    e1 = (s0 * qd0) ** 2 - 1 / (2 + c0 * c0) + sp.Rational(3, 4) * qd1
    # a product whose computed factor is not among the first two (in-place aliasing)
    e2 = p1 * qd0 * qd1 * (c0 + s0) + s0 * qd1 + qd0 * p1**2 / p0**2  # a squared quotient
    fn = Function("f", ["q", "qd", "P"], [("0", e0), ("1", e1), ("2", e2)], "A test function.")
    batch_src = emit(fn, batch=True)
    scalar_src = emit(Function("f_1", fn.args, fn.outputs, fn.doc), batch=False)
    assert "**" not in batch_src  # squares as products, no pow
    assert batch_src.startswith("def f(q, qd, P, out, work=None):")
    # three-address code: every array operation writes in place, no temporaries
    body = [ln.strip() for ln in batch_src.splitlines()[2:]]
    assert all("out=" in ln for ln in body if ln.startswith("np."))
    ns: dict = {"np": np}
    exec(batch_src, ns)
    exec("from math import cos, sin\n" + scalar_src, ns)
    rng = np.random.default_rng(0)
    q = rng.uniform(-3, 3, (1, 7))
    qd = rng.uniform(-3, 3, (2, 7))
    P = (1.5, -0.7)
    out = ns["f"](q, qd, P, np.zeros((3, 7)))
    # a caller-provided work array (reused, full of garbage) gives the same numbers
    work = np.full((ns["f"].nbuf, 7), np.nan)
    np.testing.assert_array_equal(ns["f"](q, qd, P, np.zeros((3, 7)), work), out)
    ref0 = (
        P[0] * (np.sin(q[0]) * qd[0]) ** 2
        + P[1] * np.cos(q[0]) * qd[1]
        + 0.5 * np.sin(q[0]) * qd[0]
    )
    ref1 = (np.sin(q[0]) * qd[0]) ** 2 - 1 / (2 + np.cos(q[0]) ** 2) + 0.75 * qd[1]
    s, c = np.sin(q[0]), np.cos(q[0])
    ref2 = P[1] * qd[0] * qd[1] * (c + s) + s * qd[1] + qd[0] * P[1] ** 2 / P[0] ** 2
    np.testing.assert_allclose(out, [ref0, ref1, ref2], rtol=1e-14)
    for k in range(7):
        one = ns["f_1"]([q[0, k]], [qd[0, k], qd[1, k]], P)
        np.testing.assert_allclose(one, out[:, k], rtol=1e-14)


def test_module_source_is_importable() -> None:
    x = sp.Symbol("qd0", real=True)
    src = module_source("# header", [Function("g", ["qd"], [("0", 2 * x)], "Twice.")])
    ns: dict = {}
    exec(src, ns)
    np.testing.assert_array_equal(ns["g"](np.array([[1.0, 2.0]]), np.zeros((1, 2))), [[2.0, 4.0]])
    assert ns["g_1"]([3.0]) == [6.0]


def test_payload_terms_are_the_unit_parameters_terms() -> None:
    """The fused payload kernel equals momentum, C^T qd and g evaluated for a unit
    mass / first moment of the last link (the terms are linear in the parameters),
    batch and scalar."""
    from ursafe.model.generate import PAYLOAD_UNITS
    from ursafe.model.symbolic import PARAMS_PER_LINK

    robot = load_robot()
    rng = np.random.default_rng(11)
    q = rng.uniform(-3, 3, (40, robot.n))
    qd = rng.uniform(-2, 2, (40, robot.n))
    terms = robot.payload_terms(q, qd)
    assert terms.shape == (40, 2, 4, robot.n)
    last = PARAMS_PER_LINK * (robot.n - 1)
    for k, off in enumerate(PAYLOAD_UNITS):
        e = np.zeros(robot.n_params)
        e[last + off] = 1.0
        mom = robot.momentum(q, qd, e)
        rest = robot.coriolis_transpose(q, qd, e) - robot.gravity(q, e)
        scale = np.abs(mom).max() + np.abs(rest).max()
        np.testing.assert_allclose(terms[:, 0, k], mom, rtol=0, atol=1e-12 * scale)
        np.testing.assert_allclose(terms[:, 1, k], rest, rtol=0, atol=1e-12 * scale)
    one = robot.scalar.payload_terms(q[3].tolist(), qd[3].tolist())
    np.testing.assert_allclose(one, terms[3], rtol=0, atol=1e-12 * np.abs(terms[3]).max())


def test_family_hoists_the_parameter_only_values() -> None:
    """A family's kernels take the constants K of ``<consts>(P)`` instead of P: every
    parameter-only value is computed there once, the kernels read no P; batch and
    scalar agree to the bit and with the expressions."""
    s0, c0, qd0 = sp.symbols("s0 c0 qd0", real=True)
    p0, p1, p2 = P = sp.symbols("p0 p1 p2", real=True)
    r0, r1 = sp.symbols("r0 r1", real=True)
    program = [(r0, p0 * p1 + 2 * p2), (r1, c0 * qd0 + s0 * (p1 + p2) + r0)]
    outs = [("0", r1 * r1 + 0.5 * p0 * p1 * s0), ("1", r0 * qd0 - p2)]
    fam = Family("cst", "Constants.", program, P, [Function("k", ["q", "qd", "K"], outs, "K.")])
    src = module_source("# header", [], families=[fam])
    assert "def cst(P):" in src and "def k(q, qd, K, out, work=None):" in src
    kernels = src.split("def k(")[1]
    assert "P[" not in kernels and "p0" not in kernels and "p1" not in kernels
    ns: dict = {}
    exec(src, ns)
    par = (1.5, -0.7, 0.25)
    K = ns["cst"](par)
    assert len(K) == ns["cst"].size
    rng = np.random.default_rng(2)
    q, qd = rng.uniform(-3, 3, (1, 9)), rng.uniform(-2, 2, (1, 9))
    out = ns["k"](q, qd, K, np.zeros((2, 9)))
    s, c = np.sin(q[0]), np.cos(q[0])
    a0 = par[0] * par[1] + 2 * par[2]
    a1 = c * qd[0] + s * (par[1] + par[2]) + a0
    np.testing.assert_allclose(out[0], a1 * a1 + 0.5 * par[0] * par[1] * s, rtol=1e-14)
    np.testing.assert_allclose(out[1], a0 * qd[0] - par[2], rtol=1e-14)
    for j in range(9):
        np.testing.assert_array_equal(ns["k_1"]([q[0, j]], [qd[0, j]], K), out[:, j])

"""Symbolic joint-torque regressor of a serial chain of revolute joints (generic).

The derivation is a Newton-Euler recursion in link frames (Atkeson et al. 1986)
arranged so that the regressor comes out directly (paper Eq. 2):

* velocities and accelerations are carried outward from the base, gravity
  entering as an upward acceleration of the base;
* the wrench of link i about its frame origin is linear in its ten inertial
  parameters [Ixx Ixy Ixz Iyy Iyz Izz hx hy hz m]::

      f_i = m a_i + alpha_i x h_i + omega_i x (omega_i x h_i)
      n_i = I_i alpha_i + omega_i x (I_i omega_i) + h_i x a_i

* instead of carrying wrenches inward, each joint j's screw (axis zeta and moment
  arm) is carried outward and expressed in link i's frame, so that
  ``tau_j = sum_{i>=j} zeta_ji^T n_i + (zeta_ji x r_ji)^T f_i`` with r_ji the
  position of O_i relative to O_j.

sin(q_i), cos(q_i) and sign(qd_i) enter as plain symbols ``s_i``, ``c_i``,
``sg_i``; the numerical constants of the kinematics are snapped to exact 0/+-1
where they are within 1e-12 of them, so no messy floats enter the rotations.

Per link the 14 standard parameters of paper Eq. (3) are, in order,
``Ixx Ixy Ixz Iyy Iyz Izz hx hy hz m J fv fc f0``: the rigid-body ten, the
reflected rotor inertia J (J*qdd on its own joint) and the friction
fv*qd + fc*sign(qd) + f0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import sympy as sp

from ursafe.model.urdf import Chain

PARAMS_PER_LINK = 14
RIGID_NAMES = ["Ixx", "Ixy", "Ixz", "Iyy", "Iyz", "Izz", "hx", "hy", "hz", "m"]
EXTRA_NAMES = ["J", "fv", "fc", "f0"]


def param_names(n: int) -> list[str]:
    """Names ``Ixx1 ... f0_6`` of the standard parameters (paper Eq. 3)."""
    out = []
    for i in range(1, n + 1):
        out += [f"{k}{i}" for k in RIGID_NAMES]
        out += [f"{k}_{i}" if k != "J" else f"J{i}" for k in EXTRA_NAMES]
    return out


def _exact(x: float) -> sp.Expr:
    for v in (0.0, 1.0, -1.0):
        if abs(x - v) < 1e-12:
            return sp.Integer(int(v))
    return sp.Float(repr(float(x)), 17)


def _mat(a: np.ndarray) -> sp.Matrix:
    a = np.asarray(a, dtype=float)
    if a.ndim == 1:
        return sp.Matrix([_exact(v) for v in a])
    return sp.Matrix([[_exact(v) for v in row] for row in a])


def _rot(axis: sp.Matrix, c: sp.Symbol, s: sp.Symbol) -> sp.Matrix:
    """Rodrigues' formula R = c I + s [k]x + (1 - c) k k^T, for a unit axis k."""
    k = axis
    kx = sp.Matrix([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return c * sp.eye(3) + s * kx + (1 - c) * (k * k.T)


@dataclass
class Symbols:
    """The symbols of the derivation (each a list over joints)."""

    s: list[sp.Symbol]
    c: list[sp.Symbol]
    qd: list[sp.Symbol]
    qdd: list[sp.Symbol]
    sg: list[sp.Symbol]

    @staticmethod
    def make(n: int) -> Symbols:
        def mk(p: str) -> list[sp.Symbol]:
            return list(sp.symbols(f"{p}0:{n}", real=True))

        return Symbols(mk("s"), mk("c"), mk("qd"), mk("qdd"), mk("sg"))


@dataclass
class Derivation:
    """Result of :func:`derive_regressor`: Y as a dense SymPy matrix (n x 14n)."""

    Y: sp.Matrix
    sym: Symbols
    n: int


def derive_regressor(chain: Chain, gravity: tuple[float, float, float]) -> Derivation:
    """Derive the regressor Y(q, qd, qdd) (n x 14n) of paper Eq. (2).

    Parameters
    ----------
    chain : Chain
        The serial chain read from the URDF.
    gravity : (3,)
        Gravity vector in the base frame, e.g. (0, 0, -9.81).
    """
    n = chain.n
    sym = Symbols.make(n)
    pr = sp.symbols("Ixx Ixy Ixz Iyy Iyz Izz hx hy hz m", real=True)
    Ixx, Ixy, Ixz, Iyy, Iyz, Izz, hx, hy, hz, m = pr
    inertia = sp.Matrix([[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]])
    h = sp.Matrix([hx, hy, hz])
    omega = sp.zeros(3, 1)
    alpha = sp.zeros(3, 1)
    acc = -_mat(np.asarray(gravity, dtype=float))
    screws: list[tuple[sp.Matrix, sp.Matrix]] = []
    Y = sp.zeros(n, PARAMS_PER_LINK * n)
    for i, joint in enumerate(chain.joints):
        R0 = _mat(joint.R)
        p0 = _mat(joint.p)
        k = _mat(joint.axis)
        R = R0 * _rot(k, sym.c[i], sym.s[i])
        Rt = R.T
        acc = Rt * (acc + alpha.cross(p0) + omega.cross(omega.cross(p0)))
        acc = acc
        w_p = Rt * omega
        omega = w_p + k * sym.qd[i]
        alpha = Rt * alpha + w_p.cross(k * sym.qd[i]) + k * sym.qdd[i]
        screws = [((Rt * z), (Rt * (r + p0))) for z, r in screws]
        screws.append((k, sp.zeros(3, 1)))
        f = m * acc + alpha.cross(h) + omega.cross(omega.cross(h))
        nn = inertia * alpha + omega.cross(inertia * omega) + h.cross(acc)
        A_f = f.jacobian(pr)
        A_n = nn.jacobian(pr)
        col = PARAMS_PER_LINK * i
        for j, (z, r) in enumerate(screws):
            eta = z.cross(r)
            row = z.T * A_n + eta.T * A_f
            for kk in range(10):
                Y[j, col + kk] = row[kk]
        Y[i, col + 10] = sym.qdd[i]
        Y[i, col + 11] = sym.qd[i]
        Y[i, col + 12] = sym.sg[i]
        Y[i, col + 13] = sp.Integer(1)
    return Derivation(Y=Y, sym=sym, n=n)


@dataclass
class Dynamics:
    """Symbolic model terms as functions of q (via s, c), qd and the parameters ``p``.

    Attributes
    ----------
    M : dict (i, j) -> expr, lower triangle (i >= j) of the inertia matrix, rotor J included
    p : list, generalised momentum M(q) qd (paper Eq. 22)
    CTqd : list, C(q, qd)^T qd
    Cqd : list, C(q, qd) qd
    g : list, gravity torque g(q)
    """

    M: dict[tuple[int, int], sp.Expr]
    p: list[sp.Expr]
    CTqd: list[sp.Expr]
    Cqd: list[sp.Expr]
    g: list[sp.Expr]
    P: tuple[sp.Symbol, ...]


def derive_dynamics(chain: Chain, der: Derivation) -> Dynamics:
    """Derive M, p = M qd, C^T qd, C qd and g as functions of the standard parameters.

    The kinetic energy ``T = sum_i 1/2 w_i^T I_i w_i + v_i^T (w_i x h_i)
    + 1/2 m_i v_i^T v_i + 1/2 J_i qd_i^2`` (link-frame origin velocities) gives

    * M(q) = d^2 T / dqd^2 and p = dT/dqd = M qd (paper Eq. 22);
    * C^T(q, qd) qd = dT/dq, because C qd = Mdot qd - dT/dq for the Christoffel
      factorisation and Mdot = C + C^T (used by every momentum-based observer,
      paper Eq. 23, 25, 29, 35);

    while g(q) and C(q, qd) qd come from the regressor with qd = qdd = 0 and with
    qdd = 0 minus gravity. d/dq_k acts on the trigonometric symbols as
    ``c_k d/ds_k - s_k d/dc_k``.
    """
    n = chain.n
    S = der.sym
    Y = der.Y
    P = sp.symbols(f"p0:{PARAMS_PER_LINK * n}", real=True)
    omega = sp.zeros(3, 1)
    v = sp.zeros(3, 1)
    T = sp.Integer(0)
    for i, joint in enumerate(chain.joints):
        R0 = _mat(joint.R)
        p0 = _mat(joint.p)
        k = _mat(joint.axis)
        Rt = (R0 * _rot(k, S.c[i], S.s[i])).T
        v = Rt * (v + omega.cross(p0))
        omega = Rt * omega + k * S.qd[i]
        b = PARAMS_PER_LINK * i
        inertia = sp.Matrix(
            [
                [P[b], P[b + 1], P[b + 2]],
                [P[b + 1], P[b + 3], P[b + 4]],
                [P[b + 2], P[b + 4], P[b + 5]],
            ]
        )
        h = sp.Matrix(P[b + 6 : b + 9])
        m = P[b + 9]
        T += (
            (omega.T * inertia * omega)[0] / 2
            + (v.T * omega.cross(h))[0]
            + m * (v.T * v)[0] / 2
            + P[b + 10] * S.qd[i] ** 2 / 2
        )
    mom = [sp.diff(T, S.qd[k]) for k in range(n)]
    M = {(i, j): sp.diff(mom[i], S.qd[j]) for j in range(n) for i in range(j, n)}
    CT = [S.c[k] * sp.diff(T, S.s[k]) - S.s[k] * sp.diff(T, S.c[k]) for k in range(n)]
    rigid = [k for k in range(PARAMS_PER_LINK * n) if k % PARAMS_PER_LINK < 10]
    static = {x: 0 for x in S.qd + S.qdd + S.sg}
    no_acc = {x: 0 for x in S.qdd + S.sg}
    g = []
    Cqd = []
    for i in range(n):
        gi = sp.Integer(0)
        ci = sp.Integer(0)
        for col in rigid:
            e = Y[i, col]
            if e == 0:
                continue
            e_static = e.xreplace(static)
            gi += e_static * P[col]
            ci += (e.xreplace(no_acc) - e_static) * P[col]
        g.append(gi)
        Cqd.append(ci)
    return Dynamics(M=M, p=mom, CTqd=CT, Cqd=Cqd, g=g, P=P)

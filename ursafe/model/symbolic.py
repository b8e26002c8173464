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


# --------------------------------------------------------------------------------------
# the same terms as one straight-line program of link-by-link recursions
# --------------------------------------------------------------------------------------
Vec = list[sp.Expr]


class _Program:
    """A straight-line program under construction: ``let(e)`` names ``e`` once.

    Identical expressions (and negations of them) get one name; atoms and negated
    atoms are not named. The names ``r0, r1, ...`` are in definition order.
    """

    def __init__(self) -> None:
        self.defs: list[tuple[sp.Symbol, sp.Expr]] = []
        self._names: dict[sp.Expr, sp.Symbol] = {}

    def let(self, e: sp.Expr) -> sp.Expr:
        e = sp.sympify(e)
        if e.is_Atom or (e.is_Mul and len(e.args) == 2 and e.args[0] == -1 and e.args[1].is_Atom):
            return e
        if e in self._names:
            return self._names[e]
        if -e in self._names:
            return -self._names[-e]
        s = sp.Symbol(f"r{len(self.defs)}", real=True)
        self.defs.append((s, e))
        self._names[e] = s
        return s

    def vec(self, v: Vec) -> Vec:
        return [self.let(x) for x in v]


def _sum(terms: list[sp.Expr]) -> sp.Expr:
    return sp.Add(*terms) if terms else sp.Integer(0)


def _cross(a: Vec, b: Vec) -> Vec:
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _dot(a: Vec, b: Vec) -> sp.Expr:
    return _sum([x * y for x, y in zip(a, b, strict=True)])


def _matvec(A: list[list[sp.Expr]], x: Vec) -> Vec:
    return [_sum([A[i][j] * x[j] for j in range(3) if A[i][j] != 0]) for i in range(3)]


def _add(*vs: Vec) -> Vec:
    return [_sum([v[i] for v in vs]) for i in range(3)]


@dataclass
class Recursive:
    """Model terms of :func:`derive_recursive`: outputs over the program ``defs``.

    ``defs`` is a list of ``(r_k, expression)`` in dependency order; the outputs are
    expressions of the inputs (``s_i c_i qd_i``), the parameters ``P`` and the ``r_k``.
    """

    defs: list[tuple[sp.Symbol, sp.Expr]]
    M: dict[tuple[int, int], sp.Expr]
    p: list[sp.Expr]
    CTqd: list[sp.Expr]
    Cqd: list[sp.Expr]
    g: list[sp.Expr]
    P: tuple[sp.Symbol, ...]
    sym: Symbols


class _Recursion:
    """The pieces of :func:`derive_recursive`: the chain's constant rotations, positions,
    axes and link parameters, the program the expressions are written into, and one
    method per recursion (called in the order of the program's statements)."""

    def __init__(self, chain: Chain, gravity: tuple[float, float, float]) -> None:
        self.n = n = chain.n
        self.S = Symbols.make(n)
        self.P = sp.symbols(f"p0:{PARAMS_PER_LINK * n}", real=True)
        self.prog = _Program()
        self.let, self.vec = self.prog.let, self.prog.vec
        self.zero: Vec = [sp.Integer(0)] * 3
        self.gravity = gravity

        def exact(m: np.ndarray) -> list[list[sp.Expr]]:
            return [[_exact(v) for v in row] for row in m]

        self.rots = []
        for joint in chain.joints:
            R0 = np.asarray(joint.R, dtype=float)
            u = np.asarray(joint.axis, dtype=float)
            K = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
            A, B, C = R0 @ (np.eye(3) - np.outer(u, u)), R0 @ K, R0 @ np.outer(u, u)
            self.rots.append((exact(A), exact(B), exact(C), exact(A.T), exact(B.T), exact(C.T)))
        self.pos = [[_exact(x) for x in jt.p] for jt in chain.joints]
        self.ax = [[_exact(x) for x in jt.axis] for jt in chain.joints]
        P = self.P
        self.links = []
        for i in range(n):
            o = PARAMS_PER_LINK * i
            inertia = [
                [P[o], P[o + 1], P[o + 2]],
                [P[o + 1], P[o + 3], P[o + 4]],
                [P[o + 2], P[o + 4], P[o + 5]],
            ]
            self.links.append((inertia, list(P[o + 6 : o + 9]), P[o + 9], P[o + 10]))

    def rot(self, i: int, x: Vec) -> Vec:
        """R_i x: frame i -> its parent."""
        A, B, C = self.rots[i][:3]
        u, w, z = _matvec(A, x), _matvec(B, x), _matvec(C, x)
        S = self.S
        return self.vec([S.c[i] * u[t] + S.s[i] * w[t] + z[t] for t in range(3)])

    def rot_t(self, i: int, x: Vec) -> Vec:
        """R_i^T x: parent -> frame i."""
        At, Bt, Ct = self.rots[i][3:]
        vec, S = self.vec, self.S
        u, w, z = vec(_matvec(At, x)), vec(_matvec(Bt, x)), _matvec(Ct, x)
        return vec([S.c[i] * u[t] + S.s[i] * w[t] + z[t] for t in range(3)])

    def congruence(self, i: int, X: list[list[sp.Expr]]) -> list[list[sp.Expr]]:
        """R_i X R_i^T of a symmetric X, with c^2, s^2, cs in double angles."""
        let, S = self.let, self.S
        A, B, C = (sp.Matrix(m) for m in self.rots[i][:3])
        Xm = sp.Matrix(X)
        AXA, BXB, AXB = A * Xm * A.T, B * Xm * B.T, A * Xm * B.T
        AXC, BXC, CXC = A * Xm * C.T, B * Xm * C.T, C * Xm * C.T
        c2 = let(S.c[i] ** 2 - S.s[i] ** 2)
        s2 = let(sp.Float(2.0) * S.c[i] * S.s[i])
        out: list[list[sp.Expr]] = [[sp.Integer(0)] * 3 for _ in range(3)]
        for r in range(3):
            for q in range(r, 3):
                e = (
                    (AXA[r, q] + BXB[r, q]) / 2
                    + c2 * let((AXA[r, q] - BXB[r, q]) / 2)
                    + s2 * let((AXB[r, q] + AXB[q, r]) / 2)
                    + S.c[i] * let(AXC[r, q] + AXC[q, r])
                    + S.s[i] * let(BXC[r, q] + BXC[q, r])
                    + CXC[r, q]
                )
                out[r][q] = out[q][r] = let(e)
        return out

    def velocities(self) -> tuple[list[Vec], list[Vec], list[Vec]]:
        """Link angular and origin velocities and the base's upward acceleration, outward."""
        vec, S, ax, pos = self.vec, self.S, self.ax, self.pos
        W: list[Vec] = []
        V: list[Vec] = []
        Acc: list[Vec] = []
        wp, vp, ap = self.zero, self.zero, [-_exact(x) for x in self.gravity]
        for i in range(self.n):
            vi = self.rot_t(i, vec(_add(vp, _cross(wp, pos[i]))))
            wi = vec(_add(self.rot_t(i, wp), [x * S.qd[i] for x in ax[i]]))
            ai = self.rot_t(i, ap)
            W.append(wi)
            V.append(vi)
            Acc.append(ai)
            wp, vp, ap = wi, vi, ai
        return W, V, Acc

    def momenta(self, W: list[Vec], V: list[Vec]) -> tuple[list[sp.Expr], list[sp.Expr]]:
        """The subtrees' momenta, inward: p = M qd and C^T qd."""
        n, vec, let, ax, pos, S = self.n, self.vec, self.let, self.ax, self.pos, self.S
        lc: list[Vec] = [self.zero] * n
        Lc: list[Vec] = [self.zero] * n
        for i in reversed(range(n)):
            inertia, h, m, _ = self.links[i]
            li = _add([m * x for x in V[i]], _cross(W[i], h))
            Li = _add(_matvec(inertia, W[i]), _cross(h, V[i]))
            if i + 1 < n:
                rl = self.rot(i + 1, lc[i + 1])
                li = _add(li, rl)
                Li = _add(Li, self.rot(i + 1, Lc[i + 1]), _cross(pos[i + 1], rl))
            lc[i], Lc[i] = vec(li), vec(Li)
        mom = [let(_dot(ax[i], Lc[i]) + self.links[i][3] * S.qd[i]) for i in range(n)]
        CT = [
            let(_dot(ax[i], _cross(Lc[i], W[i])) + _dot(ax[i], _cross(lc[i], V[i])))
            for i in range(n)
        ]
        return mom, CT

    def composite(self) -> tuple[list[Vec], list[list[list[sp.Expr]]]]:
        """The composite rigid bodies, inward: each subtree's first moment and inertia
        about its joint's origin."""
        n, vec, let, pos = self.n, self.vec, self.let, self.pos
        mc: list[sp.Expr] = [sp.Integer(0)] * n
        hc: list[Vec] = [self.zero] * n
        Ic: list[list[list[sp.Expr]]] = [[self.zero] * 3] * n
        for i in reversed(range(n)):
            inertia, h, m, _ = self.links[i]
            if i + 1 == n:
                mc[i], hc[i], Ic[i] = m, h, inertia
                continue
            p, mp = pos[i + 1], mc[i + 1]
            hr = self.rot(i + 1, hc[i + 1])
            mc[i] = let(m + mp)
            hc[i] = vec(_add(h, hr, [mp * x for x in p]))
            RX = self.congruence(i + 1, Ic[i + 1])
            ph, pp = _dot(p, hr), _dot(p, p)
            new: list[list[sp.Expr]] = [[sp.Integer(0)] * 3 for _ in range(3)]
            for r in range(3):
                for q in range(r, 3):
                    # inertia about O_i: I_A - [p]x[hr]x - [hr]x[p]x - m [p]x[p]x
                    e = inertia[r][q] + RX[r][q] - (hr[r] * p[q] + p[r] * hr[q]) - mp * p[r] * p[q]
                    if r == q:
                        e += 2 * ph + mp * pp
                    new[r][q] = new[q][r] = let(e)
            Ic[i] = new
        return hc, Ic

    def mass_matrix(
        self, hc: list[Vec], Ic: list[list[list[sp.Expr]]]
    ) -> dict[tuple[int, int], sp.Expr]:
        """M's lower triangle: joint k's unit-rate momentum carried inward."""
        n, vec, let, ax, pos = self.n, self.vec, self.let, self.ax, self.pos
        M: dict[tuple[int, int], sp.Expr] = {}
        for k in range(n):
            lin = vec(_cross(ax[k], hc[k]))
            ang = vec(_matvec(Ic[k], ax[k]))
            M[(k, k)] = let(_dot(ax[k], ang) + self.links[k][3])
            for j in reversed(range(k)):
                lin = self.rot(j + 1, lin)
                ang = vec(_add(self.rot(j + 1, ang), _cross(pos[j + 1], lin)))
                M[(k, j)] = let(_dot(ax[j], ang))
        return {(i, j): M[(i, j)] for j in range(n) for i in range(j, n)}

    def coriolis(self, W: list[Vec]) -> list[sp.Expr]:
        """C qd: Newton-Euler with qdd = 0 and no gravity."""
        n, vec, let, ax, pos, S = self.n, self.vec, self.let, self.ax, self.pos, self.S
        zero = self.zero
        alp, acp, wp = zero, zero, zero
        f_link: list[Vec] = []
        n_link: list[Vec] = []
        for i in range(n):
            inertia, h, m, _ = self.links[i]
            al = vec(
                _add(self.rot_t(i, alp), _cross(self.rot_t(i, wp), [x * S.qd[i] for x in ax[i]]))
            )
            ac = self.rot_t(
                i, vec(_add(acp, _cross(alp, pos[i]), _cross(wp, vec(_cross(wp, pos[i])))))
            )
            Iw = vec(_matvec(inertia, W[i]))
            wh = vec(_cross(W[i], h))
            f_link.append(vec(_add([m * x for x in ac], _cross(al, h), _cross(W[i], wh))))
            n_link.append(vec(_add(_matvec(inertia, al), _cross(W[i], Iw), _cross(h, ac))))
            alp, acp, wp = al, ac, W[i]
        fc: list[Vec] = [zero] * n
        nc: list[Vec] = [zero] * n
        for i in reversed(range(n)):
            f, nn = f_link[i], n_link[i]
            if i + 1 < n:
                rf = self.rot(i + 1, fc[i + 1])
                f = _add(f, rf)
                nn = _add(nn, self.rot(i + 1, nc[i + 1]), _cross(pos[i + 1], rf))
            fc[i], nc[i] = vec(f), vec(nn)
        return [let(_dot(ax[i], nc[i])) for i in range(n)]


def derive_recursive(chain: Chain, gravity: tuple[float, float, float]) -> Recursive:
    """M(q), p = M qd, C^T qd, C qd and g(q) by recursions over the links (one program).

    The same terms as :func:`derive_dynamics`, written as the recursions a numerical
    library runs, so that the program has a few hundred operations instead of the
    tens of thousands of the expanded expressions:

    * velocities outward: ``w_i = R_i^T w_{i-1} + k_i qd_i``,
      ``v_i = R_i^T (v_{i-1} + w_{i-1} x p_i)`` (link-frame origin velocities);
    * momenta inward: the link's ``l_i = m_i v_i + w_i x h_i``,
      ``L_i = I_i w_i + h_i x v_i`` and the subtree's ``lc_i = l_i + R lc_{i+1}``,
      ``Lc_i = L_i + R Lc_{i+1} + p_{i+1} x (R lc_{i+1})``; then ``p_i = k_i . Lc_i
      + J_i qd_i`` and ``(C^T qd)_i = dT/dq_i = k_i . (Lc_i x w_i + lc_i x v_i)``
      (turning joint i by dq rotates the subtree's velocities by ``-k_i dq x``);
    * the composite rigid body algorithm for M: the subtree's mass, first moment and
      inertia about O_i (``R I R^T`` in double angles, the parallel-axis terms with
      the first moment), the unit-rate momentum ``(k x hc_i, Ic_i k)`` of joint i
      carried inward to give column i;
    * g(q): the subtree's first moment and the base's upward acceleration carried
      outward, ``g_i = k_i . (hc_i x a_i)``;
    * C qd: Newton-Euler with qdd = 0 and no gravity.

    Rotations use ``R = c A + s B + C`` with the constant matrices of Rodrigues'
    formula (``A = R0 (1 - k k^T)``, ``B = R0 [k]x``, ``C = R0 k k^T``), exact 0 / +-1
    entries where the URDF has them, so a rotation about z costs four products.
    """
    rec = _Recursion(chain, gravity)
    W, V, Acc = rec.velocities()
    mom, CT = rec.momenta(W, V)
    hc, Ic = rec.composite()
    M = rec.mass_matrix(hc, Ic)
    g = [rec.let(_dot(rec.ax[i], _cross(hc[i], Acc[i]))) for i in range(rec.n)]
    Cqd = rec.coriolis(W)
    return Recursive(rec.prog.defs, M, mom, CT, Cqd, g, rec.P, rec.S)

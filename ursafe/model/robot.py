"""The robot model API: regressor, base regressor and model terms for a parameter vector.

>>> from ursafe.model import load_robot
>>> robot = load_robot()                      # configs/ur10e.urdf
>>> Y = robot.regressor(q, qd, qdd)           # (N, 6, 84), paper Eq. (2)
>>> tau = robot.inverse_dynamics(q, qd, qdd, robot.pi_urdf)

Every batch function takes arrays of shape (N, n) (or (n,) for one sample, with
the leading axis dropped from the result) and is vectorised over samples by the
generated kernels; ``robot.scalar`` holds plain-float versions for streaming use.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from ursafe.config import BUILTIN_ROBOTS, DEFAULT_URDF, model_tip, robot_urdf, urdf_path
from ursafe.errors import InputError
from ursafe.model.generate import GENERATOR_VERSION, generated_path, load_generated
from ursafe.model.inputs import _as_batch, _check_pi, _need_pi
from ursafe.model.kinematics import _axis_rot as _axis_rot
from ursafe.model.kinematics import link_frames, point_jacobian
from ursafe.model.scalar import ScalarModel, smooth_sign
from ursafe.model.symbolic import PARAMS_PER_LINK, param_names
from ursafe.model.urdf import Chain, load_urdf

if TYPE_CHECKING:
    from ursafe.model.base import BaseModel
    from ursafe.settings import Settings
    from ursafe.settings.pipeline import ModelSection

    #: a parameter vector, or a tuple of floats (ScalarModel's fast path)
    _Params = np.ndarray | tuple[float, ...]

#: samples per kernel call: long enough to amortise the Python cost of each generated
#: operation, short enough for the work rows (a few hundred x CHUNK floats) to stay
#: mostly in cache
CHUNK = 4096
#: samples per call of the observers' kernels (``observer_*``: under a hundred work rows)
OBSERVER_CHUNK = 4096


class ObserverTerms(NamedTuple):
    """The observers' model terms of N samples (:meth:`Robot.observer_terms`).

    Views into one (N, n * n + 4 n) array: ``M`` (N, n, n), the others (N, n).
    """

    M: np.ndarray
    p: np.ndarray
    ct: np.ndarray
    g: np.ndarray
    friction: np.ndarray


@dataclass
class Robot:
    """A serial robot: kinematics from its URDF plus the generated dynamic model."""

    chain: Chain
    gen: ModuleType
    gravity_vector: tuple[float, float, float] = (0.0, 0.0, -9.81)

    # ----- description -------------------------------------------------
    @property
    def n(self) -> int:
        return self.chain.n

    @property
    def n_params(self) -> int:
        return PARAMS_PER_LINK * self.n

    @cached_property
    def param_names(self) -> list[str]:
        """``Ixx1 Ixy1 ... f0_6`` (paper Eq. 3)."""
        return param_names(self.n)

    @cached_property
    def pi_urdf(self) -> np.ndarray:
        """Standard parameters from the URDF inertials (J = fv = fc = f0 = 0)."""
        pi = np.zeros(self.n_params)
        for i, inert in enumerate(self.chain.inertials):
            pi[PARAMS_PER_LINK * i : PARAMS_PER_LINK * i + 10] = inert.params()
        return pi

    @property
    def q_min(self) -> np.ndarray:
        return np.array([j.lower for j in self.chain.joints])

    @property
    def q_max(self) -> np.ndarray:
        return np.array([j.upper for j in self.chain.joints])

    @property
    def qd_max(self) -> np.ndarray:
        return np.array([j.velocity for j in self.chain.joints])

    @property
    def effort_max(self) -> np.ndarray:
        return np.array([j.effort for j in self.chain.joints])

    @cached_property
    def scalar(self) -> ScalarModel:
        """Single-sample (plain float) model terms for streaming observers."""
        return ScalarModel(self.gen, self.n)

    def params_tuple(self, pi: np.ndarray) -> tuple[float, ...]:
        """Validated parameters as a tuple of floats (the fast form for ``scalar``)."""
        return _check_pi(pi, self.n_params)

    # ----- regressor ----------------------------------------------------
    def _inputs(self, *arrays: tuple[np.ndarray, str]) -> tuple[list[np.ndarray], bool]:
        out = []
        single = False
        n_samples = None
        for a, name in arrays:
            b, single = _as_batch(a, self.n, name)
            if n_samples is not None and b.shape[0] != n_samples:
                raise InputError(
                    f"{name}: {b.shape[0]} samples, but the other inputs have {n_samples}"
                )
            n_samples = b.shape[0]
            out.append(b)
        return out, single

    def regressor_T(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        qdd: np.ndarray,
        friction_eps: float | None = None,
        out: np.ndarray | None = None,
    ) -> np.ndarray:
        """Regressor in the (n_params, n, N) layout (fastest to build; see :meth:`regressor`).

        ``out``: a float64 C-contiguous (n_params, n, N) buffer to fill (e.g. the one a
        previous call returned); reusing it saves the first-touch cost of a fresh buffer
        (about a third of the time for large N). Its structurally zero entries are
        zeroed, the others overwritten.
        """
        (q, qd, qdd), _ = self._inputs((q, "q"), (qd, "qd"), (qdd, "qdd"))
        N = q.shape[0]
        shape = (self.n_params, self.n, N)
        if out is None:
            # one zeroed buffer; the kernel writes its nonzero entries straight into
            # slices of it (rows of the transposed inputs are contiguous per joint)
            out = np.zeros(shape)
        else:
            if out.shape != shape or out.dtype != np.float64 or not out.flags.c_contiguous:
                raise InputError(
                    f"out: expected a C-contiguous float64 array of shape {shape},"
                    f" got {out.dtype} {out.shape}"
                )
            zp, zi = self._zero_entries
            out[zp, zi] = 0.0
        qT, qdT, qddT = (np.ascontiguousarray(x.T) for x in (q, qd, qdd))
        sgT = smooth_sign(qdT, friction_eps)
        kernel = self.gen.regressor
        work = _work(kernel, N)
        for a, b in _chunks(N):
            kernel(
                qT[:, a:b], qdT[:, a:b], qddT[:, a:b], sgT[:, a:b], out[:, :, a:b], work[:, : b - a]
            )
        return out

    @cached_property
    def _zero_entries(self) -> tuple[np.ndarray, np.ndarray]:
        nz = np.zeros((self.n_params, self.n), dtype=bool)
        for i, p in self.gen.REGRESSOR_NONZERO:
            nz[p, i] = True
        rows, cols = np.nonzero(~nz)
        return rows, cols

    def regressor(
        self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, friction_eps: float | None = None
    ) -> np.ndarray:
        """Joint-torque regressor Y(q, qd, qdd), paper Eq. (2): (N, n, 14 n).

        ``tau = Y @ pi`` with pi the standard parameters of Eq. (3). Coulomb
        friction uses sign(qd) (``friction_eps`` None), or tanh(qd / friction_eps).
        """
        single = np.asarray(q).ndim == 1
        Y = self.regressor_T(q, qd, qdd, friction_eps).transpose(2, 1, 0)
        return np.ascontiguousarray(Y[0] if single else Y)

    def observation_matrix(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        qdd: np.ndarray,
        columns: np.ndarray | None = None,
        friction_eps: float | None = None,
        buffer: np.ndarray | None = None,
    ) -> np.ndarray:
        """Stacked observation matrix W (paper Eq. 5), rows grouped by joint.

        Row ``i * N + k`` is joint i at sample k, so the matching torque vector is
        ``tau.T.ravel()`` (see :func:`stack_torque`). ``columns`` selects columns
        (e.g. the base columns). ``buffer``: the (n_params, n, N) array to build in
        (see :meth:`regressor_T`); without ``columns`` the returned W is a view of it.
        """
        Yt = self.regressor_T(q, qd, qdd, friction_eps, out=buffer)
        if columns is not None:
            Yt = Yt[np.asarray(columns)]
        return Yt.reshape(Yt.shape[0], -1).T

    # ----- model terms --------------------------------------------------
    def _vec(
        self,
        fn: Callable[..., Any],
        arrays: Sequence[tuple[Any, str]],
        pi: np.ndarray,
        single_shape: tuple[int, ...] | None = None,
    ) -> np.ndarray:
        arrs, single = self._inputs(*arrays)
        P = _check_pi(pi, self.n_params)
        N = arrs[0].shape[0]
        shape = single_shape or (self.n,)
        # the kernel writes straight into the (N, ...) result through a view with
        # the sample axis last; the inputs are transposed once, not per chunk
        res = np.zeros((N,) + shape)
        out = np.moveaxis(res, 0, -1)
        cols = [np.ascontiguousarray(x.T) for x in arrs]
        work = _work(fn, N)
        for a, b in _chunks(N):
            fn(*(c[:, a:b] for c in cols), P, out[..., a:b], work[:, : b - a])
        return res[0] if single else res

    def mass_matrix(self, q: np.ndarray, pi: np.ndarray) -> np.ndarray:
        """Joint-space inertia matrix M(q) (paper Eq. 1), rotor inertia J included: (N, n, n)."""
        M = self._vec(self.gen.mass_matrix, [(q, "q")], pi, (self.n, self.n))
        il = np.tril_indices(self.n, -1)
        if M.ndim == 2:
            M[il[1], il[0]] = M[il]
        else:
            M[:, il[1], il[0]] = M[:, il[0], il[1]]
        return M

    def momentum(self, q: np.ndarray, qd: np.ndarray, pi: np.ndarray) -> np.ndarray:
        """Generalised momentum p = M(q) qd (paper Eq. 22): (N, n)."""
        return self._vec(self.gen.momentum, [(q, "q"), (qd, "qd")], pi)

    def momentum_terms(
        self, q: np.ndarray, qd: np.ndarray, pi: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """p = M(q) qd and C^T(q, qd) qd - g(q) in one pass (paper Eq. 22-23): two (N, n).

        The momentum-based observers need exactly these two terms; the fused kernel
        shares the kinematics between them (about a quarter faster than
        :meth:`momentum`, :meth:`coriolis_transpose` and :meth:`gravity` apart).
        """
        both = self._vec(self.gen.momentum_terms, [(q, "q"), (qd, "qd")], pi, (2, self.n))
        return both[..., 0, :], both[..., 1, :]

    def payload_terms(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """The momentum-form terms of unit parameters of the last link, (N, 2, 4, n).

        For k over the last link's mass and first moments (m, hx, hy, hz),
        ``[:, 0, k]`` is :math:`\\partial p / \\partial \\pi_k` (Eq. 22) and ``[:, 1, k]``
        :math:`\\partial (C^T\\dot q - g) / \\partial \\pi_k` (Eq. 23): the terms are linear in
        the parameters, so these are the terms of a unit payload parameter, in one
        generated pass (the drift's payload columns, :mod:`ursafe.detection.drift`).
        """
        zero = np.zeros(self.n_params)
        return self._vec(self.gen.payload_terms, [(q, "q"), (qd, "qd")], zero, (2, 4, self.n))

    # ----- the observers' kernels (recursions over the links, parameters hoisted) ----
    def observer_constants(self, pi: np.ndarray) -> tuple[float, ...]:
        """The constants K of the ``observer_*`` kernels for the parameter vector ``pi``.

        Every value of the kernels' recursions that depends on the parameters only
        (composite masses, inertia combinations, ...), computed once per parameter
        vector; the kernels then do only the arithmetic that depends on the sample.
        """
        K: tuple[float, ...] = self.gen.observer_constants(_check_pi(pi, self.n_params))
        return K

    def _observer_pass(
        self,
        kernel: Callable[..., Any],
        arrays: Sequence[tuple[Any, str]],
        K: tuple[float, ...],
        width: int,
        friction_eps: float | None = None,
        sign: bool = True,
    ) -> tuple[np.ndarray, bool]:
        """One pass of an ``observer_*`` kernel over N samples: its (N, width) output.

        The kernel writes each output row straight into the sample-major result through
        a transposed view, in chunks of :data:`OBSERVER_CHUNK` samples with a reused
        work array (no temporaries).
        """
        arrs, single = self._inputs(*arrays)
        N = arrs[0].shape[0]
        cols = [np.ascontiguousarray(x.T) for x in arrs]
        if sign:  # the Coulomb direction of the last input (qd)
            cols.append(smooth_sign(cols[-1], friction_eps))
        res = np.empty((N, width))
        out = res.T
        size = OBSERVER_CHUNK
        work = _work(kernel, N, size)
        for a, b in _chunks(N, size):
            kernel(*(c[:, a:b] for c in cols), K, out[:, a:b], work[:, : b - a])
        return res, single

    def observer_terms(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        pi: np.ndarray | None = None,
        friction_eps: float | None = None,
        constants: tuple[float, ...] | None = None,
    ) -> ObserverTerms:
        """M(q), p = M qd, C(q, qd)^T qd, g(q) and the friction in one fused pass.

        The model terms the disturbance observers use (paper Eq. 13, 22-23), from one
        generated kernel over recursions of the links (velocities outward, the
        subtrees' momenta and composite inertias inward), its parameter-only values
        hoisted into ``constants`` (:meth:`observer_constants`, computed from ``pi``
        when not given). Equal to :meth:`mass_matrix`, :meth:`momentum`,
        :meth:`coriolis_transpose`, :meth:`gravity` and :meth:`friction` to rounding,
        several times faster than those apart. Shapes as :class:`ObserverTerms`
        (without the leading axis for one (n,) sample).
        """
        K = constants if constants is not None else self.observer_constants(_need_pi(pi))
        n = self.n
        res, single = self._observer_pass(
            self.gen.observer_terms, [(q, "q"), (qd, "qd")], K, n * n + 4 * n, friction_eps
        )
        if single:
            res = res[0]
        lead = res.shape[:-1]
        M = res[..., : n * n].reshape(*lead, n, n)
        v = res[..., n * n :].reshape(*lead, 4, n)
        return ObserverTerms(M, v[..., 0, :], v[..., 1, :], v[..., 2, :], v[..., 3, :])

    def observer_inertia(
        self,
        q: np.ndarray,
        pi: np.ndarray | None = None,
        constants: tuple[float, ...] | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """M(q) (N, n, n) and g(q) (N, n) in one fused pass (the composite rigid body
        recursion; the terms of q only)."""
        K = constants if constants is not None else self.observer_constants(_need_pi(pi))
        n = self.n
        res, single = self._observer_pass(
            self.gen.observer_inertia, [(q, "q")], K, n * n + n, sign=False
        )
        if single:
            res = res[0]
        lead = res.shape[:-1]
        return res[..., : n * n].reshape(*lead, n, n), res[..., n * n :]

    def observer_momentum(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        pi: np.ndarray | None = None,
        friction_eps: float | None = None,
        constants: tuple[float, ...] | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """p = M qd, C^T qd - g and the friction in one fused pass (the momentum-based
        observers' terms, Eq. 22-23, without M): three (N, n)."""
        K = constants if constants is not None else self.observer_constants(_need_pi(pi))
        res, single = self._observer_pass(
            self.gen.observer_momentum, [(q, "q"), (qd, "qd")], K, 3 * self.n, friction_eps
        )
        v = (res[0] if single else res).reshape(*res.shape[int(single) : -1], 3, self.n)
        return v[..., 0, :], v[..., 1, :], v[..., 2, :]

    def observer_coriolis(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        pi: np.ndarray | None = None,
        constants: tuple[float, ...] | None = None,
    ) -> np.ndarray:
        """C(q, qd) qd (Eq. 1, the NDOB's Eq. 18) by the generated Newton-Euler recursion
        with qdd = 0: (N, n), equal to :meth:`coriolis` to rounding."""
        K = constants if constants is not None else self.observer_constants(_need_pi(pi))
        res, single = self._observer_pass(
            self.gen.observer_coriolis, [(q, "q"), (qd, "qd")], K, self.n, sign=False
        )
        return res[0] if single else res

    def coriolis(self, q: np.ndarray, qd: np.ndarray, pi: np.ndarray) -> np.ndarray:
        """Coriolis and centrifugal torque C(q, qd) qd (paper Eq. 1): (N, n)."""
        return self._vec(self.gen.coriolis, [(q, "q"), (qd, "qd")], pi)

    def coriolis_transpose(self, q: np.ndarray, qd: np.ndarray, pi: np.ndarray) -> np.ndarray:
        """C(q, qd)^T qd (paper Eq. 23), with Mdot = C + C^T: (N, n)."""
        return self._vec(self.gen.coriolis_transpose, [(q, "q"), (qd, "qd")], pi)

    def gravity(self, q: np.ndarray, pi: np.ndarray) -> np.ndarray:
        """Gravity torque g(q) (paper Eq. 1): (N, n)."""
        return self._vec(self.gen.gravity, [(q, "q")], pi)

    def friction(
        self, qd: np.ndarray, pi: np.ndarray, friction_eps: float | None = None
    ) -> np.ndarray:
        """Friction F(qd) = fv qd + fc sign(qd) + f0 (paper Eq. 3): (N, n).

        ``friction_eps``: None for sign(qd), else tanh(qd / friction_eps)
        (:func:`smooth_sign`).
        """
        (qd_b,), single = self._inputs((qd, "qd"))
        P = _check_pi(pi, self.n_params)
        r = np.asarray(P).reshape(self.n, PARAMS_PER_LINK)
        F = r[:, 11] * qd_b + r[:, 12] * smooth_sign(qd_b, friction_eps) + r[:, 13]
        return F[0] if single else F

    def inverse_dynamics(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        qdd: np.ndarray,
        pi: np.ndarray,
        friction_eps: float | None = None,
    ) -> np.ndarray:
        """Joint torques tau = Y(q, qd, qdd) pi (paper Eq. 1-2): (N, n)."""
        P = np.asarray(_check_pi(pi, self.n_params))
        Yt = self.regressor_T(q, qd, qdd, friction_eps)
        tau = np.einsum("pjk,p->kj", Yt, P)
        return tau[0] if np.asarray(q).ndim == 1 else tau

    # ----- kinematics ---------------------------------------------------
    def fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Link frames in the base: R (N, n+1, 3, 3), p (N, n+1, 3); last = tool frame."""
        (qb,), single = self._inputs((q, "q"))
        Rs, ps = link_frames(self.chain, qb)
        return (Rs[0], ps[0]) if single else (Rs, ps)

    def point_jacobian(self, q: np.ndarray, link: int, point: np.ndarray) -> np.ndarray:
        """Linear-velocity Jacobian (N, 3, n) of a point fixed in link ``link``.

        ``link`` is 1-based (1..n; n+1 = the tool frame); ``point`` is in that
        link's frame. The external joint torque of a force F (base frame) at that
        point is ``J.T @ F``.
        """
        if not 1 <= link <= self.n + 1:
            raise InputError(f"link must be in 1..{self.n + 1}, got {link}")
        single = np.asarray(q).ndim == 1
        Rs, ps = self.fk(np.atleast_2d(q))
        J = point_jacobian(self.chain, Rs, ps, link, point)
        return J[0] if single else J

    # ----- base parameters ----------------------------------------------
    def base(self, seed: int = 0, n_samples: int = 50) -> BaseModel:
        """Base parameters (Gautier 1991 QR), cached per (seed, n_samples)."""
        from ursafe.model.base import compute_base

        key = (seed, n_samples)
        cache = self.__dict__.setdefault("_base_cache", {})
        if key not in cache:
            cache[key] = compute_base(self, seed=seed, n_samples=n_samples)
        return cache[key]


def _chunks(n_samples: int, size: int | None = None) -> list[tuple[int, int]]:
    """(start, stop) of equal chunks of at most ``size`` (CHUNK) samples covering
    ``n_samples``.

    Equal chunks rather than CHUNK-sized ones and a short remainder: the cost of a
    kernel call is its Python overhead per operation plus the work per sample, so a
    short last chunk would pay the full overhead for few samples.
    """
    k = max(1, -(-n_samples // (size or CHUNK)))
    edges = np.linspace(0, n_samples, k + 1).round().astype(int).tolist()
    return list(zip(edges[:-1], edges[1:], strict=True))


#: per-thread work arrays of the in-place kernels, reused between calls: a fresh
#: multi-megabyte array costs its page faults on every call (~12 % of a short log)
_WORK = threading.local()


def _work(kernel: Callable[..., Any], n_samples: int, chunk: int | None = None) -> np.ndarray:
    """The work array of an in-place generated kernel, for chunks of up to ``chunk``
    (CHUNK) samples.

    One array per kernel and thread (at most ``nbuf x CHUNK`` floats), grown on demand
    and reused; the kernels overwrite every row before reading it.
    """
    size = max(b - a for a, b in _chunks(n_samples, chunk)) if n_samples else 0
    nbuf = int(getattr(kernel, "nbuf", 0))
    cache = getattr(_WORK, "arrays", None)
    if cache is None:
        cache = _WORK.arrays = {}
    key = (getattr(kernel, "__module__", ""), getattr(kernel, "__name__", ""), nbuf)
    w = cache.get(key)
    if w is None or w.shape[1] < size:
        w = cache[key] = np.empty((nbuf, size))
    return w[:, :size]


def stack_torque(tau: np.ndarray) -> np.ndarray:
    """Stack (N, n) torques joint by joint, matching :meth:`Robot.observation_matrix`."""
    return np.asarray(tau, dtype=float).T.ravel()


_CACHE: dict[str, Robot] = {}


def resolve_robot_path(urdf: str | os.PathLike[str] | None) -> Path:
    """A URDF path, or a built-in robot's name (``"ur5e"``), as the URDF file to read."""
    if urdf is None:
        return DEFAULT_URDF
    p = Path(urdf)
    if str(urdf).strip().lower() in BUILTIN_ROBOTS and not p.is_file():
        return robot_urdf(str(urdf))
    return p


def load_robot(urdf: str | os.PathLike[str] | None = None, tip: str | None = None) -> Robot:
    """Load a robot from its URDF or by name (default: the UR10e, ``configs/ur10e.urdf``).

    Parameters
    ----------
    urdf : a URDF path, or a built-in robot's name (``ur3e ur5e ur10e ur16e ur20 ur30``)
    tip : the link the chain ends at (see :func:`ursafe.model.urdf.load_urdf`)

    The generated model module is ``ursafe/model/_generated_<name>.py`` when its
    recorded URDF hash matches (the UR10e); otherwise the model is derived and
    generated into ``~/.cache/ursafe`` on first use (about 10 s for a 6-DoF arm) and
    reused from there.
    """
    path = resolve_robot_path(urdf)
    chain = load_urdf(path, tip=tip)
    if chain.sha256 in _CACHE:
        return _CACHE[chain.sha256]

    def current(mod: ModuleType) -> bool:  # generated from this URDF by this generator
        return (
            getattr(mod, "URDF_SHA256", None) == chain.sha256
            and getattr(mod, "GENERATOR_VERSION", None) == GENERATOR_VERSION
        )

    gen_file = generated_path(chain.name)
    gen = None
    if gen_file.exists():
        mod = load_generated(gen_file)
        if current(mod):
            gen = mod
    if gen is None:
        from ursafe.io import write_text
        from ursafe.model.generate import generate_module_source

        cache_dir = Path(os.environ.get("URSAFE_CACHE", Path.home() / ".cache" / "ursafe"))
        # the generator version is part of the name: a module an older ursafe wrote
        # (other kernel signatures) is never picked up
        cached = cache_dir / f"model_{chain.sha256[:16]}_g{GENERATOR_VERSION}.py"
        if not cached.exists():
            write_text(cached, generate_module_source(path, tip=tip))
        gen = load_generated(cached)
    robot = Robot(chain=chain, gen=gen, gravity_vector=tuple(gen.GRAVITY))
    _CACHE[chain.sha256] = robot
    return robot


def load_robot_config(model: Settings | ModelSection) -> Robot:
    """The robot of the settings: ``[model] urdf`` or ``robot`` (``--robot``), and ``tip``.

    Every command that loads the robot goes through this (and
    :func:`ursafe.config.urdf_path`), so ``--robot ARM``, ``[model] robot`` and
    ``[model] urdf`` mean the same everywhere.

    Parameters
    ----------
    model : Settings or ModelSection
        The settings or their ``[model]`` section.
    """
    return load_robot(urdf_path(model), tip=model_tip(model))

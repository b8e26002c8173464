"""Base parameters by QR decomposition with column pivoting (Gautier 1991).

The regressor Y (paper Eq. 2) has zero and linearly dependent columns. Stacking it
over random samples into W and factorising ``W P = Q R`` gives its numerical rank
r; the first r pivoted columns are independent (the *base* columns, here kept in
their natural order), the others depend on them:

    W_d = W_b beta,    pi_b = pi_i + beta pi_d,    Y_b pi_b = Y pi

with pi_i / pi_d the standard parameters of the independent / dependent columns.
The bijection of Sousa & Cortesao (2014),

    [pi_b; pi_d] = [[I, beta], [0, I]] [pi_i; pi_d]  <=>  pi_i = pi_b - beta pi_d,

maps base plus dependent parameters back to a complete standard parameter
vector; it is what the physically consistent estimation (paper Eq. 7-8) uses.

Friction columns (fv, fc, f0 of each joint) are never combined with anything:
fv multiplies qd_i, fc sign(qd_i), f0 is a constant on joint i alone, so each of
the 3n friction columns is independent and is always a base column.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.linalg

from ursafe.errors import InputError
from ursafe.model.symbolic import PARAMS_PER_LINK

if TYPE_CHECKING:
    from ursafe.model.robot import Robot
    from ursafe.settings import Settings
    from ursafe.settings.pipeline import ModelSection


@dataclass
class BaseModel:
    """The base-parameter reduction of a robot's regressor.

    Attributes
    ----------
    idx_base : indices of the base (independent) columns of Y, ascending
    idx_dep : indices of the dependent columns (including identically zero ones)
    beta : (n_base, n_dep) with W_dep = W_base @ beta
    names : readable combination for each base parameter
    seed, n_samples : the random sample set that fixed the column choice
    """

    robot: Robot = field(repr=False)
    idx_base: np.ndarray
    idx_dep: np.ndarray
    beta: np.ndarray
    names: list[str]
    seed: int
    n_samples: int
    singular_values: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))

    @property
    def n_base(self) -> int:
        return len(self.idx_base)

    @property
    def friction_mask(self) -> np.ndarray:
        """True for the base columns that are friction (fv, fc, f0) columns."""
        return (self.idx_base % PARAMS_PER_LINK) >= 11

    @property
    def n_base_rigid(self) -> int:
        """Base parameters other than friction (rigid body + rotor inertia)."""
        return int(np.sum(~self.friction_mask))

    @property
    def mapping(self) -> np.ndarray:
        """K (n_base, n_params) with pi_b = K pi (standard -> base)."""
        K = np.zeros((self.n_base, self.robot.n_params))
        K[np.arange(self.n_base), self.idx_base] = 1.0
        K[:, self.idx_dep] = self.beta
        return K

    def to_base(self, pi: np.ndarray) -> np.ndarray:
        """Base parameters pi_b = pi_i + beta pi_d of a standard parameter vector."""
        pi = np.asarray(pi, dtype=float)
        return pi[..., self.idx_base] + pi[..., self.idx_dep] @ self.beta.T

    def to_standard(self, pi_b: np.ndarray, pi_d: np.ndarray | None = None) -> np.ndarray:
        """The Sousa-Cortesao bijection: standard parameters from (pi_b, pi_d).

        With ``pi_d`` omitted the dependent parameters are set to zero.
        """
        pi_b = np.asarray(pi_b, dtype=float)
        pi_d = np.zeros(len(self.idx_dep)) if pi_d is None else np.asarray(pi_d, dtype=float)
        pi = np.zeros(self.robot.n_params)
        pi[self.idx_dep] = pi_d
        pi[self.idx_base] = pi_b - self.beta @ pi_d
        return pi

    def regressor(
        self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, friction_eps: float | None = None
    ) -> np.ndarray:
        """Base regressor Y_b (N, n, n_base) with Y_b pi_b = Y pi."""
        Y = self.robot.regressor(q, qd, qdd, friction_eps)
        return Y[..., self.idx_base]

    def observation_matrix(
        self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray, friction_eps: float | None = None
    ) -> np.ndarray:
        """Base observation matrix W_b (paper Eq. 5), rows grouped by joint."""
        return self.robot.observation_matrix(q, qd, qdd, self.idx_base, friction_eps)

    def to_dict(self) -> dict[str, Any]:
        names = self.robot.param_names
        return {
            "n_base": self.n_base,
            "n_base_rigid": self.n_base_rigid,
            "n_friction": int(np.sum(self.friction_mask)),
            "seed": self.seed,
            "n_samples": self.n_samples,
            "idx_base": self.idx_base.tolist(),
            "idx_dep": self.idx_dep.tolist(),
            "base_columns": [names[i] for i in self.idx_base],
            "dependent_columns": [names[i] for i in self.idx_dep],
            "beta": self.beta.tolist(),
            "combinations": self.names,
        }


def _combination(
    k: int,
    bm_idx: np.ndarray,
    idx_dep: np.ndarray,
    beta: np.ndarray,
    names: Sequence[str],
    tol: float = 1e-10,
) -> str:
    terms = [names[bm_idx[k]]]
    for d, coef in zip(idx_dep, beta[k], strict=True):
        if abs(coef) < tol:
            continue
        sign = "-" if coef < 0 else "+"
        a = abs(coef)
        if abs(a - 1.0) < 1e-9:
            terms.append(f"{sign} {names[d]}")
        else:
            terms.append(f"{sign} {a:.6g}*{names[d]}")
    return " ".join(terms)


def random_samples(robot: Robot, n_samples: int, seed: int) -> tuple[np.ndarray, ...]:
    """Random joint states used for the numerical base-parameter computation."""
    rng = np.random.default_rng(seed)
    n = robot.n
    q = rng.uniform(-np.pi, np.pi, (n_samples, n))
    qd = rng.uniform(-2.0, 2.0, (n_samples, n))
    qdd = rng.uniform(-5.0, 5.0, (n_samples, n))
    return q, qd, qdd


def pivot_columns(W: np.ndarray, rtol: float = 1e-8) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Independent and dependent columns of ``W`` by pivoted QR (sorted indices, |R_ii|).

    Ties: columns that enter the dynamics only together (the rotor inertia J1 and Izz1
    of the first link, Ixx and Iyy of a link whose joint axis is parallel to the next
    one's) have equal residual norms at a pivoting step, and the rounding of the
    machine's BLAS kernels would pick one of them, so another CPU would choose other
    base columns. A relative weight of 1e-6 (far above rounding, far below any real
    difference of column norms) breaks such ties in favour of the higher index (J
    before the link inertia it adds to), so the choice does not depend on the machine.
    """
    P = W.shape[1]
    tie = 1.0 + 1e-6 * np.arange(1, P + 1) / P
    _, R, piv = scipy.linalg.qr(W * tie, mode="economic", pivoting=True)
    d = np.abs(np.diag(R))
    rank = int(np.sum(d > rtol * d[0]))
    return np.sort(piv[:rank]), np.sort(piv[rank:]), d


def compute_base(robot: Robot, seed: int = 0, n_samples: int = 50, rtol: float = 1e-8) -> BaseModel:
    """Base parameters of ``robot`` by pivoted QR on ``n_samples`` random samples.

    Parameters
    ----------
    robot : ursafe.model.Robot
    seed : seed of the random samples (fixes which columns are chosen)
    n_samples : number of random samples stacked (each gives n rows)
    rtol : numerical-rank tolerance relative to the largest |R_ii|
    """
    if n_samples * robot.n < robot.n_params:
        raise InputError(
            f"base parameters: {n_samples} samples give {n_samples * robot.n} rows,"
            f" fewer than the {robot.n_params} columns"
        )
    q, qd, qdd = random_samples(robot, n_samples, seed)
    W = robot.observation_matrix(q, qd, qdd)
    idx_base, idx_dep, d = pivot_columns(W, rtol)
    rank = idx_base.size
    # identically zero columns are dependent with beta = 0
    Wb = W[:, idx_base]
    beta, *_ = np.linalg.lstsq(Wb, W[:, idx_dep], rcond=None)
    beta[np.abs(beta) < 1e-12] = 0.0
    resid = np.linalg.norm(Wb @ beta - W[:, idx_dep]) / max(float(np.linalg.norm(W)), 1e-300)
    if resid > 1e-8:  # pragma: no cover - a sign the rank decision was wrong
        raise InputError(f"base parameters: dependent columns not reproduced (residual {resid})")
    names = robot.param_names
    combos = [_combination(k, idx_base, idx_dep, beta, names) for k in range(rank)]
    return BaseModel(
        robot=robot,
        idx_base=idx_base,
        idx_dep=idx_dep,
        beta=beta,
        names=combos,
        seed=seed,
        n_samples=n_samples,
        singular_values=d,
    )


#: The defaults of ``[model] base_seed`` and ``[model] base_samples``.
BASE_SEED = 0
BASE_SAMPLES = 50


def base_sampling(
    model: Settings | ModelSection, seed: int | None = None, n_samples: int | None = None
) -> tuple[int, int]:
    """``(seed, n_samples)`` of the random samples :func:`compute_base` stacks.

    From ``[model] base_seed`` and ``base_samples`` (their defaults are
    :data:`BASE_SEED`, :data:`BASE_SAMPLES`); ``seed`` and ``n_samples`` given win.
    The base-column choice, and so cond(W_b) and the base parameters, depend on them.

    Parameters
    ----------
    model : Settings or ModelSection
        The settings or their ``[model]`` section.
    seed, n_samples : int, optional
        Given: they win over the section's.
    """
    from ursafe.settings import Settings

    section = model.model if isinstance(model, Settings) else model
    seed = section.base_seed if seed is None else seed
    n_samples = section.base_samples if n_samples is None else n_samples
    return seed, n_samples

"""Physical consistency of inertial parameters (paper Eq. 7-8).

For link i with inertia I about its frame origin, first moment h = m c and mass m:

* physical consistency (Wensing et al. 2017; Sousa & Cortesao 2019), Eq. (8):
  the pseudo-inertia ``[[tr(I)/2 * 1 - I, h], [h^T, m]]`` is positive definite
  (this is the triangle inequality on the principal moments plus m > 0);
* semi-physical consistency (Sousa & Cortesao 2014), Eq. (7): the spatial inertia
  ``[[I, S(h)^T], [S(h), m 1]]`` is positive definite.

Both are linear in the parameters, hence LMIs for the SDP estimator.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ursafe.model.symbolic import PARAMS_PER_LINK


def _parts(p10: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    Ixx, Ixy, Ixz, Iyy, Iyz, Izz, hx, hy, hz, m = p10
    inertia = np.array([[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]])
    return inertia, np.array([hx, hy, hz]), m


def pseudo_inertia(p10: np.ndarray) -> np.ndarray:
    """The 4x4 matrix of paper Eq. (8) for ten parameters [Ixx..Izz, hx, hy, hz, m]."""
    inertia, h, m = _parts(np.asarray(p10, dtype=float))
    out = np.zeros((4, 4))
    out[:3, :3] = 0.5 * np.trace(inertia) * np.eye(3) - inertia
    out[:3, 3] = h
    out[3, :3] = h
    out[3, 3] = m
    return out


def skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def spatial_inertia(p10: np.ndarray) -> np.ndarray:
    """The 6x6 matrix of paper Eq. (7)."""
    inertia, h, m = _parts(np.asarray(p10, dtype=float))
    S = skew(h)
    return np.block([[inertia, S.T], [S, m * np.eye(3)]])


def consistency_report(pi: np.ndarray, n: int) -> list[dict[str, Any]]:
    """Per link: smallest eigenvalue of Eq. (8) and Eq. (7) matrices, and J, fv, fc signs."""
    out = []
    for i in range(n):
        b = PARAMS_PER_LINK * i
        p10 = pi[b : b + 10]
        out.append(
            {
                "link": i + 1,
                "min_eig_eq8": float(np.linalg.eigvalsh(pseudo_inertia(p10)).min()),
                "min_eig_eq7": float(np.linalg.eigvalsh(spatial_inertia(p10)).min()),
                "J": float(pi[b + 10]),
                "fv": float(pi[b + 11]),
                "fc": float(pi[b + 12]),
            }
        )
    return out

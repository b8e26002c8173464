"""Band-pass filtered-dynamics observer (Ho and Song 2013; paper §2.3, after Eq. 31-35).

The filtered-dynamics observer (:mod:`ursafe.observers.filtered`) filters both sides
of Eq. (13) with the low-pass :math:`F(s) = \\omega/(s+\\omega)`. Ho and Song (2013)
use a second-order **band-pass** instead, so that the slow part of the estimate
(the model error that follows the robot's motion) is removed as well as the noise,
and a tighter threshold catches fast collisions. Here

.. math::
    B(s) = \\frac{\\omega_h\\, s}{(s + \\omega_l)(s + \\omega_h)}
         = \\underbrace{\\frac{\\omega_h}{s + \\omega_h}}_{F(s),\\ \\omega = \\omega_h}
           \\cdot \\underbrace{\\frac{s}{s + \\omega_l}}_{H(s)},
    \\qquad 0 < \\omega_l < \\omega_h,

two real poles: the corner frequencies :math:`\\omega_l` (``low``, the high-pass
edge) and :math:`\\omega_h` (``high``, the low-pass edge) [rad/s]. Its peak gain, at
:math:`\\sqrt{\\omega_l\\omega_h}`, is :math:`\\omega_h/(\\omega_l+\\omega_h)`
(close to 1 when :math:`\\omega_l \\ll \\omega_h`); at DC it is 0.

Derivation (the band-pass version of Eq. 33-35)
-----------------------------------------------
With :math:`p = \\hat M\\dot q` and :math:`\\dot{\\hat M} = \\hat C + \\hat C^T`,
Eq. (13) reads :math:`\\tau_d = \\dot p - u`, :math:`u = \\tau + \\hat C^T\\dot q -
\\hat g - \\hat F` (the momentum input of Eq. 23). Convolving with the impulse
response :math:`b(t) = \\mathcal L^{-1}B` and integrating :math:`b * \\dot p` by parts,
as Eq. (33) does for :math:`f`:

.. math::
    b * \\dot p = \\dot b * p + b(0)\\,p - b(t)\\,p(0),
    \\qquad b(0) = \\lim_{s\\to\\infty} sB(s) = \\omega_h ,

so that, the initial-condition term :math:`b(t)p(0)` being absorbed by the
initialisation below,

.. math::
    b * \\hat\\tau_d = \\dot b * p + \\omega_h\\, p
    + b * \\{\\hat F(\\dot q) + \\hat g(q) - \\hat C^T\\dot q - \\tau\\}   \\qquad (35_{BP})

with :math:`\\dot b` the impulse response of the stable, proper filter

.. math::
    B_2(s) = sB(s) - \\omega_h
           = -\\frac{\\omega_h\\left((\\omega_l + \\omega_h)s + \\omega_l\\omega_h\\right)}
                   {(s + \\omega_l)(s + \\omega_h)}
    \\qquad (34_{BP})

-- the exact analogues of Eq. (35) and of :math:`F_2 = sF - \\omega` (Eq. 34), still
free of the acceleration. Because :math:`B = H\\,F`, (35\\ :sub:`BP`) is also the
filtered-dynamics estimate of Eq. (35) with :math:`\\omega = \\omega_h`, passed
through the first-order high-pass :math:`H(s) = s/(s+\\omega_l)`: that cascade is
what is implemented. As the paper warns, the band-pass changes the estimate: a
constant external torque decays like :math:`e^{-\\omega_l t}` (the estimate is no
longer the torque, so it cannot serve e.g. collision localisation) and a slow push is
attenuated; it is a *detection* signal for fast collisions.

Discretisation
--------------
Both sections by the bilinear (Tustin) transform, recomputed every step for
jittering time stamps:

* the low-pass section is :func:`ursafe.observers.filtered.filtered_step` (the two
  Tustin filters :math:`F`, :math:`F_2` of Eq. 35, :math:`a = \\omega_h\\Delta t/2`),
  whose output is :math:`z_k`;
* the high-pass :math:`H` gives, with :math:`a_l = \\omega_l\\Delta t/2`,
  :math:`\\hat\\tau_{d,k} = \\frac{1-a_l}{1+a_l}\\hat\\tau_{d,k-1}
  + \\frac{1}{1+a_l}(z_k - z_{k-1})`.

For a fixed step, Tustin maps a product of transfer functions to the product of
the discrete ones, so the cascade *is* the bilinear transform of :math:`B(s)` (and
of the combination (35\\ :sub:`BP`)). The batch replay solves the two first-order
recurrences in turn with :func:`~ursafe.observers._recurrence.linear_recurrence`
(equal to the streaming :meth:`BandPassObserver.step` to ~1e-12).

Initialisation: the low-pass section as in the filtered observer (steady state at the
quasi-static disturbance), the high-pass in steady state at that value, so
:math:`\\hat\\tau_d(0) = 0`: "no collision", and no transient at the start.

Both corners may be given per joint (lists of n values).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ursafe.errors import InputError
from ursafe.observers._recurrence import linear_recurrence
from ursafe.observers.base import LogTerms, Observer, vector_param
from ursafe.observers.dynamics import DynamicsModel
from ursafe.observers.filtered import filtered_replay, filtered_step

__all__ = ["BandPassObserver", "bandpass_replay", "highpass_replay", "highpass_step"]


def highpass_step(
    z_prev: np.ndarray, y_prev: np.ndarray, z: np.ndarray, low: np.ndarray, dt: float
) -> np.ndarray:
    """One Tustin step of :math:`H(s) = s/(s+\\omega_l)`: the new output."""
    a = 0.5 * low * dt
    return ((1.0 - a) * y_prev + (z - z_prev)) / (1.0 + a)


def highpass_replay(t: np.ndarray, z: np.ndarray, low: np.ndarray) -> np.ndarray:
    """Batch :func:`highpass_step` over a series ``z`` (N, n), started at 0."""
    N, n = z.shape
    if N == 1:
        return np.zeros((1, n))
    dt = np.zeros((N, 1))
    dt[1:, 0] = np.diff(t)
    a = 0.5 * low * dt
    c = 1.0 / (1.0 + a)
    k1 = (1.0 - a) * c
    w = np.zeros((N, n))
    w[1:] = c[1:] * (z[1:] - z[:-1])
    return linear_recurrence(k1, w, np.zeros(n))


def bandpass_replay(
    t: np.ndarray, p: np.ndarray, u: np.ndarray, low: np.ndarray, high: np.ndarray
) -> np.ndarray:
    """Batch band-pass observer: Eq. (35) at ``high``, then the high-pass at ``low``."""
    return highpass_replay(t, filtered_replay(t, p, u, high), low)


class BandPassObserver(Observer):
    """Band-pass filtered-dynamics observer (35\\ :sub:`BP`), Tustin, two corners.

    Parameters
    ----------
    model : DynamicsModel
        The identified model.
    low : float or array_like (n,)
        :math:`\\omega_l` [rad/s], the high-pass corner (removes the slow model error).
    high : float or array_like (n,)
        :math:`\\omega_h` [rad/s], the low-pass corner (the filtered observer's
        cut-off; removes the noise). Must exceed ``low`` on every joint.

    Attributes
    ----------
    omega_l, omega_h : (n,) corners. x1, y1, x2, y2 : state of the Eq. (35) section.
    z : (n,) its last output. tau_d_hat : (n,) last estimate (the high-pass output).
    """

    name = "bandpass"
    positive = frozenset({"low", "high"})
    equations = "Eq. 31-35 (band-pass, Ho & Song 2013)"

    def __init__(self, model: DynamicsModel, low: Any = 2.0, high: Any = 60.0) -> None:
        super().__init__(model)
        self.omega_l = vector_param(low, self.n, "bandpass.low", positive=True)
        self.omega_h = vector_param(high, self.n, "bandpass.high", positive=True)
        if np.any(self.omega_l >= self.omega_h):
            raise InputError(
                f"bandpass: low {self.omega_l.tolist()} must be below high "
                f"{self.omega_h.tolist()} on every joint"
            )
        z = np.zeros(self.n)
        self.x1, self.y1, self.x2, self.y2, self.z, self.tau_d_hat = z, z, z, z, z, z

    @property
    def params(self) -> dict[str, Any]:
        return {"low": self.omega_l.tolist(), "high": self.omega_h.tolist()}

    def _init(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray) -> np.ndarray:
        p = self._p1(q, qd)
        x = -self._u1(q, qd, tau)
        self.x1, self.y1 = x, x.copy()  # F in steady state
        self.x2, self.y2 = p, -self.omega_h * p  # F2 in steady state (DC gain -omega_h)
        self.z = self.y2 + self.omega_h * p + self.y1  # = x, the quasi-static disturbance
        self.tau_d_hat = np.zeros(self.n)  # H in steady state: no DC
        return self.tau_d_hat

    def _step(self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray, dt: float) -> np.ndarray:
        p = self._p1(q, qd)
        x = -self._u1(q, qd, tau)
        self.y1, self.y2 = filtered_step(self.x1, self.y1, self.x2, self.y2, x, p, self.omega_h, dt)
        self.x1, self.x2 = x, p
        z = self.y2 + self.omega_h * p + self.y1
        self.tau_d_hat = highpass_step(self.z, self.tau_d_hat, z, self.omega_l, dt)
        self.z = z
        return self.tau_d_hat

    def _replay(self, t: np.ndarray, terms: LogTerms) -> np.ndarray:
        return bandpass_replay(t, terms.p, terms.u, self.omega_l, self.omega_h)

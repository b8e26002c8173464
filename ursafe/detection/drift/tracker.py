"""The drift estimate of one detector, block by block (:class:`DriftTracker`), and its
removal from a whole estimate (:func:`adapt_estimate`)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ursafe.detection.drift.report import DriftReport, build_report, significance
from ursafe.detection.drift.settings import DriftSettings
from ursafe.errors import InputError

__all__ = ["SHRINK", "DriftTracker", "adapt_estimate"]

#: A change of the drift estimate is removed only beyond this many standard deviations.
SHRINK = 1.0


def _priors(names: list[str], st: DriftSettings) -> np.ndarray:
    """Prior precision of every drift column."""
    prior = np.empty(len(names))
    for k, name in enumerate(names):
        if name.startswith("friction"):
            prior[k] = 1.0 / st.prior_friction**2
        elif name.startswith("viscous"):  # the viscous share apart: a smaller change
            prior[k] = 1.0 / (st.prior_friction / 3) ** 2
        elif name == "mass":
            prior[k] = 1.0 / st.prior_mass**2
        else:
            prior[k] = 1.0 / (0.2 * st.prior_mass) ** 2
    return prior


class DriftTracker:
    """The drift estimate of one detector, block by block (offline and live alike).

    Samples are grouped in blocks of ``update_period`` seconds from the first sample's
    time. Within a block the estimate is fixed: every sample's adapted estimate is
    :math:`\\hat\\tau_d - \\Phi \\theta_{applied}` (:meth:`correct`, usable sample by
    sample); at the end of the block the block's samples update the estimate
    (:meth:`learn`). :func:`adapt_estimate` (offline) and the live detector run the
    same two methods, so ``monitor`` removes what ``detect`` removes.

    Parameters
    ----------
    names : the P column names (:func:`drift_regressor_names`).
    half : (n,) half-widths of the detector's static bounds [N m]: the joints' weights.
    settings : :class:`DriftSettings`. warmup : the detection warm-up [s].
    theta0, spread0 : the calibration's drift and spread (:func:`adapt_estimate`).
    detector : its label.
    """

    def __init__(
        self,
        names: list[str],
        half: np.ndarray,
        settings: DriftSettings,
        warmup: float,
        theta0: Any = None,
        spread0: Any = None,
        detector: str = "detector",
    ) -> None:
        P = len(names)
        self.names, self.st, self.warmup, self.detector = list(names), settings, warmup, detector
        self.prior = _priors(self.names, settings)
        self.w = 1.0 / np.maximum(np.asarray(half, dtype=float), 1e-9) ** 2
        self.th0 = np.zeros(P) if theta0 is None else np.asarray(theta0, dtype=float)
        if self.th0.shape != (P,):
            raise InputError(f"drift: {self.th0.size} calibration values for {P} drift columns")
        self.sp0 = np.zeros(P) if spread0 is None else np.asarray(spread0, dtype=float)
        if self.sp0.shape != (P,):
            raise InputError(f"drift: {self.sp0.size} calibration spreads for {P} drift columns")
        self.reset()

    def reset(self) -> None:
        """Start again (a new log, a reconnection): the calibration's drift."""
        P = len(self.names)
        self.A, self.b = np.zeros((P, P)), np.zeros(P)
        self.theta = self.th0.copy()
        self.cov_diag = 1.0 / self.prior
        self.applied = self.th0.copy()
        self.candidate = self.th0.copy()
        self.err0 = self.err1 = 0.0
        self.t0: float | None = None
        self.block = 0
        self.last_out = -np.inf
        self.frozen = 0.0
        self.first: dict[str, float] = {}
        self.spread = np.zeros(P)
        self.max_correction: np.ndarray | None = None

    def block_of(self, t: float) -> int:
        """The block index of time ``t`` (the first call sets the start)."""
        if self.t0 is None:
            self.t0 = float(t)
        return int(math.floor((float(t) - self.t0) / self.st.update_period + 1e-9))

    def correct(self, phi: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Adapted estimate(s) ``r - phi theta_applied``; ``phi`` (..., n, P)."""
        a = r - np.einsum("...np,p->...n", phi, self.applied)
        if a.ndim == 1 or a.shape[0] == 1:  # one sample (the monitor): no reductions
            m = np.abs(r - a).reshape(-1)
            mc = self.max_correction
            self.max_correction = m if mc is None else np.maximum(mc, m)
            return a
        d = np.abs(r - a)
        m = d.reshape(-1, d.shape[-1]).max(axis=0) if d.size else d
        mc = self.max_correction
        self.max_correction = m if mc is None else np.maximum(mc, m)
        return a

    def learn(
        self,
        t: np.ndarray,
        phi: np.ndarray,
        r: np.ndarray,
        a: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
    ) -> None:
        """Update from one block's samples: times (m,), columns (m, n, P), raw and
        adapted estimates (m, n), bounds (m, n)."""
        st = self.st
        assert self.t0 is not None
        t_warm = self.t0 + self.warmup
        if t[-1] >= t_warm:  # the estimate in use after the warm-up
            self.spread = np.maximum(self.spread, np.abs(self.theta - self.th0))
        half = np.maximum(0.5 * (upper - lower), 1e-9)
        wide = st.gate * half
        out = np.any((a < lower - wide) | (a > upper + wide), axis=1)
        if out.any():
            self.last_out = float(t[out][-1])
        finite = np.all(np.isfinite(r), axis=1) & np.all(np.isfinite(phi), axis=(1, 2))
        warm = t < t_warm  # the warm-up: every sample is learnt (none is evaluated)
        ok = finite & (t >= self.t0 + st.settle)
        ok &= warm | (~out & (t - self.last_out > st.hold))
        if not ok.all() and t[-1] >= t_warm:
            self.frozen += float(t[-1] - t[0]) * float(np.mean(~ok))
        lam = math.exp(-(float(t[-1] - t[0]) + 1e-12) / st.time_constant)
        self.A *= lam
        self.b *= lam
        # prequential check of the candidate in use: its prediction error on this block
        # (before learning it) against the calibration's drift alone
        if ok.any():
            e0 = r[ok] - np.einsum("knp,p->kn", phi[ok], self.th0)
            e1 = r[ok] - np.einsum("knp,p->kn", phi[ok], self.candidate)
            self.err0 = lam * self.err0 + float(np.sum(e0**2 * self.w))
            self.err1 = lam * self.err1 + float(np.sum(e1**2 * self.w))
        else:
            self.err0 *= lam
            self.err1 *= lam
        if ok.any() and (t[-1] < t_warm or t[-1] - self.last_out > st.hold):
            Pk = phi[ok]  # (m, n, P)
            Wk = Pk * self.w[None, :, None]
            self.A += np.einsum("knp,knq->pq", Wk, Pk)
            self.b += np.einsum("knp,kn->p", Wk, r[ok])
            prior = self.prior
            H = self.A + np.diag(prior)
            try:
                new = np.linalg.solve(H, self.b + prior * self.th0)
                cov = np.diag(np.linalg.inv(H))
            except np.linalg.LinAlgError:
                new, cov = self.theta, self.cov_diag
            if t[-1] >= t_warm:  # rate limit after the warm-up
                d = np.einsum("knp,p->kn", phi, new - self.theta)
                lim = st.max_rate * st.update_period * half
                ratio = float(np.max(np.abs(d) / lim)) if d.size else 0.0
                if ratio > 1.0:
                    new = self.theta + (new - self.theta) / ratio
            self.theta, self.cov_diag = new, cov
            significance(
                self.theta - self.th0, cov, self.names, st, float(t[-1]), self.first, self.sp0
            )
        # what is removed next: the change from the calibration shrunk (soft threshold)
        # by SHRINK standard deviations or by how far the estimate wandered on the
        # calibration runs themselves, whichever is larger: a change the data do not
        # support, or that the calibration's own conditions produce, removes nothing
        d = self.theta - self.th0
        sd = np.sqrt(np.maximum(self.cov_diag, 0.0))
        shrink = np.maximum(SHRINK * sd, self.sp0)
        self.candidate = self.th0 + np.sign(d) * np.maximum(np.abs(d) - shrink, 0.0)
        # removed only while it predicts the estimate better than no change does
        # (one block ahead, forgetting as the estimate): a wandering estimate is not used
        self.applied = self.candidate if self.err1 < self.err0 else self.th0

    def report(self, n: int) -> DriftReport:
        """The :class:`DriftReport` so far."""
        rep = build_report(
            self.detector, self.theta - self.th0, self.cov_diag, self.names, n, self.st, self.first
        )
        rep.theta = self.theta.tolist()
        rep.spread = self.spread.tolist()
        mc = self.max_correction
        rep.max_correction = [] if mc is None else mc.tolist()
        rep.frozen_time = self.frozen
        return rep


def adapt_estimate(
    t: np.ndarray,
    estimate: np.ndarray,
    phi: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    tracker: DriftTracker,
) -> tuple[np.ndarray, DriftReport]:
    """Remove the estimated drift from a detector's estimate (causal, block-wise:
    :class:`DriftTracker`).

    Parameters
    ----------
    t : (N,) time [s]; estimate : (N, n) the observer's :math:`\\hat\\tau_d`;
    phi : (N, n, P) the drift columns already passed through the observer's response
        (:func:`drift_regressor`, filtered); lower, upper : (N, n) the bounds;
    tracker : a fresh :class:`DriftTracker` of the detector.

    Returns
    -------
    adapted : (N, n) the estimate minus the drift, report : :class:`DriftReport`.
    """
    t = np.asarray(t, dtype=float)
    r = np.asarray(estimate, dtype=float)
    N, n = r.shape
    adapted = np.empty_like(r)
    if N == 0:
        return adapted, tracker.report(n)
    tracker.block_of(t[0])
    blocks = np.floor((t - t[0]) / tracker.st.update_period + 1e-9).astype(int)
    edges = np.flatnonzero(np.diff(blocks)) + 1
    for sl in (slice(a, b) for a, b in zip([0, *edges], [*edges, N], strict=True)):
        a = tracker.correct(phi[sl], r[sl])
        adapted[sl] = a
        tracker.learn(t[sl], phi[sl], r[sl], a, lower[sl], upper[sl])
    return adapted, tracker.report(n)

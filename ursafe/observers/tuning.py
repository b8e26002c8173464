"""Observer tuning from data and by optimisation (paper §3.3.1, §3.3.2).

Two tools, both behind ``ursafe tune`` (:mod:`ursafe.cli.tuning`); the full
derivations are in docs/observer-tuning.md.

Kalman observer covariances from single-joint logs (§3.3.2)
-----------------------------------------------------------
:func:`tune_kalman` identifies the covariances of :class:`~ursafe.observers.kalman.
KalmanObserver` as the paper describes:

* **unmodelled torque** :math:`\\tau_{um}` (Eq. 12): with no collision, Eq. (11)-(13)
  give :math:`\\tau_{um} = \\tau - (\\hat M\\ddot q + \\hat C\\dot q + \\hat F + \\hat g)`
  with :math:`\\tau = \\mathrm{diag}(K)\\,i` (measured current times drive gain). Each
  log moves one joint (found automatically: the largest path :math:`\\int|\\dot q|dt`,
  which must dominate every other joint's); joint ``i``'s variance is taken over the
  samples where joint ``i`` moves (:math:`|\\dot q_i| >` ``rest_velocity``) and every
  other joint is still. Positions are raw, velocities and accelerations are processed
  as for the identification (:func:`ursafe.processing.filtering.process`); the current
  is the raw one by default (that is what the observer's input carries, so its noise
  is part of the process noise), the filtered one on request. Gross outliers (the
  abrupt stop at the end of a run) beyond ``outlier`` robust standard deviations
  (1.4826 MAD) are dropped and counted.
* **velocity noise** :math:`R_{\\dot q}`: the variance of
  :math:`\\Delta\\dot q_i = \\dot q_i - \\bar{\\dot q}_i` over **constant-velocity
  segments**, found automatically in every log and for every joint
  (:func:`constant_velocity_segments`): the velocity smoothed at ``segment_cutoff`` Hz
  is at least ``min_velocity`` in magnitude and its derivative at most
  ``max_acceleration``, for at least ``min_duration`` seconds after dropping ``edge``
  seconds at each end; a candidate is kept only if it is flat, i.e. a quadratic fit of
  the raw velocity varies by at most ``flatness`` times the residual standard
  deviation (this rejects the crests of a sinusoidal swing, which are slow but not
  constant). Per joint the segment variances are pooled (weights :math:`n_s - 1`); a
  joint with no segment gets the pooled value of all segments (reported as
  ``"pooled"``).
* :math:`R_p = \\hat M R_{\\dot q}\\hat M^T` is **not** stored: the observer forms it at
  every sample from ``R_qd`` (Eq. 28, §3.3.2); the result reports its median diagonal
  over the tuning samples.
* The observer's ``Q_p`` is a continuous-time intensity [(N m)² s] (its discrete
  momentum noise is ``Q_p dt``). White :math:`\\tau_{um}` of variance :math:`\\sigma^2`
  held over a sample changes the momentum by :math:`\\tau_{um}\\Delta t`, variance
  :math:`\\sigma^2\\Delta t^2`, hence ``Q_p = var(tau_um) * dt`` with the median
  sample time ``dt`` of the logs.
* The external-torque random walk ``Q_tau`` is the one parameter left to the user.

NDOB gain by the LMI of Eq. (20) (§3.3.1)
-----------------------------------------
With :math:`L = YM^{-1}`, :math:`\\psi = Y\\dot q` (Eq. 19, :math:`Y = X^{-1}`) the error
:math:`e = \\tau_d - \\hat\\tau_d` obeys :math:`\\dot e = -YM^{-1}e`. For
:math:`V = e^TX^TMXe = \\varepsilon^TM\\varepsilon` (:math:`\\varepsilon = Xe`),

.. math:: \\dot V = -\\varepsilon^T(Y + Y^T - \\dot M)\\varepsilon
          \\le -\\varepsilon^T(Y + Y^T - \\xi I)\\varepsilon .

Eq. (20) is the Schur complement of :math:`Y + Y^T - \\xi I - Y^T\\Gamma Y \\succeq 0`,
which makes :math:`\\dot V \\le -e^T\\Gamma e`. :func:`ndob_lmi_gain` solves (cvxpy +
Clarabel), minimising :math:`\\mathrm{tr}\\,Y` (the smallest gains, i.e. the least noise
amplification, that meet the request), for symmetric :math:`Y` (diagonal or full):

* **per-joint rates** :math:`B = \\mathrm{diag}(\\beta_i)`: Eq. (20) with
  :math:`Y^T\\Gamma Y = 2 s B^{1/2}M(q_k)B^{1/2}`, i.e. the LMIs

  .. math:: Y + Y^T - \\xi I \\succeq 2 s B^{1/2} M(q_k) B^{1/2}, \\qquad
            Y + Y^T - \\xi I \\succeq 2 s \\beta_{min} M(q_k)

  at the sampled configurations :math:`q_k` (the samples of
  :func:`~ursafe.observers.ndob.ndob_bounds`, safety factor ``s``). The second makes
  :math:`\\dot V \\le -2\\beta_{min}V`: every error decays at least at
  :math:`\\beta_{min}`. The first sets each joint's own rate: for decoupled inertia it
  reads :math:`y_i \\ge \\xi/2 + s\\beta_i m_{ii}`, i.e. joint ``i`` converges at
  :math:`y_i/m_{ii} \\ge \\beta_i`. With ``inertia="bound"`` :math:`M(q_k)` is replaced by
  the paper's bound :math:`\\sigma_2 I`; for identical rates the minimum is then exactly
  Eq. (21), :math:`Y = (\\xi/2 + \\beta\\sigma_2)I` (each diagonal entry of
  :math:`2Y - \\xi I \\succeq 2\\beta\\sigma_2 I` is at least :math:`2\\beta\\sigma_2`).
* **a given** :math:`\\Gamma` (the paper's literal form): Eq. (20) itself; feasible only
  if :math:`\\xi\\Gamma` is small enough (:math:`\\gamma\\xi \\le 1` for scalars).

The result reports a constant :math:`\\Gamma` with which Eq. (20) holds, the guaranteed
rate :math:`\\min_k\\lambda_{min}(Y - \\xi I/2, M(q_k))` (the decay of
:math:`\\sqrt V`), each joint's own rate :math:`(YM(q)^{-1})_{ii}` (range over the
samples) and the slowest frozen-inertia mode :math:`\\min\\mathrm{Re}\\,\\lambda(YM^{-1})`.
"""

from __future__ import annotations

import math
import os
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ursafe.errors import ExcitationError, InputError, SolverError
from ursafe.observers.base import scalar_param, vector_param
from ursafe.observers.dynamics import DynamicsModel

__all__ = [
    "KalmanTuning",
    "KalmanTuningSettings",
    "LogDiagnostics",
    "NdobLmi",
    "Segment",
    "constant_velocity_segments",
    "eq20_min_eigenvalue",
    "kalman_toml",
    "moving_joint",
    "ndob_lmi_gain",
    "tune_kalman",
]


# ------------------------------------------------------------------------------------------
# Kalman observer: covariances from single-joint logs (§3.3.2)
# ------------------------------------------------------------------------------------------


@dataclass
class KalmanTuningSettings:
    """Settings of :func:`tune_kalman` (see the module docstring).

    Attributes
    ----------
    rest_velocity : rad/s; a joint moves above, is still below (filtered velocity).
    dominance : the moving joint's path must be this many times every other joint's.
    outlier : drop residuals beyond this many robust standard deviations (0 = keep all).
    current : ``"raw"`` (default) or ``"filtered"`` current in :math:`\\tau = K i`.
    min_velocity : rad/s, constant-velocity segments move at least this fast.
    max_acceleration : rad/s², bound of the smoothed acceleration in a segment.
    min_duration : s, shortest segment (after ``edge`` is dropped at each end).
    edge : s dropped at each end of a candidate segment.
    flatness : the quadratic trend of a segment may vary by this many noise std.
    segment_cutoff : Hz, low-pass of the velocity used to find the segments.
    """

    rest_velocity: float = 0.02
    dominance: float = 3.0
    outlier: float = 6.0
    current: str = "raw"
    min_velocity: float = 0.05
    max_acceleration: float = 0.05
    min_duration: float = 0.5
    edge: float = 0.1
    flatness: float = 1.0
    segment_cutoff: float = 2.0

    def check(self) -> KalmanTuningSettings:
        for name in ("rest_velocity", "min_velocity", "max_acceleration", "min_duration"):
            scalar_param(getattr(self, name), f"tune kalman: {name}", positive=True)
        for name in ("outlier", "edge"):
            scalar_param(getattr(self, name), f"tune kalman: {name}", nonneg=True)
        scalar_param(self.flatness, "tune kalman: flatness", positive=True)
        scalar_param(self.segment_cutoff, "tune kalman: segment_cutoff", positive=True)
        if scalar_param(self.dominance, "tune kalman: dominance", positive=True) < 1:
            raise InputError(f"tune kalman: dominance must be >= 1, got {self.dominance}")
        if self.current not in ("raw", "filtered"):
            raise InputError(
                f"tune kalman: current must be 'raw' or 'filtered', got {self.current!r}"
            )
        return self


@dataclass
class Segment:
    """A constant-velocity segment: ``log`` index, ``joint`` (0-based), time span
    ``t0``-``t1`` [s, the log's time base], ``n`` samples, ``mean`` velocity [rad/s],
    ``var`` of :math:`\\dot q - \\bar{\\dot q}` [(rad/s)²], ``trend`` (peak-to-peak of the
    quadratic fit, in noise std)."""

    log: int
    joint: int
    t0: float
    t1: float
    n: int
    mean: float
    var: float
    trend: float

    def to_dict(self) -> dict[str, Any]:
        return {
            "log": self.log,
            "joint": self.joint + 1,
            "t0": self.t0,
            "t1": self.t1,
            "n": self.n,
            "mean": self.mean,
            "var": self.var,
            "trend": self.trend,
        }


@dataclass
class LogDiagnostics:
    """Per-log diagnostics of :func:`tune_kalman` (joint 0-based)."""

    name: str
    joint: int
    dominance: float
    samples: int
    used: int
    outliers: int
    tau_um_mean: float
    tau_um_std: float
    tau_um_std_filtered: float
    segments: int

    def to_dict(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["joint"] = self.joint + 1
        d["dominance"] = None if math.isinf(self.dominance) else self.dominance
        return d


@dataclass
class KalmanTuning:
    """Result of :func:`tune_kalman` (per-joint arrays of length ``n``).

    Attributes
    ----------
    Q_p : momentum process-noise intensity for the observer [(N m)² s] = ``tau_um_var * dt``.
    R_qd : velocity-measurement variance for the observer [(rad/s)²].
    tau_um_var, tau_um_mean : variance [(N m)²] and mean [N m] of :math:`\\tau_{um}`.
    tau_um_samples, tau_um_outliers : samples used / dropped per joint.
    tau_um_source : per joint ``"logs"`` or ``"config"`` (no log moved it; kept value).
    R_qd_segments, R_qd_samples : constant-velocity segments / samples per joint.
    R_qd_source : per joint ``"segments"``, ``"pooled"`` or ``"config"``.
    R_p_median : median diagonal of :math:`R_p = \\hat M R_{\\dot q}\\hat M^T` over the
        tuning samples [(N m s)²].
    dt : median sample time of the logs [s] (``Q_p = var * dt``).
    segments : every segment found. logs : per-log diagnostics. notes : remarks.
    settings : the settings used.
    """

    Q_p: np.ndarray
    R_qd: np.ndarray
    tau_um_var: np.ndarray
    tau_um_mean: np.ndarray
    tau_um_samples: np.ndarray
    tau_um_outliers: np.ndarray
    tau_um_source: list[str]
    R_qd_segments: np.ndarray
    R_qd_samples: np.ndarray
    R_qd_source: list[str]
    R_p_median: np.ndarray
    dt: float
    segments: list[Segment]
    logs: list[LogDiagnostics]
    settings: KalmanTuningSettings
    notes: list[str] = field(default_factory=list)

    @property
    def params(self) -> dict[str, list[float]]:
        """The identified ``[observers.kalman]`` parameters."""
        return {"Q_p": self.Q_p.tolist(), "R_qd": self.R_qd.tolist()}

    def to_dict(self) -> dict[str, Any]:
        return {
            "params": self.params,
            "tau_um_var": self.tau_um_var.tolist(),
            "tau_um_std": np.sqrt(self.tau_um_var).tolist(),
            "tau_um_mean": self.tau_um_mean.tolist(),
            "tau_um_samples": self.tau_um_samples.tolist(),
            "tau_um_outliers": self.tau_um_outliers.tolist(),
            "tau_um_source": self.tau_um_source,
            "R_qd_std": np.sqrt(self.R_qd).tolist(),
            "R_qd_segments": self.R_qd_segments.tolist(),
            "R_qd_samples": self.R_qd_samples.tolist(),
            "R_qd_source": self.R_qd_source,
            "R_p_median": self.R_p_median.tolist(),
            "dt": self.dt,
            "segments": [s.to_dict() for s in self.segments],
            "logs": [d.to_dict() for d in self.logs],
            "settings": dict(self.settings.__dict__),
            "notes": self.notes,
            "not_identified": "Q_tau (external-torque random walk): the one parameter left "
            "to the user",
        }


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Half-open index ranges ``[a, b)`` of the True runs of ``mask``."""
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def _smooth_velocity(
    t: np.ndarray, qd: np.ndarray, cutoff: float, order: int, where: str
) -> tuple[np.ndarray, np.ndarray]:
    """Zero-phase low-passed velocity and its derivative at the log's own time stamps
    (on a uniform grid, as :func:`ursafe.processing.filtering.process` does)."""
    import scipy.interpolate

    from ursafe.processing.filtering import central_difference, lowpass, sampling_rate

    fs = sampling_rate(t)
    grid = t[0] + np.arange(int(np.floor((t[-1] - t[0]) * fs)) + 1) / fs
    v = lowpass(scipy.interpolate.CubicSpline(t, qd, axis=0)(grid), fs, cutoff, order, where)
    a = central_difference(grid, v)
    back = scipy.interpolate.CubicSpline(grid, np.hstack([v, a]), axis=0)(t)
    n = qd.shape[1]
    return back[:, :n], back[:, n:]


def constant_velocity_segments(
    t: Any,
    qd: Any,
    settings: KalmanTuningSettings | None = None,
    log_index: int = 0,
    order: int = 5,
    where: str = "log",
) -> list[Segment]:
    """Constant-velocity segments of every joint of one log (criteria: module docstring).

    Parameters
    ----------
    t : (N,) time [s]. qd : (N, n) measured (raw) velocities [rad/s].
    settings : :class:`KalmanTuningSettings`. log_index : stored in each segment.
    order : Butterworth order of the smoothing.

    Returns
    -------
    list of :class:`Segment`, by joint then time.
    """
    s = (settings or KalmanTuningSettings()).check()
    t = np.asarray(t, dtype=float)
    qd = np.asarray(qd, dtype=float)
    if qd.ndim != 2 or qd.shape[0] != t.shape[0]:
        raise InputError(f"{where}: qd has shape {qd.shape}, expected ({t.shape[0]}, n)")
    v_s, a_s = _smooth_velocity(t, qd, s.segment_cutoff, order, f"{where}: qd")
    out: list[Segment] = []
    for j in range(qd.shape[1]):
        cand = (np.abs(v_s[:, j]) >= s.min_velocity) & (np.abs(a_s[:, j]) <= s.max_acceleration)
        for a, b in _runs(cand):
            sel = np.flatnonzero((t >= t[a] + s.edge) & (t <= t[b - 1] - s.edge))
            if sel.size < 10 or t[sel[-1]] - t[sel[0]] < s.min_duration:
                continue
            tt = t[sel] - t[sel].mean()
            v = qd[sel, j]
            fit = np.polyval(np.polyfit(tt, v, 2), tt)
            noise = float(np.std(v - fit, ddof=3))
            trend = float(np.ptp(fit)) / noise if noise > 0 else math.inf
            if trend > s.flatness:
                continue
            out.append(
                Segment(
                    log=log_index,
                    joint=j,
                    t0=float(t[sel[0]]),
                    t1=float(t[sel[-1]]),
                    n=int(sel.size),
                    mean=float(v.mean()),
                    var=float(np.var(v, ddof=1)),
                    trend=trend,
                )
            )
    return out


def moving_joint(t: Any, qd: Any, dominance: float = 3.0, where: str = "log") -> tuple[int, float]:
    """The joint a single-joint log moves: ``(joint (0-based), path ratio)``.

    The path :math:`\\int|\\dot q_j|dt` of the moving joint must be at least ``dominance``
    times every other joint's (ratio ``inf`` for a one-joint robot).

    Raises
    ------
    InputError
        Nothing moves, or several joints move comparably.
    """
    t = np.asarray(t, dtype=float)
    qd = np.asarray(qd, dtype=float)
    path = np.sum(np.abs(qd[1:]) * np.diff(t)[:, None], axis=0)
    order = np.argsort(path)[::-1]
    k = int(order[0])
    if path[k] <= 0:
        raise InputError(f"{where}: no joint moves; a single-joint log is needed")
    if path.size == 1:
        return k, math.inf
    ratio = float(path[k] / path[order[1]]) if path[order[1]] > 0 else math.inf
    if ratio < dominance:
        raise InputError(
            f"{where}: joints {k + 1} and {int(order[1]) + 1} both move (paths "
            f"{path[k]:.3g} and {path[order[1]]:.3g} rad); a single-joint log moves one joint"
        )
    return k, ratio


def _log_name(log: Any, i: int) -> str:
    src = getattr(log, "source", "") or ""
    return Path(src).name if src else f"log {i + 1}"


def tune_kalman(
    model: DynamicsModel,
    drive_gains: Any,
    logs: Sequence[Any],
    *,
    names: Sequence[str] | None = None,
    joints: Sequence[int | None] | None = None,
    processing: Any = None,
    settings: KalmanTuningSettings | None = None,
    fallback: dict[str, Any] | None = None,
) -> KalmanTuning:
    """Identify the Kalman observer's ``Q_p`` and ``R_qd`` from single-joint logs (§3.3.2).

    Parameters
    ----------
    model : DynamicsModel
        The identified model (with the friction smoothing the observer will use).
    drive_gains : array_like (n,)
        :math:`K` of :math:`\\tau = \\mathrm{diag}(K)\\,i` [N m / A].
    logs : sequence of :class:`~ursafe.experiment.log.Log`
        Raw single-joint logs (``t``, ``q``, ``qd``, ``current``), one joint moving in each;
        several logs may move the same joint (their samples are pooled).
    names : labels of the logs for messages (default: ``log.source`` or ``log k``).
    joints : the moving joint of each log (0-based; ``None`` = find it).
    processing : :class:`~ursafe.processing.filtering.ProcessingConfig` (default: the
        paper's settings) for the velocities, accelerations and filtered currents.
    settings : :class:`KalmanTuningSettings`.
    fallback : ``{"Q_p": ..., "R_qd": ...}`` kept for joints no log identifies; without
        it such a joint is an error.

    Returns
    -------
    KalmanTuning

    Raises
    ------
    InputError
        Bad logs, a log moving several joints, or joints no log covers (no fallback).
    ExcitationError
        No constant-velocity segment in any log (and no fallback), or too few samples.
    """
    from ursafe.processing.filtering import ProcessingConfig, process, signals

    s = (settings or KalmanTuningSettings()).check()
    n = int(model.n)
    K = vector_param(drive_gains, n, "drive gains", positive=True)
    if not logs:
        raise InputError("tune kalman: give at least one single-joint log")
    names = (
        [str(x) for x in names]
        if names is not None
        else [_log_name(g, i) for i, g in enumerate(logs)]
    )
    if len(names) != len(logs):
        raise InputError(f"tune kalman: {len(names)} names for {len(logs)} logs")
    if joints is not None and len(joints) != len(logs):
        raise InputError(f"tune kalman: {len(joints)} joints for {len(logs)} logs")
    cfg = processing or ProcessingConfig()

    residuals: list[list[np.ndarray]] = [[] for _ in range(n)]
    used_logs: list[list[str]] = [[] for _ in range(n)]
    outliers = np.zeros(n, dtype=int)
    segments: list[Segment] = []
    diags: list[LogDiagnostics] = []
    dts: list[np.ndarray] = []
    M_used: list[np.ndarray] = []
    for i, (log, name) in enumerate(zip(logs, names, strict=True)):
        where = name
        t_raw = np.asarray(log.t, dtype=float)
        qd_raw = np.asarray(log.qd, dtype=float)
        cur_raw = np.asarray(log.current, dtype=float)
        if qd_raw.ndim != 2 or qd_raw.shape[1] != n or cur_raw.shape != qd_raw.shape:
            raise InputError(
                f"{where}: qd/current have shapes {qd_raw.shape}/{cur_raw.shape}, expected (N, {n})"
            )
        p = process(log, cfg, where=where)
        sig = signals(p, where=where)
        t = np.asarray(sig.t, dtype=float)
        q = np.asarray(sig.q, dtype=float)
        qd = np.asarray(sig.qd, dtype=float)
        qdd = np.asarray(sig.qdd, dtype=float)
        dts.append(np.diff(t))
        if joints is not None and joints[i] is not None:
            k = int(joints[i])
            if not 0 <= k < n:
                raise InputError(f"{where}: joint {k + 1} out of range 1..{n}")
            ratio = math.nan
        else:
            k, ratio = moving_joint(t, qd, s.dominance, where)
        M = np.asarray(model.mass_matrix(q), dtype=float).reshape(-1, n, n)
        # the friction the observers will use (a nonlinear model's hold state: along t)
        series = getattr(model, "friction_series", None)
        fric = series(t, qd) if series is not None else model.friction(qd)
        tau_model = (
            np.einsum("kij,kj->ki", M, qdd)
            + np.asarray(model.coriolis(q, qd), dtype=float).reshape(-1, n)
            + np.asarray(fric, dtype=float).reshape(-1, n)
            + np.asarray(model.gravity(q), dtype=float).reshape(-1, n)
        )
        cur = np.asarray(p.current, dtype=float) if s.current == "raw" else np.asarray(sig.current)
        r_all = cur[:, k] * K[k] - tau_model[:, k]
        r_filt = np.asarray(sig.current, dtype=float)[:, k] * K[k] - tau_model[:, k]
        others = np.delete(np.arange(n), k)
        mask = np.abs(qd[:, k]) > s.rest_velocity
        if others.size:
            mask &= np.all(np.abs(qd[:, others]) <= s.rest_velocity, axis=1)
        r = r_all[mask]
        n_out = 0
        if s.outlier > 0 and r.size:
            med = np.median(r)
            mad = 1.4826 * np.median(np.abs(r - med))
            if mad > 0:
                keep = np.abs(r - med) <= s.outlier * mad
                n_out = int(np.sum(~keep))
                r = r[keep]
        if r.size < 10:
            raise ExcitationError(
                f"{where}: only {r.size} samples where joint {k + 1} moves alone "
                f"(|qd| > {s.rest_velocity} rad/s); is it a single-joint log?"
            )
        residuals[k].append(r)
        used_logs[k].append(name)
        outliers[k] += n_out
        M_used.append(M[mask])
        segs = constant_velocity_segments(
            t_raw, qd_raw, s, log_index=i, order=cfg.order, where=where
        )
        segments.extend(segs)
        rf = r_filt[mask]
        diags.append(
            LogDiagnostics(
                name=name,
                joint=k,
                dominance=ratio,
                samples=int(t.size),
                used=int(r.size),
                outliers=n_out,
                tau_um_mean=float(np.mean(r)),
                tau_um_std=float(np.std(r, ddof=1)),
                tau_um_std_filtered=float(np.std(rf, ddof=1)) if rf.size > 1 else math.nan,
                segments=len(segs),
            )
        )

    notes: list[str] = []
    fb = fallback or {}
    fb_Q = (
        None if fb.get("Q_p") is None else vector_param(fb["Q_p"], n, "fallback Q_p", nonneg=True)
    )
    fb_R = (
        None
        if fb.get("R_qd") is None
        else vector_param(fb["R_qd"], n, "fallback R_qd", positive=True)
    )
    dt = float(np.median(np.concatenate(dts)))

    var = np.full(n, np.nan)
    mean = np.full(n, np.nan)
    samples = np.zeros(n, dtype=int)
    q_src: list[str] = []
    Q_p = np.empty(n)
    missing = [j for j in range(n) if not residuals[j]]
    if missing and fb_Q is None:
        raise InputError(
            "tune kalman: no single-joint log moves joint(s) "
            f"{', '.join(str(j + 1) for j in missing)}; give one log per joint "
            "(or keep the config's values for those joints)"
        )
    for j in range(n):
        if residuals[j]:
            r = np.concatenate(residuals[j])
            var[j] = float(np.var(r, ddof=1))
            mean[j] = float(np.mean(r))
            samples[j] = r.size
            Q_p[j] = var[j] * dt
            q_src.append("logs")
        else:
            assert fb_Q is not None
            Q_p[j] = fb_Q[j]
            q_src.append("config")
            notes.append(f"joint {j + 1}: no single-joint log; Q_p kept from the config")
        if len(used_logs[j]) > 1:
            notes.append(
                f"joint {j + 1}: {len(used_logs[j])} logs pooled ({', '.join(used_logs[j])})"
            )

    n_seg = np.zeros(n, dtype=int)
    n_smp = np.zeros(n, dtype=int)
    R_qd = np.empty(n)
    r_src: list[str] = []
    num = np.zeros(n)
    for sg in segments:
        n_seg[sg.joint] += 1
        n_smp[sg.joint] += sg.n
        num[sg.joint] += (sg.n - 1) * sg.var
    den = n_smp - n_seg
    if not segments and fb_R is None:
        raise ExcitationError(
            "tune kalman: no constant-velocity segment in any log (a joint at "
            f">= {s.min_velocity} rad/s with |qdd| <= {s.max_acceleration} rad/s^2 for "
            f">= {s.min_duration} s); record one or relax the segment criteria"
        )
    pooled = float(num.sum() / den.sum()) if segments else math.nan
    for j in range(n):
        if n_seg[j]:
            R_qd[j] = num[j] / den[j]
            r_src.append("segments")
        elif segments:
            R_qd[j] = pooled
            r_src.append("pooled")
            notes.append(
                f"joint {j + 1}: no constant-velocity segment; R_qd = the pooled value of "
                f"{len(segments)} segments of other joints"
            )
        else:
            assert fb_R is not None
            R_qd[j] = fb_R[j]
            r_src.append("config")
            notes.append(f"joint {j + 1}: no constant-velocity segment; R_qd kept from the config")
    if np.any(R_qd <= 0):
        bad = [j + 1 for j in range(n) if R_qd[j] <= 0]
        raise ExcitationError(
            f"tune kalman: zero velocity variance on joint(s) {bad} (a quantised or "
            "noise-free velocity); R_qd must be > 0"
        )
    Mu = np.concatenate(M_used)
    R_p_diag = np.einsum("kij,j,kij->ki", Mu, R_qd, Mu)
    return KalmanTuning(
        Q_p=Q_p,
        R_qd=R_qd,
        tau_um_var=var,
        tau_um_mean=mean,
        tau_um_samples=samples,
        tau_um_outliers=outliers,
        tau_um_source=q_src,
        R_qd_segments=n_seg,
        R_qd_samples=n_smp,
        R_qd_source=r_src,
        R_p_median=np.median(R_p_diag, axis=0),
        dt=dt,
        segments=segments,
        logs=diags,
        settings=s,
        notes=notes,
    )


def _toml_float(x: float) -> str:
    return repr(float(f"{float(x):.6g}"))


def _toml_list(a: Any) -> str:
    return "[" + ", ".join(_toml_float(v) for v in np.asarray(a, dtype=float)) + "]"


def kalman_toml(
    result: KalmanTuning,
    *,
    q_tau: Any = None,
    model: str | os.PathLike[str] | None = None,
) -> str:
    """The ``[observers.kalman]`` TOML block of a tuning (for ``-c`` configs).

    ``q_tau`` (scalar or per joint) is written when given; otherwise the config's
    ``Q_tau`` stays in force (the one parameter the data do not identify).
    """
    sd = np.sqrt(result.tau_um_var)
    lines = [
        "# Kalman observer covariances identified from single-joint logs by `ursafe tune kalman`",
        "# (paper §3.3.2; docs/observer-tuning.md). Use as `-c` config or paste into one.",
    ]
    if model is not None:
        lines.append(f"# model: {model}")
    for d in result.logs:
        lines.append(
            f"# joint {d.joint + 1}: {d.name} ({d.used} samples of tau_um; "
            f"{d.segments} constant-velocity segment(s) of any joint in this log)"
        )
    lines += [
        f"# std(tau_um) [N m]        = {_toml_list(sd)}",
        f"# Q_p = var(tau_um) * dt, dt = {result.dt:.4g} s (median sample time)",
        f"# constant-velocity segments per joint = {result.R_qd_segments.tolist()}"
        + (
            ""
            if all(x == "segments" for x in result.R_qd_source)
            else f" (R_qd from: {', '.join(result.R_qd_source)})"
        ),
        f"# std(qd) [rad/s]          = {_toml_list(np.sqrt(result.R_qd))}",
        "# R_p = M R_qd M^T is formed by the observer at every sample.",
        "[observers.kalman]",
        f"Q_p = {_toml_list(result.Q_p)}",
        f"R_qd = {_toml_list(result.R_qd)}",
    ]
    note = "# external-torque random walk [(N m)^2/s]: the one parameter left to tune"
    if q_tau is None:
        lines.append(f"{note}; the config's Q_tau applies")
    else:
        arr = np.asarray(q_tau, dtype=float)
        if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
            raise InputError(f"tune kalman: Q_tau must be > 0, got {q_tau!r}")
        val = _toml_float(arr) if arr.ndim == 0 else _toml_list(arr)
        lines.append(note)
        lines.append(f"Q_tau = {val}")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------
# NDOB gain by the LMI of Eq. (20) (§3.3.1)
# ------------------------------------------------------------------------------------------


@dataclass
class NdobLmi:
    """Result of :func:`ndob_lmi_gain`.

    Attributes
    ----------
    Y : (n, n) symmetric positive definite gain; :math:`L = YM^{-1}`, :math:`\\psi = Y\\dot q`.
    beta : (n,) requested rates [1/s] (None in the given-Gamma form).
    Gamma_given : the given :math:`\\Gamma` (None in the rate form).
    Gamma : (n, n) a constant :math:`\\Gamma` with which Eq. (20) holds for ``Y``.
    xi, sigma2, sigma1 : :math:`\\|\\dot M\\|` bound, :math:`\\max\\lambda_{max}(M)` (with
        safety) and :math:`\\min\\lambda_{min}(M)` over the samples.
    structure, inertia : the options. n_samples : sampled configurations. safety : ``s``.
    rate_guaranteed : :math:`\\min_k\\lambda_{min}(Y - \\xi I/2, M_k)` [1/s], the decay rate of
        :math:`\\sqrt V` (all errors converge at least this fast).
    rate_joint : (n, 2) min and max over the samples of :math:`(YM_k^{-1})_{ii}` [1/s].
    rate_mode : slowest frozen-inertia mode :math:`\\min_k\\min\\mathrm{Re}\\,\\lambda(YM_k^{-1})`.
    y_analytic : (n,) Eq. (21) :math:`\\xi/2 + \\beta_i\\sigma_2` for each requested rate.
    eq20_min_eig : smallest eigenvalue of the Eq. (20) matrix with ``Gamma`` (>= 0).
    status, solve_time : solver status and wall time [s].
    """

    Y: np.ndarray
    beta: np.ndarray | None
    Gamma_given: np.ndarray | None
    Gamma: np.ndarray
    xi: float
    sigma2: float
    sigma1: float
    structure: str
    inertia: str
    n_samples: int
    safety: float
    rate_guaranteed: float
    rate_joint: np.ndarray
    rate_mode: float
    y_analytic: np.ndarray | None
    eq20_min_eig: float
    status: str
    solve_time: float

    def L(self, M: Any) -> np.ndarray:
        """Observer gain :math:`L = YM^{-1}` for an inertia matrix (or a batch)."""
        M = np.asarray(M, dtype=float)
        return np.swapaxes(np.linalg.solve(M, np.swapaxes(self.Y, -1, -2)), -1, -2)

    def to_dict(self) -> dict[str, Any]:
        return {
            "Y": self.Y.tolist(),
            "beta": None if self.beta is None else self.beta.tolist(),
            "Gamma_given": None if self.Gamma_given is None else self.Gamma_given.tolist(),
            "Gamma": self.Gamma.tolist(),
            "xi": self.xi,
            "sigma2": self.sigma2,
            "sigma1": self.sigma1,
            "structure": self.structure,
            "inertia": self.inertia,
            "n_samples": self.n_samples,
            "safety": self.safety,
            "rate_guaranteed": self.rate_guaranteed,
            "rate_joint_min": self.rate_joint[:, 0].tolist(),
            "rate_joint_max": self.rate_joint[:, 1].tolist(),
            "rate_mode": self.rate_mode,
            "y_analytic": None if self.y_analytic is None else self.y_analytic.tolist(),
            "eq20_min_eig": self.eq20_min_eig,
            "status": self.status,
            "solve_time": self.solve_time,
        }


def eq20_min_eigenvalue(Y: Any, xi: float, Gamma: Any) -> float:
    """Smallest eigenvalue of :math:`\\begin{bmatrix}Y + Y^T - \\xi I & Y^T\\\\ Y &
    \\Gamma^{-1}\\end{bmatrix}` (Eq. 20 holds iff it is >= 0)."""
    Y = np.asarray(Y, dtype=float)
    G = np.asarray(Gamma, dtype=float)
    n = Y.shape[0]
    A = np.block([[Y + Y.T - xi * np.eye(n), Y.T], [Y, np.linalg.inv(G)]])
    return float(np.linalg.eigvalsh(0.5 * (A + A.T))[0])


def _sample_inertia(
    model: DynamicsModel, q_min: Any, q_max: Any, samples: int, seed: int
) -> np.ndarray:
    """The inertia matrices at the configurations :func:`ndob_bounds` samples."""
    n = int(model.n)
    lo = vector_param(q_min, n, "ndob.q_min")
    hi = vector_param(q_max, n, "ndob.q_max")
    if np.any(hi < lo):
        raise InputError("ndob LMI: q_max must be >= q_min on every joint")
    if samples < 1:
        raise InputError("ndob LMI: samples must be >= 1")
    rng = np.random.default_rng(seed)
    q = np.vstack([0.5 * (lo + hi), rng.uniform(lo, hi, size=(int(samples), n))])
    M = np.asarray(model.mass_matrix(q), dtype=float).reshape(-1, n, n)
    return 0.5 * (M + M.transpose(0, 2, 1))


def _spd(G: Any, n: int, name: str) -> np.ndarray:
    try:
        a = np.asarray(G, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a number, {n} numbers or an {n}x{n} matrix") from None
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape == (n,):
        a = np.diag(a)
    if a.shape != (n, n) or not np.all(np.isfinite(a)):
        raise InputError(f"{name}: expected {n} finite values or an {n}x{n} matrix, got {G!r}")
    if not np.allclose(a, a.T):
        raise InputError(f"{name}: must be symmetric")
    a = 0.5 * (a + a.T)
    if np.linalg.eigvalsh(a)[0] <= 0:
        raise InputError(f"{name}: must be positive definite")
    return a


def ndob_lmi_gain(
    model: DynamicsModel,
    beta: Any = None,
    *,
    Gamma: Any = None,
    xi: float | None = None,
    sigma2: float | None = None,
    q_min: Any = -np.pi,
    q_max: Any = np.pi,
    qd_max: Any = None,
    structure: str = "diagonal",
    inertia: str = "samples",
    samples: int = 256,
    seed: int = 0,
    safety: float = 1.1,
    y_max: float | None = None,
) -> NdobLmi:
    """NDOB gain :math:`Y` from the LMI of Eq. (20) (cvxpy + Clarabel; module docstring).

    Parameters
    ----------
    model : DynamicsModel
    beta : float or array_like (n,)
        Requested convergence rate per joint [1/s] (the rate form), or None with ``Gamma``.
    Gamma : float, (n,) or (n, n), optional
        Solve Eq. (20) for this symmetric positive definite :math:`\\Gamma` instead.
    xi, sigma2 : float, optional
        Bounds of :math:`\\|\\dot M\\|` and :math:`\\lambda_{max}(M)`; computed by
        :func:`~ursafe.observers.ndob.ndob_bounds` (which needs ``qd_max`` for ``xi``).
    q_min, q_max, qd_max : joint box and velocity limits of the bounds and samples.
    structure : ``"diagonal"`` or ``"full"`` (symmetric) :math:`Y`.
    inertia : ``"samples"`` (the sampled :math:`M(q_k)`) or ``"bound"`` (:math:`\\sigma_2 I`).
    samples, seed : configurations sampled (plus the box centre), as ``ndob_bounds``.
    safety : factor ``s >= 1`` on the sampled inertia in the rate constraints.
    y_max : optional bound :math:`Y \\preceq y_{max}I` (limits noise amplification).

    Raises
    ------
    InputError
        Bad rates, Gamma, options or bounds.
    SolverError
        The LMI is infeasible (e.g. Gamma too large for xi, or the rates need gains
        above ``y_max``) or the solver failed.
    """
    import cvxpy as cp

    from ursafe.observers.ndob import ndob_bounds, ndob_gain

    n = int(model.n)
    if structure not in ("diagonal", "full"):
        raise InputError(f"ndob LMI: structure must be 'diagonal' or 'full', got {structure!r}")
    if inertia not in ("samples", "bound"):
        raise InputError(f"ndob LMI: inertia must be 'samples' or 'bound', got {inertia!r}")
    if (beta is None) == (Gamma is None):
        raise InputError("ndob LMI: give either the rates beta or the matrix Gamma")
    if scalar_param(safety, "ndob LMI: safety", positive=True) < 1:
        raise InputError(f"ndob LMI: safety must be >= 1, got {safety}")
    B = None if beta is None else vector_param(beta, n, "ndob.beta", positive=True)
    G_given = None if Gamma is None else _spd(Gamma, n, "ndob LMI: Gamma")
    if y_max is not None:
        y_max = scalar_param(y_max, "ndob LMI: y_max", positive=True)
    if xi is None or sigma2 is None:
        if xi is None and qd_max is None:
            raise InputError("ndob LMI: give xi (bound of |dM/dt|) or qd_max (velocity limits)")
        xb, sb = ndob_bounds(
            model,
            q_min,
            q_max,
            0.0 if qd_max is None else qd_max,
            samples=int(samples),
            seed=int(seed),
        )
        xi = xb if xi is None else xi
        sigma2 = sb if sigma2 is None else sigma2
    xi = scalar_param(xi, "ndob.xi", nonneg=True)
    sigma2 = scalar_param(sigma2, "ndob.sigma2", positive=True)
    Ms = _sample_inertia(model, q_min, q_max, int(samples), int(seed))
    lam = np.linalg.eigvalsh(Ms)
    sigma1 = float(np.min(lam[:, 0]))
    if sigma1 <= 0:
        raise InputError("ndob LMI: the mass matrix is not positive definite at some sample")

    I = np.eye(n)
    if structure == "diagonal":
        yv = cp.Variable(n)
        Yx = cp.diag(yv)
    else:
        Yx = cp.Variable((n, n), symmetric=True)
    lhs = 2 * Yx - xi * I
    rhs: list[np.ndarray] = []
    if B is not None:
        b = np.sqrt(B)
        if inertia == "bound":
            rhs.append(2 * sigma2 * np.diag(B))
        else:
            W = 2 * safety * b[None, :, None] * Ms * b[None, None, :]
            rhs.extend(W)
            if np.ptp(B) > 0:
                rhs.extend(2 * safety * B.min() * Ms)
        scale = max(float(np.max(np.abs(np.asarray(rhs)))), xi, 1e-12)
        cons = [(lhs - 0.5 * (R + R.T)) / scale >> 0 for R in rhs]
    else:
        assert G_given is not None
        Ginv = np.linalg.inv(G_given)
        scale = max(xi, float(np.max(np.abs(Ginv))), 1e-12)
        big = cp.bmat([[lhs, Yx], [Yx, Ginv]])
        cons = [0.5 * (big + big.T) / scale >> 0]
    if y_max is not None:
        cons.append((y_max * I - Yx) / max(y_max, 1e-12) >> 0)
    prob = cp.Problem(cp.Minimize(cp.trace(Yx) / scale), cons)
    what = "ndob LMI (Eq. 20)"
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            prob.solve(
                solver=cp.CLARABEL,
                tol_gap_abs=1e-10,
                tol_gap_rel=1e-10,
                tol_feas=1e-10,
                max_iter=500,
            )
    except cp.error.SolverError as exc:
        raise SolverError(f"{what}: the solver failed ({exc})") from None
    solve_time = time.perf_counter() - t0
    if prob.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or Yx.value is None:
        if G_given is not None:
            hint = (
                f"Gamma too large for xi = {xi:.4g}: Eq. (20) needs roughly "
                f"lambda_max(Gamma) * xi <= 1 (here {np.linalg.eigvalsh(G_given)[-1] * xi:.3g})"
            )
        elif y_max is not None:
            hint = f"the requested rates need gains above y_max = {y_max:.4g}"
        else:
            hint = "check xi and the rates"
        raise SolverError(f"{what}: the LMI is {prob.status}: {hint}")
    Y = np.asarray(Yx.value, dtype=float)
    Y = 0.5 * (Y + Y.T)
    # lift Y by the solver's residual so that every constraint holds to rounding
    if B is not None:
        viol = max(float(-np.linalg.eigvalsh(2 * Y - xi * I - R)[0]) for R in rhs)
        if viol > 0:
            Y = Y + (0.5 * viol + 1e-12 * scale) * I
    if np.linalg.eigvalsh(Y)[0] <= 0:
        raise SolverError(f"{what}: the solution is not positive definite")
    if y_max is not None and np.linalg.eigvalsh(Y)[-1] > y_max * (1 + 1e-6):
        raise SolverError(f"{what}: the requested rates need gains above y_max = {y_max:.4g}")

    Yi = np.linalg.inv(Y)
    if G_given is not None:
        Gamma_c = G_given
    elif inertia == "bound":
        Gamma_c = 2 * sigma2 * Yi @ np.diag(B) @ Yi
    else:  # s B^1/2 M_k B^1/2 >= s sigma1 B for every sample
        Gamma_c = 2 * safety * sigma1 * Yi @ np.diag(B) @ Yi
    Gamma_c = 0.5 * (Gamma_c + Gamma_c.T)
    # rates over the samples
    Ls = np.swapaxes(np.linalg.solve(Ms, np.broadcast_to(Y, Ms.shape)), -1, -2)  # Y M^-1
    diag = np.einsum("kii->ki", Ls)
    rate_joint = np.stack([diag.min(axis=0), diag.max(axis=0)], axis=1)
    rate_mode = float(np.min(np.linalg.eigvals(Ls).real))
    Lc = np.linalg.cholesky(Ms)  # M = Lc Lc^T: lambda(A, M) = lambda(Lc^-1 A Lc^-T)
    A = Y - 0.5 * xi * I
    Li = np.linalg.inv(Lc)
    rate_guaranteed = float(np.min(np.linalg.eigvalsh(Li @ A @ np.swapaxes(Li, -1, -2))[:, 0]))
    return NdobLmi(
        Y=Y,
        beta=B,
        Gamma_given=G_given,
        Gamma=Gamma_c,
        xi=xi,
        sigma2=sigma2,
        sigma1=sigma1,
        structure=structure,
        inertia=inertia,
        n_samples=int(Ms.shape[0]),
        safety=float(safety),
        rate_guaranteed=rate_guaranteed,
        rate_joint=rate_joint,
        rate_mode=rate_mode,
        y_analytic=None if B is None else np.array([ndob_gain(b_, xi, sigma2) for b_ in B]),
        eq20_min_eig=eq20_min_eigenvalue(Y, xi, Gamma_c),
        status=str(prob.status),
        solve_time=solve_time,
    )
